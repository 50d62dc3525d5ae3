//! `otm_sim replay BAG [--rate FACTOR] [--loop]`: republishes a rosbag2 MCAP bag (as the recorder
//! writes it) on DDS, for people without ROS 2, so that a subscriber cannot tell it from the live
//! node: the same node name (`/otm_sim`, or `--ros-args -r __node:=... -r __ns:=...`), the
//! recorded topic names and types, and each topic's recorded QoS (the first entry of its channel's
//! `offered_qos_profiles`).
//!
//! Before any DDS entity exists the whole bag is read once ([`plan`]): every topic, its type and
//! QoS, the time span. A type otm_sim cannot decode stops the replay there, naming the topic and
//! the type. Then the bag is streamed again and message `i` is published at
//!
//! ```text
//! start + (log_time_i - first_log_time) / rate        (monotonic clock)
//! ```
//!
//! in file order (a message whose time is already past goes out at once, so a slow machine falls
//! behind without reordering). `/clock` is republished from the bag like every other topic when the
//! bag has it. With `--loop` the next pass starts where the previous one ended (or now, if
//! publishing fell behind). SIGINT/SIGTERM stop within [`POLL`]; every wait is bounded.
//!
//! Messages are decoded ([`AnyMessage::from_cdr`]) and published through ros2-client, which
//! encodes with the same CDR serializer as the recorder, so the bytes on the wire are the recorded
//! ones. The node and publisher setup mirrors [`crate::ros::node`] (a few lines replicated rather
//! than shared, to keep that module untouched).
//!
//! Late joiners: the topics are volatile (as the live node's), so a subscriber that matches after
//! a message went out does not get it, exactly as with the live node. `--loop` serves a subscriber
//! that joins at any time.
//!
//! Subscribers already waiting: before the first message, replay waits (at most
//! `--wait-for-readers`, default 2 s) until every topic of the bag has a discovered reader and the
//! reader counts have been steady for [`SETTLE`] (the writers match them meanwhile), then
//! `--delay` seconds more (as `ros2 bag play --delay`); so a reader that was up before replay
//! started gets every message. Messages published on a topic with no discovered reader at that
//! moment are counted and reported as `unconfirmed` (no one could have received them).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context as _, anyhow, bail};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile as RosQos,
    qos::{
        Durability as RosDurability, History as RosHistory, Liveliness as RosLiveliness,
        Reliability as RosReliability, WhenFull,
    },
};

use crate::config::ros_args::RosArgs;
use crate::msgs::{
    AnyMessage, Clock, DiagnosticArray, Log, ParameterEvent, PointCloud2, RosMessage, SolverStatus,
};
use crate::recorder::{BagReader, Durability, History, Liveliness, QosProfile, Reliability};

/// Longest single sleep between two checks of the stop flag (SIGINT/SIGTERM latency).
pub const POLL: Duration = Duration::from_millis(50);

/// How long the participant stays up after the last message of a replay without `--loop`.
/// RustDDS sends from its own thread; this lets the last samples (and any retransmission a
/// reliable reader asks for) leave before the writers are deleted.
pub const LINGER: Duration = Duration::from_millis(500);

/// How long the discovered reader counts must stay unchanged before the first message: the time
/// SEDP takes to match the writers to readers already discovered.
pub const SETTLE: Duration = Duration::from_millis(300);

/// How often the discovered readers are counted while publishing.
const READER_POLL: Duration = Duration::from_millis(100);

/// How long a reliable `publish` may wait for room in the send window (as the live node).
const WHEN_FULL: Duration = Duration::from_millis(50);

/// Arguments of `otm_sim replay`.
#[derive(clap::Args, Debug, Clone)]
pub struct ReplayArgs {
    /// The bag: a rosbag2 directory (`metadata.yaml` + `<name>_N.mcap`) or one `.mcap` file.
    pub bag: PathBuf,
    /// Playback speed factor: 2 plays twice as fast as recorded, 0.5 half as fast.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Seconds to wait after discovery before the first message (as `ros2 bag play --delay`).
    #[arg(long, default_value_t = 0.0)]
    pub delay: f64,
    /// At most this many seconds to wait, before the first message, for a reader on every topic
    /// of the bag (0: no wait).
    #[arg(long, default_value_t = 2.0)]
    pub wait_for_readers: f64,
    /// Start again from the first message after the last one, until stopped.
    #[arg(long = "loop")]
    pub looping: bool,
}

/// One topic of the bag, as it will be republished.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedTopic {
    /// Full topic name (`/otm_sim/material_points`).
    pub name: String,
    /// `pkg/msg/Type`.
    pub type_name: String,
    /// The QoS it will be offered with (the first recorded profile).
    pub qos: QosProfile,
    /// Messages on the topic \[1\].
    pub count: u64,
}

/// What a bag holds, read before anything is published.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Topics in order of first appearance.
    pub topics: Vec<PlannedTopic>,
    /// Messages in the bag \[1\].
    pub messages: u64,
    /// Earliest `log_time` \[ns\].
    pub first_log_time: u64,
    /// Latest `log_time` \[ns\].
    pub last_log_time: u64,
    /// Read errors (a truncated file): the readable messages before each are replayed.
    pub read_errors: Vec<String>,
}

/// Reads the whole bag once: topics, types, QoS, times. Fails, naming topic and type, on a type
/// that [`AnyMessage`] does not decode, and on a topic recorded with two types.
pub fn plan(reader: &BagReader) -> anyhow::Result<Plan> {
    let mut topics: Vec<PlannedTopic> = Vec::new();
    let mut index: BTreeMap<String, usize> = BTreeMap::new();
    let mut unknown: Vec<String> = Vec::new();
    let mut read_errors = Vec::new();
    let (mut messages, mut first, mut last) = (0u64, u64::MAX, 0u64);
    for m in reader.messages() {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                read_errors.push(e.to_string());
                continue;
            }
        };
        messages += 1;
        first = first.min(m.log_time);
        last = last.max(m.log_time);
        if let Some(&i) = index.get(&m.topic) {
            let t = &mut topics[i];
            if t.type_name != m.type_name {
                bail!(
                    "topic {} is recorded with two types, {} and {}",
                    m.topic,
                    t.type_name,
                    m.type_name
                );
            }
            t.count += 1;
            continue;
        }
        // First message of a topic: the type must be one otm_sim decodes, and this one must.
        match AnyMessage::from_cdr(&m.type_name, &m.data) {
            Ok(Some(_)) => {}
            Ok(None) => unknown.push(format!("{} ({})", m.topic, display_type(&m.type_name))),
            Err(e) => bail!(
                "topic {}: first message (log time {} ns): {e}",
                m.topic,
                m.log_time
            ),
        }
        Name::parse(&m.topic).map_err(|e| anyhow!("topic name {:?}: {e:?}", m.topic))?;
        let qos = parse_offered_qos(&m.offered_qos_profiles)
            .map_err(|e| anyhow!("topic {}: offered_qos_profiles: {e}", m.topic))?;
        index.insert(m.topic.clone(), topics.len());
        topics.push(PlannedTopic {
            name: m.topic,
            type_name: m.type_name,
            qos: qos.into_iter().next().unwrap_or_default(),
            count: 1,
        });
    }
    if !unknown.is_empty() {
        bail!(
            "cannot replay: otm_sim does not know the type of topic {} (it replays {})",
            unknown.join(", topic "),
            [
                PointCloud2::ROS_NAME,
                DiagnosticArray::ROS_NAME,
                Clock::ROS_NAME,
                ParameterEvent::ROS_NAME,
                Log::ROS_NAME,
                SolverStatus::ROS_NAME,
            ]
            .join(", ")
        );
    }
    if messages == 0 {
        match read_errors.first() {
            Some(e) => bail!("no readable message: {e}"),
            None => bail!("the bag holds no messages"),
        }
    }
    Ok(Plan {
        topics,
        messages,
        first_log_time: first,
        last_log_time: last,
        read_errors,
    })
}

fn display_type(type_name: &str) -> &str {
    if type_name.is_empty() {
        "no schema"
    } else {
        type_name
    }
}

/// The replay rates `--rate` accepts \[1\]: a millionth of the recorded pace to a million times
/// it (a message a second at 1e-300 would be due in 1e300 s, past anything a clock holds).
pub const RATE_RANGE: (f64, f64) = (1e-6, 1e6);

/// When a message recorded at `log_time` \[ns\] is due: `start + (log_time - first) / rate`
/// (messages before `first` are due at `start`). A time past what `Instant` can hold (a tiny
/// rate) saturates at about a century from `start` rather than panicking.
pub fn due_at(start: Instant, first: u64, log_time: u64, rate: f64) -> Instant {
    const FAR: Duration = Duration::from_secs(100 * 365 * 86_400);
    let recorded = log_time.saturating_sub(first) as f64 * 1e-9;
    let wait = Duration::try_from_secs_f64(recorded / rate)
        .unwrap_or(FAR)
        .min(FAR);
    start
        .checked_add(wait)
        .unwrap_or(start + FAR.min(Duration::from_secs(86_400)))
}

/// Parses an `offered_qos_profiles` value (the YAML block sequence rosbag2 and the recorder write,
/// see [`crate::recorder::qos_yaml_string`]). Accepts the enum names of Jazzy (`keep_last`,
/// `reliable`, ...) and the integers of older rosbag2 (`history: 1`); `system_default`, `unknown`
/// and missing keys keep rclcpp's publisher default (keep last 10, reliable, volatile); a zero or
/// infinite duration is "infinite".
///
/// Hand-written for this fixed, flat layout: only the config layer pulls in a YAML parser.
pub fn parse_offered_qos(yaml: &str) -> Result<Vec<QosProfile>, String> {
    let text = yaml.trim();
    if text.is_empty() || text == "[]" {
        return Ok(Vec::new());
    }
    let mut out: Vec<QosProfile> = Vec::new();
    // The key of the duration whose `sec` / `nsec` lines follow, and the parts seen so far.
    let mut duration_key: Option<String> = None;
    let mut parts: (Option<u64>, Option<u64>) = (None, None);
    for (n, raw) in text.lines().enumerate() {
        let line_no = n + 1;
        let mut line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if let Some(rest) = line.strip_prefix('-') {
            finish_duration(&mut out, &mut duration_key, &mut parts)?;
            out.push(QosProfile::default());
            line = rest.trim();
            if line.is_empty() {
                continue;
            }
        }
        if out.is_empty() {
            return Err(format!("line {line_no}: {raw:?} outside a list entry"));
        }
        let (key, value) = line
            .split_once(':')
            .map(|(k, v)| (k.trim(), v.trim()))
            .ok_or_else(|| format!("line {line_no}: {raw:?} is not `key: value`"))?;
        if matches!(key, "sec" | "nsec") && duration_key.is_some() {
            let v: u64 = value
                .parse()
                .map_err(|_| format!("line {line_no}: {key} {value:?} is not an integer"))?;
            if key == "sec" {
                parts.0 = Some(v);
            } else {
                parts.1 = Some(v);
            }
            continue;
        }
        finish_duration(&mut out, &mut duration_key, &mut parts)?;
        let Some(profile) = out.last_mut() else {
            continue; // not reached: checked above
        };
        let bad = || format!("line {line_no}: {key} {value:?} is not a known value");
        match key {
            "history" => match value {
                "keep_last" | "1" => profile.history = History::KeepLast,
                "keep_all" | "2" => profile.history = History::KeepAll,
                "system_default" | "unknown" | "0" | "3" => {}
                _ => return Err(bad()),
            },
            "depth" => {
                let d: u32 = value.parse().map_err(|_| bad())?;
                // rmw: depth 0 with keep-last means "the default depth".
                profile.depth = if d == 0 {
                    QosProfile::default().depth
                } else {
                    d
                };
            }
            "reliability" => match value {
                "reliable" | "1" => profile.reliability = Reliability::Reliable,
                "best_effort" | "2" => profile.reliability = Reliability::BestEffort,
                "system_default" | "unknown" | "best_available" | "0" | "3" | "4" => {}
                _ => return Err(bad()),
            },
            "durability" => match value {
                "transient_local" | "1" => profile.durability = Durability::TransientLocal,
                "volatile" | "2" => profile.durability = Durability::Volatile,
                "system_default" | "unknown" | "best_available" | "0" | "3" | "4" => {}
                _ => return Err(bad()),
            },
            "liveliness" => match value {
                "automatic" | "1" => profile.liveliness = Liveliness::Automatic,
                "manual_by_topic" | "3" => profile.liveliness = Liveliness::ManualByTopic,
                "system_default" | "unknown" | "best_available" | "0" | "4" => {}
                _ => return Err(bad()),
            },
            "avoid_ros_namespace_conventions" => {
                profile.avoid_ros_namespace_conventions = match value {
                    "true" => true,
                    "false" => false,
                    _ => return Err(bad()),
                }
            }
            "deadline" | "lifespan" | "liveliness_lease_duration" if value.is_empty() => {
                duration_key = Some(key.to_owned());
            }
            // Keys of later rosbag2 versions that a publisher's QoS does not need.
            _ => {}
        }
    }
    finish_duration(&mut out, &mut duration_key, &mut parts)?;
    Ok(out)
}

/// Stores the pending duration (`sec` / `nsec` pair) into the last profile.
fn finish_duration(
    out: &mut [QosProfile],
    key: &mut Option<String>,
    parts: &mut (Option<u64>, Option<u64>),
) -> Result<(), String> {
    let Some(k) = key.take() else {
        return Ok(());
    };
    let (sec, nsec) = std::mem::take(parts);
    let (Some(sec), Some(nsec)) = (sec, nsec) else {
        return Err(format!("{k}: needs both sec and nsec"));
    };
    // rmw's RMW_DURATION_INFINITE is {9223372036, 854775807}; {0, 0} is "unspecified" (infinite).
    let d = if sec >= 9_223_372_036 || (sec == 0 && nsec == 0) {
        None
    } else {
        Some(Duration::new(sec, 0) + Duration::from_nanos(nsec))
    };
    if let Some(p) = out.last_mut() {
        match k.as_str() {
            "deadline" => p.deadline = d,
            "lifespan" => p.lifespan = d,
            _ => p.liveliness_lease_duration = d,
        }
    }
    Ok(())
}

/// The ros2-client profile of a recorded one.
pub fn to_ros_qos(q: &QosProfile) -> RosQos {
    RosQos::publisher_default()
        .history(match q.history {
            History::KeepLast => RosHistory::KeepLast {
                depth: q.depth.max(1) as usize,
            },
            History::KeepAll => RosHistory::KeepAll,
        })
        .reliability(match q.reliability {
            Reliability::Reliable => RosReliability::Reliable {
                when_full: WhenFull::Wait(WHEN_FULL),
            },
            Reliability::BestEffort => RosReliability::BestEffort,
        })
        .durability(match q.durability {
            Durability::Volatile => RosDurability::Volatile,
            Durability::TransientLocal => RosDurability::TransientLocal,
        })
        .deadline(q.deadline)
        .lifespan(q.lifespan)
        .liveliness(match q.liveliness {
            Liveliness::Automatic => RosLiveliness::Automatic,
            Liveliness::ManualByTopic => RosLiveliness::ManualByTopic,
        })
        .liveliness_lease(q.liveliness_lease_duration)
}

/// A publisher of one of the types [`AnyMessage`] holds.
enum AnyPublisher {
    PointCloud2(Publisher<PointCloud2>),
    DiagnosticArray(Publisher<DiagnosticArray>),
    Clock(Publisher<Clock>),
    ParameterEvent(Publisher<ParameterEvent>),
    Log(Publisher<Log>),
    SolverStatus(Publisher<SolverStatus>),
}

impl AnyPublisher {
    fn create(node: &mut Node, t: &PlannedTopic) -> anyhow::Result<Self> {
        let (pkg, ty) = match t.type_name.split('/').collect::<Vec<_>>()[..] {
            [pkg, "msg", ty] => (pkg, ty),
            _ => bail!(
                "topic {}: type {:?} is not pkg/msg/Type",
                t.name,
                t.type_name
            ),
        };
        let name = Name::parse(&t.name).map_err(|e| anyhow!("topic name {:?}: {e:?}", t.name))?;
        let topic = node
            .create_topic(&name, MessageTypeName::new(pkg, ty), &to_ros_qos(&t.qos))
            .map_err(|e| anyhow!("DDS topic {}: {e:?}", t.name))?;
        let err = |e| anyhow!("publisher on {}: {e:?}", t.name);
        Ok(match t.type_name.as_str() {
            PointCloud2::ROS_NAME => {
                Self::PointCloud2(node.create_publisher(&topic, None).map_err(err)?)
            }
            DiagnosticArray::ROS_NAME => {
                Self::DiagnosticArray(node.create_publisher(&topic, None).map_err(err)?)
            }
            Clock::ROS_NAME => Self::Clock(node.create_publisher(&topic, None).map_err(err)?),
            ParameterEvent::ROS_NAME => {
                Self::ParameterEvent(node.create_publisher(&topic, None).map_err(err)?)
            }
            Log::ROS_NAME => Self::Log(node.create_publisher(&topic, None).map_err(err)?),
            SolverStatus::ROS_NAME => {
                Self::SolverStatus(node.create_publisher(&topic, None).map_err(err)?)
            }
            other => bail!("topic {}: no publisher for type {other}", t.name),
        })
    }

    /// Publishes `m`; `Err` with the reason when the middleware refused it or the type differs.
    fn publish(&self, m: AnyMessage) -> Result<(), String> {
        let r = match (self, m) {
            (Self::PointCloud2(p), AnyMessage::PointCloud2(m)) => {
                p.publish(m).map_err(|e| format!("{e:?}"))
            }
            (Self::DiagnosticArray(p), AnyMessage::DiagnosticArray(m)) => {
                p.publish(m).map_err(|e| format!("{e:?}"))
            }
            (Self::Clock(p), AnyMessage::Clock(m)) => p.publish(m).map_err(|e| format!("{e:?}")),
            (Self::ParameterEvent(p), AnyMessage::ParameterEvent(m)) => {
                p.publish(m).map_err(|e| format!("{e:?}"))
            }
            (Self::Log(p), AnyMessage::Log(m)) => p.publish(m).map_err(|e| format!("{e:?}")),
            (Self::SolverStatus(p), AnyMessage::SolverStatus(m)) => {
                p.publish(*m).map_err(|e| format!("{e:?}"))
            }
            _ => Err("message type differs from the topic's".to_owned()),
        };
        // The error's Debug print holds the whole message (a cloud): keep the first line short.
        r.map_err(|e| e.chars().take(200).collect())
    }
}

/// Sleeps until `t` in slices of at most [`POLL`]; `false` if `stop` was set meanwhile.
fn sleep_until(t: Instant, stop: &AtomicBool) -> bool {
    loop {
        if stop.load(Ordering::SeqCst) {
            return false;
        }
        let now = Instant::now();
        if now >= t {
            return true;
        }
        std::thread::sleep((t - now).min(POLL));
    }
}

/// Counts of a replay.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Played {
    /// Messages handed to DDS \[1\].
    pub published: u64,
    /// Messages the middleware refused or that did not decode \[1\].
    pub failed: u64,
    /// Passes over the bag started \[1\].
    pub passes: u64,
    /// Messages published while their topic had no discovered reader \[1\].
    pub unconfirmed: u64,
}

/// Discovered remote readers per topic name of the bag (`/otm_sim/status`; DDS names
/// `rt/otm_sim/status`).
fn reader_counts(context: &Context, plan: &Plan) -> BTreeMap<String, usize> {
    let mut counts: BTreeMap<String, usize> =
        plan.topics.iter().map(|t| (t.name.clone(), 0)).collect();
    for r in context.domain_participant().discovered_readers() {
        let dds = r.subscription_topic_data.topic_name();
        if let Some(ros) = dds.strip_prefix("rt")
            && let Some(n) = counts.get_mut(ros)
        {
            *n += 1;
        }
    }
    counts
}

/// Waits at most `limit` until every topic has a reader and the counts were steady for
/// [`SETTLE`]; returns the counts then. `false` in the second place if `stop` was set.
fn wait_for_readers(
    context: &Context,
    plan: &Plan,
    limit: Duration,
    stop: &AtomicBool,
) -> (BTreeMap<String, usize>, bool) {
    let start = Instant::now();
    let mut counts = reader_counts(context, plan);
    let mut steady_since = Instant::now();
    while start.elapsed() < limit {
        if stop.load(Ordering::SeqCst) {
            return (counts, false);
        }
        std::thread::sleep(POLL.min(limit.saturating_sub(start.elapsed())));
        let now = reader_counts(context, plan);
        if now != counts {
            counts = now;
            steady_since = Instant::now();
        } else if counts.values().all(|&n| n > 0) && steady_since.elapsed() >= SETTLE {
            break;
        }
    }
    (counts, true)
}

/// Runs `otm_sim replay` until the bag ends (or, with `--loop`, until SIGINT/SIGTERM).
pub fn run(args: &ReplayArgs, ros: &RosArgs) -> anyhow::Result<()> {
    for (flag, v) in [
        ("--delay", args.delay),
        ("--wait-for-readers", args.wait_for_readers),
    ] {
        if !(v.is_finite() && (0.0..=86_400.0).contains(&v)) {
            bail!("{flag} must be >= 0 and <= 86400 (seconds), got {v}");
        }
    }
    let (lo, hi) = RATE_RANGE;
    if !(args.rate.is_finite() && args.rate >= lo && args.rate <= hi) {
        bail!(
            "--rate {} is outside [{lo:e}, {hi:e}] (a factor on the recorded pace)",
            args.rate
        );
    }
    let reader = BagReader::open(&args.bag)
        .with_context(|| format!("opening the bag {}", args.bag.display()))?;
    let plan = plan(&reader).with_context(|| format!("reading {}", args.bag.display()))?;
    for e in &plan.read_errors {
        eprintln!("otm_sim replay: warning: {e}; replaying the messages before it");
    }

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the SIGINT/SIGTERM handler")?;
    }

    let name = ros.node_name.as_deref().unwrap_or("otm_sim");
    let namespace = ros.namespace.as_deref().unwrap_or("/");
    let node_name = NodeName::new(namespace, name)
        .map_err(|e| anyhow!("node name {namespace}/{name}: {e:?}"))?;
    let fqn = node_name.fully_qualified_name();
    let domain_id = crate::ros::node::domain_id_from_env()?;
    let context = Context::with_options(ContextOptions::new().domain_id(domain_id))
        .context("creating the DDS participant")?;
    // No rosout of our own: a recorded /rosout is replayed with its recorded QoS instead.
    let mut node = context
        .new_node(
            node_name,
            NodeOptions::new()
                .enable_rosout(false)
                .start_parameter_services(false),
        )
        .map_err(|e| anyhow!("creating node {fqn}: {e:?}"))?;
    let mut pubs: BTreeMap<&str, AnyPublisher> = BTreeMap::new();
    for t in &plan.topics {
        pubs.insert(&t.name, AnyPublisher::create(&mut node, t)?);
    }

    let span = (plan.last_log_time - plan.first_log_time) as f64 * 1e-9;
    eprintln!(
        "otm_sim replay: {} as {fqn} (domain {domain_id}): {} messages on {} topics ({}), \
         {span:.3} s recorded, rate {}{}",
        args.bag.display(),
        plan.messages,
        plan.topics.len(),
        plan.topics
            .iter()
            .map(|t| format!("{} {}", t.name, t.count))
            .collect::<Vec<_>>()
            .join(", "),
        args.rate,
        if args.looping { ", looping" } else { "" }
    );

    let waited = Instant::now();
    let (counts, go) = wait_for_readers(
        &context,
        &plan,
        Duration::from_secs_f64(args.wait_for_readers),
        &stop,
    );
    eprintln!(
        "otm_sim replay: readers after {:.2} s of discovery: {}",
        waited.elapsed().as_secs_f64(),
        counts
            .iter()
            .map(|(t, n)| format!("{t} {n}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let go = go && sleep_until(Instant::now() + Duration::from_secs_f64(args.delay), &stop);
    let played = if go {
        play(&reader, &plan, &pubs, args, &stop, &context)
    } else {
        Played::default()
    };
    if !args.looping && !stop.load(Ordering::SeqCst) {
        sleep_until(Instant::now() + LINGER, &stop);
    }
    eprintln!(
        "otm_sim replay: published {} messages in {} pass(es), {} failed, {} unconfirmed \
         (published while their topic had no discovered reader)",
        played.published, played.passes, played.failed, played.unconfirmed
    );
    Ok(())
}

/// The publishing loop: every message at its due time, pass after pass with `--loop`.
fn play(
    reader: &BagReader,
    plan: &Plan,
    pubs: &BTreeMap<&str, AnyPublisher>,
    args: &ReplayArgs,
    stop: &AtomicBool,
    context: &Context,
) -> Played {
    let mut played = Played::default();
    let mut start = Instant::now();
    let mut warned = false;
    let mut readers = reader_counts(context, plan);
    let mut counted = Instant::now();
    'passes: loop {
        played.passes += 1;
        for m in reader.messages() {
            // Read errors were reported by the plan; the messages before them are replayed.
            let Ok(m) = m else { continue };
            if !sleep_until(
                due_at(start, plan.first_log_time, m.log_time, args.rate),
                stop,
            ) {
                break 'passes;
            }
            let Some(p) = pubs.get(m.topic.as_str()) else {
                continue;
            };
            let result = match AnyMessage::from_cdr(&m.type_name, &m.data) {
                Ok(Some(msg)) => p.publish(msg),
                Ok(None) => Err(format!("type {} unknown", m.type_name)),
                Err(e) => Err(e.to_string()),
            };
            if counted.elapsed() >= READER_POLL {
                readers = reader_counts(context, plan);
                counted = Instant::now();
            }
            if readers.get(m.topic.as_str()).is_none_or(|&n| n == 0) {
                played.unconfirmed += 1;
            }
            match result {
                Ok(()) => played.published += 1,
                Err(e) => {
                    played.failed += 1;
                    if !warned {
                        warned = true;
                        eprintln!(
                            "otm_sim replay: warning: {} at log time {} ns not published: {e} \
                             (further failures are only counted)",
                            m.topic, m.log_time
                        );
                    }
                }
            }
        }
        if !args.looping || stop.load(Ordering::SeqCst) {
            break;
        }
        // The next pass continues the recorded pace, or starts now if publishing fell behind.
        start =
            due_at(start, plan.first_log_time, plan.last_log_time, args.rate).max(Instant::now());
    }
    played
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recorder::qos_yaml_string;

    #[test]
    fn recorded_profiles_parse_back() {
        let mut odd = QosProfile::best_effort(7).transient_local();
        odd.deadline = Some(Duration::new(1, 250_000_000));
        odd.lifespan = Some(Duration::from_nanos(3));
        odd.liveliness = Liveliness::ManualByTopic;
        odd.liveliness_lease_duration = Some(Duration::new(12, 0));
        odd.avoid_ros_namespace_conventions = true;
        odd.history = History::KeepAll;
        let profiles = [QosProfile::reliable(1), QosProfile::best_effort(1), odd];
        for p in profiles {
            assert_eq!(parse_offered_qos(&qos_yaml_string(&[p])).unwrap(), vec![p]);
        }
        assert_eq!(
            parse_offered_qos(&qos_yaml_string(&profiles)).unwrap(),
            profiles.to_vec()
        );
        assert_eq!(parse_offered_qos("[]").unwrap(), vec![]);
        assert_eq!(parse_offered_qos("").unwrap(), vec![]);
    }

    #[test]
    fn humble_integer_profiles_parse() {
        // As rosbag2 Humble wrote them (enums as integers, 0/0 durations = unspecified).
        let humble = "- history: 3\n  depth: 0\n  reliability: 2\n  durability: 1\n  deadline:\n    \
                      sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n  \
                      liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n  \
                      avoid_ros_namespace_conventions: false";
        let want = QosProfile::best_effort(10).transient_local();
        assert_eq!(parse_offered_qos(humble).unwrap(), vec![want]);
    }

    #[test]
    fn malformed_profiles_are_refused_with_the_line() {
        let e = parse_offered_qos("- history: sometimes").unwrap_err();
        assert!(e.contains("line 1") && e.contains("sometimes"), "{e}");
        let e = parse_offered_qos("history: keep_last").unwrap_err();
        assert!(e.contains("outside a list entry"), "{e}");
        let e = parse_offered_qos("- deadline:\n    sec: 1\n  depth: 3").unwrap_err();
        assert!(e.contains("deadline") && e.contains("nsec"), "{e}");
    }

    #[test]
    fn messages_are_due_at_the_recorded_pace_over_the_rate() {
        let start = Instant::now();
        let first = 1_000_000_000_000;
        let at = |t: u64, rate: f64| due_at(start, first, first + t, rate) - start;
        assert_eq!(at(0, 5.0), Duration::ZERO);
        assert_eq!(at(100_000_000, 1.0), Duration::from_millis(100));
        assert_eq!(at(100_000_000, 5.0), Duration::from_millis(20));
        assert_eq!(at(100_000_000, 0.25), Duration::from_millis(400));
        // A message older than the first is due at once.
        assert_eq!(due_at(start, first, first - 5, 2.0), start);
        // A rate of 1e-300 once panicked (a Duration of 1e299 s); now it saturates.
        assert!(at(100_000_000, 1e-300) >= Duration::from_secs(86_400));
        assert!(at(u64::MAX - first, f64::MIN_POSITIVE) >= Duration::from_secs(86_400));
    }

    #[test]
    fn the_ros_profile_keeps_the_recorded_policies() {
        let q = to_ros_qos(&QosProfile::best_effort(1));
        assert_eq!(q.reliability, RosReliability::BestEffort);
        assert_eq!(q.history, RosHistory::KeepLast { depth: 1 });
        assert_eq!(q.durability, RosDurability::Volatile);
        let q = to_ros_qos(&QosProfile::reliable(1000).transient_local());
        assert!(matches!(q.reliability, RosReliability::Reliable { .. }));
        assert_eq!(q.history, RosHistory::KeepLast { depth: 1000 });
        assert_eq!(q.durability, RosDurability::TransientLocal);
        assert_eq!(q.deadline, None);
    }
}
