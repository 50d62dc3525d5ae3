//! The ROS 2 node `otm_sim`: ros2-client/RustDDS (no rcl), publishers, parameter and control
//! services, and the simulation thread it drives.
//!
//! Threads: the simulation thread (solver, own rayon pool) ticks at `rate_hz` and hands tick
//! outputs over a bounded channel; this thread ("node") serves the services, publishes, and
//! forwards parameter changes. Publishing never blocks the solver.
//!
//! QoS (so that `ros2 topic echo` and rclpy defaults match; a reliable writer matches both reliable
//! and best-effort readers, and `ros2 topic echo` adapts to the publisher):
//! - `~/material_points`: reliable, volatile, keep last 2, at most 2 clouds in flight until acknowledged
//!   (see [`super::delivery`]);
//! - `~/nodes`: reliable, volatile, keep last 2;
//! - `/diagnostics`, `~/status`: reliable, volatile, keep last 10;
//! - `/clock`: best effort, volatile, keep last 1 (as `rclcpp::ClockQoS`);
//! - `/parameter_events`: reliable, volatile, keep last 1000 (`rmw_qos_profile_parameter_events`);
//! - `/rosout`: ros2-client's (reliable, transient local, keep last 1000).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context as _, anyhow};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile,
    qos::{Durability, History, Reliability, WhenFull},
};
use rustdds::TopicDescription as _;

use super::control::ControlServices;
use super::delivery::{CloudWriter, Recent};
use super::diagnostics::{self, DiagnosticsInput, PublisherStats, RecorderState};
use super::messages::{
    Smoothed, decimation_stride, density_smoothed, node_status, nodes_cloud, points_cloud_with,
};
use super::param_services::{ParamServices, to_wire};
use super::params::{Change, ParamStore};
pub use super::tap::Tap;
use super::tick_loop::{
    Command, LoopParams, Physics, SimError, SimThread, Simulation, Snapshot, TickOutput,
};
use crate::config::model::SceneContext;
use crate::msgs::sim_srv::simulation_state;
use crate::msgs::{
    Clock, DiagnosticArray, Parameter, ParameterEvent, PointCloud2, RosMessage, SolverStatus, Time,
};

/// Builds a new simulation from a scene path (LoadScene); the physics parameters are the scene's.
/// Runs on a background thread of its own (a load may take seconds); its `Err` is the reply a
/// remote caller gets, so it must not quote the file (see [`crate::config::scene_file`]).
pub type SceneLoader =
    Arc<dyn Fn(&str) -> Result<(Box<dyn Simulation>, Physics), String> + Send + Sync>;

/// What a background scene load sends back.
type Loaded = Result<(Box<dyn Simulation>, Physics), String>;

/// The node's scene loads: at most one in flight, on its own thread.
struct Loads {
    loader: Option<SceneLoader>,
    inflight: Option<(String, std::sync::mpsc::Receiver<Loaded>)>,
}

impl Loads {
    fn start(&mut self, path: &str) -> Result<(), String> {
        let loader = self
            .loader
            .clone()
            .ok_or_else(|| "this node cannot load scenes".to_string())?;
        let (tx, rx) = std::sync::mpsc::channel();
        let owned = path.to_owned();
        std::thread::Builder::new()
            .name("otm-load".into())
            .spawn(move || {
                let _ = tx.send(loader(&owned));
            })
            .map_err(|e| format!("cannot start the scene load: {e}"))?;
        self.inflight = Some((path.to_owned(), rx));
        Ok(())
    }

    /// The finished load (path, result), if any.
    fn take_finished(&mut self) -> Option<(String, Loaded)> {
        let (_, rx) = self.inflight.as_ref()?;
        let r = match rx.try_recv() {
            Ok(r) => r,
            Err(std::sync::mpsc::TryRecvError::Empty) => return None,
            Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                Err("the scene load ended without an answer".into())
            }
        };
        self.inflight.take().map(|(p, _)| (p, r))
    }
}

/// [`super::control::SceneLoads`] for one turn of the node loop: a finished load's scene
/// values go into the node's parameters (`scene_changes` collects them for
/// `/parameter_events`).
struct TurnLoads<'a> {
    loads: &'a mut Loads,
    params: &'a mut ParamStore,
    physics: &'a mut Physics,
    scene_changes: &'a mut Vec<Change>,
}

impl super::control::SceneLoads for TurnLoads<'_> {
    fn start(&mut self, path: &str) -> Result<(), String> {
        self.loads.start(path)
    }

    fn finished(&mut self) -> Option<super::control::LoadOutcome> {
        let (path, loaded) = self.loads.take_finished()?;
        Some(loaded.and_then(|(new_sim, scene_physics)| {
            // The new scene's values, checked as a set is (against the new scene).
            let s = new_sim.summary();
            let mut trial = self.params.clone();
            trial.set_context(SceneContext {
                dimension: s.dimension,
                node_count: Some(s.node_count),
            });
            scene_physics.write_initial(&mut trial)?;
            trial.set_initial(
                "scene",
                crate::config::params_file::ParamValue::String(path),
            )?;
            trial.check_model()?;
            self.scene_changes.extend(trial.changes_since(self.params));
            *self.params = trial;
            *self.physics = Physics::from_store(self.params);
            Ok((new_sim, self.physics.clone()))
        }))
    }
}

/// Everything the node needs to start.
pub struct NodeSetup {
    /// Base name after remapping (`otm_sim`).
    pub name: String,
    /// Namespace after remapping (`/`).
    pub namespace: String,
    /// DDS domain (`ROS_DOMAIN_ID`).
    pub domain_id: u16,
    /// The parameters, with start-up values applied.
    pub params: ParamStore,
    /// The simulation to drive.
    pub sim: Box<dyn Simulation>,
    /// For LoadScene (None: the service answers that it cannot load).
    pub loader: Option<SceneLoader>,
    /// The recorder, if any.
    pub tap: Option<Box<dyn Tap>>,
    /// Workers of the simulation thread's rayon pool (0: none, the simulation has its own).
    pub threads: usize,
    /// Topic remapping rules (`-r FROM:=TO`).
    pub remaps: Vec<crate::config::ros_args::Remap>,
}

/// `ROS_DOMAIN_ID` as ROS 2 reads it (unset or empty = 0; 0..=232).
pub fn domain_id_from_env() -> anyhow::Result<u16> {
    match std::env::var("ROS_DOMAIN_ID") {
        Err(_) => Ok(0),
        Ok(s) if s.trim().is_empty() => Ok(0),
        Ok(s) => {
            let id: u16 = s
                .trim()
                .parse()
                .map_err(|_| anyhow!("ROS_DOMAIN_ID={s:?} is not an integer in 0..=232"))?;
            if id > 232 {
                return Err(anyhow!("ROS_DOMAIN_ID={id} is above 232"));
            }
            Ok(id)
        }
    }
}

/// The loop parameters in the store.
pub fn loop_params(p: &ParamStore) -> LoopParams {
    LoopParams {
        rate_hz: p.double("rate_hz"),
        real_time_factor: p.double("real_time_factor"),
        publish_every: p.integer("publish.every_n_ticks").max(1) as u64,
        density_smoothed: density_smoothed(p),
    }
}

fn qos(reliable: bool, depth: usize) -> QosProfile {
    let q = QosProfile::publisher_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth });
    if reliable {
        q.reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(50)),
        })
    } else {
        q.reliability(Reliability::BestEffort)
    }
}

struct Pubs {
    /// The cloud goes through a raw RustDDS writer for its acknowledgements; the node lists
    /// that writer in its `ros_discovery_info` entry (`ros2 node info`, rqt_graph), see
    /// [`list_cloud_writer`].
    points: CloudWriter,
    /// The cloud writer GUID the entry lists.
    points_listed: rustdds::GUID,
    nodes: Option<Publisher<PointCloud2>>,
    diagnostics: Publisher<DiagnosticArray>,
    clock: Publisher<Clock>,
    status: Publisher<SolverStatus>,
    parameter_events: Publisher<ParameterEvent>,
}

fn mk<M: serde::Serialize>(
    node: &mut Node,
    topic: &ros2_client::dds::rustdds::Topic,
) -> anyhow::Result<Publisher<M>> {
    node.create_publisher(topic, None)
        .map_err(|e| anyhow!("publisher on {}: {e:?}", topic.name()))
}

/// Lists the cloud writer in the node's `ros_discovery_info` entry, and after the writer was
/// recreated (a new GUID) lists the new one instead: one publisher of `~/material_points` in the
/// graph, the one that sends.
fn list_cloud_writer(node: &mut Node, pubs: &mut Pubs) {
    let now = pubs.points.guid();
    if now != pubs.points_listed {
        node.remove_writer(pubs.points_listed.into());
        node.add_writer(now.into());
        pubs.points_listed = now;
    }
}

fn wall_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// Runs the node until `shutdown` is set (SIGINT/SIGTERM) or the simulation is told to quit.
pub fn run(mut setup: NodeSetup, shutdown: Arc<AtomicBool>) -> anyhow::Result<()> {
    let node_name = NodeName::new(&setup.namespace, &setup.name)
        .map_err(|e| anyhow!("node name {}/{}: {e:?}", setup.namespace, setup.name))?;
    let fqn = node_name.fully_qualified_name();
    let context = Context::with_options(ContextOptions::new().domain_id(setup.domain_id))
        .context("creating the DDS participant")?;
    let mut node = context
        .new_node(
            node_name,
            // The node's own /rosout writer (super::rosout): ros2-client's keeps one line.
            NodeOptions::new()
                .enable_rosout(false)
                .start_parameter_services(false),
        )
        .map_err(|e| anyhow!("creating node {fqn}: {e:?}"))?;

    // Topic names after the `-r` rules (super::remap).
    let topic_name = |name: &str| -> anyhow::Result<Name> {
        let full = super::remap::resolve(&setup.remaps, &setup.namespace, &setup.name, name)
            .map_err(|e| anyhow!("{e}"))?;
        let (ns, base) = full.rsplit_once('/').unwrap_or(("", &full));
        Name::new(if ns.is_empty() { "/" } else { ns }, base)
            .map_err(|e| anyhow!("name {full}: {e:?}"))
    };
    let private = |base: &str| topic_name(&format!("~/{base}"));
    let absolute = |base: &str| topic_name(&format!("/{base}"));
    let publisher = |name: Name, pkg: &str, ty: &str, q: QosProfile| {
        let topic = node
            .create_topic(&name, MessageTypeName::new(pkg, ty), &q)
            .map_err(|e| anyhow!("topic {ty}: {e:?}"))?;
        anyhow::Ok(topic)
    };
    let t_points = publisher(
        private("material_points")?,
        "sensor_msgs",
        "PointCloud2",
        qos(true, 2),
    )?;
    let t_nodes = publisher(
        private("nodes")?,
        "sensor_msgs",
        "PointCloud2",
        qos(true, 2),
    )?;
    let t_diag = publisher(
        absolute("diagnostics")?,
        "diagnostic_msgs",
        "DiagnosticArray",
        qos(true, 10),
    )?;
    let t_clock = publisher(absolute("clock")?, "rosgraph_msgs", "Clock", qos(false, 1))?;
    let t_status = publisher(
        private("status")?,
        "otm_msgs",
        "SolverStatus",
        qos(true, 10),
    )?;
    let t_events = publisher(
        absolute("parameter_events")?,
        "rcl_interfaces",
        "ParameterEvent",
        qos(true, 1000),
    )?;
    // rcl's rosout profile: reliable, transient local, keep last 1000.
    let t_rosout = publisher(
        absolute("rosout")?,
        "rcl_interfaces",
        "Log",
        qos(true, 1000).durability(Durability::TransientLocal),
    )?;
    // The services and the cloud writer, on raw RustDDS endpoints of the same participant.
    let participant = context.domain_participant();
    let dds_qos = rustdds::QosPolicyBuilder::new().build();
    let dds_pub = participant
        .create_publisher(&dds_qos)
        .context("DDS publisher for services")?;
    let points = CloudWriter::new(&participant, &dds_pub, &t_points)
        .context("the ~/material_points writer")?;
    node.add_writer(points.guid().into());
    let pubs = Pubs {
        points_listed: points.guid(),
        points,
        nodes: if setup.params.boolean("publish.nodes") {
            Some(mk(&mut node, &t_nodes)?)
        } else {
            None
        },
        diagnostics: mk(&mut node, &t_diag)?,
        clock: mk(&mut node, &t_clock)?,
        status: mk(&mut node, &t_status)?,
        parameter_events: mk(&mut node, &t_events)?,
    };
    let mut pubs = pubs;

    // The services: request readers through the ros2-client node (so they are in its
    // ros_discovery_info entry), reply writers raw RustDDS (see super::service).
    let mut param_services = ParamServices::new(&participant, &dds_pub, &mut node, &fqn)
        .context("parameter services")?;
    let mut control = ControlServices::new(&participant, &dds_pub, &mut node, &fqn)
        .context("control services")?;

    let mut physics = Physics::from_store(&setup.params);
    let mut looping = loop_params(&setup.params);
    let mut sim = SimThread::spawn(
        std::mem::replace(&mut setup.sim, Box::new(Idle)),
        physics.clone(),
        looping.clone(),
        setup.threads,
    )
    .context("starting the simulation thread")?;

    let table = super::remap::topic_table(&setup.remaps, &setup.namespace, &setup.name)
        .map_err(|e| anyhow!("{e}"))?;
    let mut tap = setup
        .tap
        .take()
        .map(|t| Box::new(super::remap::RemappedTap::new(t, table)) as Box<dyn Tap>);
    let rosout = super::rosout::Rosout::new(Some(mk(&mut node, &t_rosout)?), &setup.name);
    use crate::msgs::log_level::{ERROR, INFO, WARN};
    let recorder = tap.as_ref().map(|t| t.state()).unwrap_or_default();
    for line in start_lines(
        &fqn,
        setup.domain_id,
        setup.params.string("scene"),
        &recorder,
        &looping,
    ) {
        rosout.log(&mut tap, INFO, &line);
    }
    for w in super::remap::unmatched_rule_warnings(&setup.remaps, &setup.namespace, &setup.name) {
        rosout.log(&mut tap, WARN, &w);
    }

    let mut last: Option<TickOutput> = None;
    let mut warned = diagnostics::Warnings::default();
    let mut stats = PublisherStats::default();
    let mut timings = CloudTimings::default();
    // When /diagnostics last went out (None: due now).
    let mut last_diag: Option<Instant> = None;
    let mut loads = Loads {
        loader: setup.loader.take(),
        inflight: None,
    };
    let mut params = setup.params;

    // Whether a recorder failure has been said on /rosout (once, as soon as it happens).
    let mut recorder_failure_said = false;
    while !shutdown.load(Ordering::SeqCst) {
        // 0. A recorder that cannot record says so at once: /rosout now, /diagnostics now.
        if !recorder_failure_said
            && let Some(RecorderState::Failed(reason)) = tap.as_ref().map(|t| t.state())
        {
            recorder_failure_said = true;
            rosout.log(
                &mut tap,
                ERROR,
                &format!("recorder stopped, the simulation goes on without a bag: {reason}"),
            );
            last_diag = None;
        }
        // 1. Services.
        let (changes, warnings) = param_services.poll(&mut params);
        for m in warnings {
            // Rate-limited: any peer can cause these at any rate.
            rosout.log_limited(&mut tap, "parameter services", WARN, &m);
            warned.push(&m);
        }
        if !changes.is_empty() {
            if let Err(m) = publish_event(&pubs, &mut tap, &fqn, &changes) {
                rosout.log(&mut tap, WARN, &m);
                warned.push(&m);
            }
            let p = Physics::from_store(&params);
            if p != physics {
                physics = p.clone();
                let _ = sim.commands.send(Command::Physics(p));
            }
            let l = loop_params(&params);
            if l != looping {
                looping = l.clone();
                let _ = sim.commands.send(Command::Loop(l));
            }
            if params.boolean("publish.nodes") && pubs.nodes.is_none() {
                pubs.nodes = mk(&mut node, &t_nodes).ok();
            }
        }
        let commands = sim.commands.clone();
        let mut send = |c: Command| commands.send(c).is_ok();
        let mut scene_changes: Vec<Change> = Vec::new();
        let mut turn = TurnLoads {
            loads: &mut loads,
            params: &mut params,
            physics: &mut physics,
            scene_changes: &mut scene_changes,
        };
        let current = sim.state.load(Ordering::SeqCst);
        let warnings = control.poll(current, &mut send, &mut turn);
        for m in warnings {
            rosout.log_limited(&mut tap, "control services", WARN, &m);
            warned.push(&m);
        }
        if !scene_changes.is_empty() {
            // LoadScene set the new scene's values.
            if let Err(m) = publish_event(&pubs, &mut tap, &fqn, &scene_changes) {
                rosout.log(&mut tap, WARN, &m);
                warned.push(&m);
            }
        }

        // 2. Tick outputs (bounded wait: also paces this loop).
        match sim.outputs.recv_timeout(Duration::from_millis(5)) {
            Ok(out) => {
                let quitting = out.state == simulation_state::QUITTING;
                let unpublished =
                    publish_tick(&mut pubs, &mut tap, &fqn, &params, &out, &mut timings);
                for w in out.warnings.iter().chain(&unpublished) {
                    rosout.log(&mut tap, WARN, w);
                    warned.push(w);
                }
                if let Some(e) = &out.error {
                    rosout.log(
                        &mut tap,
                        ERROR,
                        &format!("solver error (simulation paused): {e}"),
                    );
                }
                last = Some(out);
                if quitting {
                    break;
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                rosout.log(&mut tap, ERROR, "the simulation thread ended");
                break;
            }
        }

        // 3. The cloud in flight: acknowledged yet? (never blocks)
        pubs.points.poll(Instant::now());
        list_cloud_writer(&mut node, &mut pubs);

        // 4. Diagnostics at their period, read every turn: a new period counts from the last
        // message (a shorter one is in force at once, not after the old period has run out).
        let period = Duration::from_secs_f64(params.double("diagnostic_updater.period"));
        if last_diag.is_none_or(|t| t.elapsed() >= period) {
            last_diag = Some(Instant::now());
            rosout.flush_suppressed(&mut tap, Duration::from_secs(1));
            timings.fill(&mut stats, pubs.points.report());
            let recorder = tap.as_ref().map_or(RecorderState::Disabled, |t| t.state());
            let services = {
                let a = param_services.stats();
                let b = control.stats();
                super::service::ServerStats {
                    answered: a.answered + b.answered,
                    malformed: a.malformed + b.malformed,
                    unmatched_replies: a.unmatched_replies + b.unmatched_replies,
                }
            };
            let msg = diagnostics::build(&DiagnosticsInput {
                node_name: &setup.name,
                node_fqn: &fqn,
                tick: last.as_ref(),
                rate_hz: looping.rate_hz,
                real_time_factor: looping.real_time_factor,
                publisher: &stats,
                services,
                warnings: &warned,
                recorder: &recorder,
                stamp: Time::from_seconds(last.as_ref().map_or(0.0, |t| t.summary.time)),
            });
            record(&mut tap, "/diagnostics", &msg);
            if let Err(e) = pubs.diagnostics.publish(msg) {
                let m = format!("/diagnostics not published: {e:?}");
                rosout.log(&mut tap, WARN, &m);
                warned.push(&m);
            }
        }
    }
    rosout.log(&mut tap, INFO, &format!("{fqn} shutting down"));
    sim.shutdown();
    Ok(())
}

fn record<M: RosMessage>(tap: &mut Option<Box<dyn Tap>>, topic: &str, msg: &M) {
    if let Some(t) = tap.as_mut()
        && let Ok(bytes) = msg.to_cdr()
    {
        t.message(topic, M::ROS_NAME, &bytes, wall_ns());
    }
}

/// Publishes (and records) a `/parameter_events` message; `Err` is the warning to log.
fn publish_event(
    pubs: &Pubs,
    tap: &mut Option<Box<dyn Tap>>,
    fqn: &str,
    changes: &[Change],
) -> Result<(), String> {
    let event = ParameterEvent {
        stamp: Time::from_nanos(wall_ns()),
        node: fqn.to_owned(),
        new_parameters: vec![],
        changed_parameters: changes
            .iter()
            .map(|(name, _, new)| Parameter {
                name: name.clone(),
                value: to_wire(new),
            })
            .collect(),
        deleted_parameters: vec![],
    };
    record(tap, "/parameter_events", &event);
    pubs.parameter_events
        .publish(event)
        .map_err(|e| format!("/parameter_events not published: {e:?}"))
}

/// Per-tick timings of the cloud path and the last cloud's size.
#[derive(Default)]
struct CloudTimings {
    clouds: u64,
    last_bytes: usize,
    last_points: usize,
    /// Material points in the simulation when the last cloud was built.
    last_total: usize,
    /// The decimation stride of the last cloud (1: all MPs).
    last_stride: usize,
    /// `publish.max_points` when the last cloud was built (0: no limit).
    last_max_points: usize,
    build: Recent,
    write: Recent,
    record: Recent,
}

impl CloudTimings {
    fn fill(&self, stats: &mut PublisherStats, report: &super::delivery::DeliveryReport) {
        stats.clouds = self.clouds;
        stats.last_cloud_bytes = self.last_bytes;
        stats.last_cloud_points = self.last_points;
        stats.points_in_simulation = self.last_total;
        stats.decimation_stride = self.last_stride.max(1);
        stats.max_points = self.last_max_points;
        stats.delivery = report.clone();
        stats.build_seconds = (self.build.mean(), self.build.max());
        stats.write_seconds = (self.write.mean(), self.write.max());
        stats.record_seconds = (self.record.mean(), self.record.max());
    }
}

/// The node's first lines on stderr and `/rosout`, what a user needs to know at start (as
/// `ros2 bag record` says where it writes): the node's full name and DDS domain, the scene file
/// (the `scene` parameter), where the bag goes (or that recording is disabled), and the pace.
/// The first line says "started" (late subscribers of `/rosout` see it first: transient local).
fn start_lines(
    fqn: &str,
    domain: u16,
    scene: &str,
    recorder: &super::diagnostics::RecorderState,
    looping: &LoopParams,
) -> [String; 4] {
    use super::diagnostics::RecorderState;
    let scene = if scene.is_empty() {
        "none (a simulation built in-process)".to_owned()
    } else {
        scene.to_owned()
    };
    let bag = match recorder {
        RecorderState::Recording { path, .. } => format!("recording to bag {path}"),
        RecorderState::Failed(reason) => format!("recording failed: {reason}"),
        RecorderState::Disabled => "recording disabled".to_owned(),
    };
    [
        format!("node {fqn} started on DDS domain {domain}"),
        format!("scene: {scene}"),
        bag,
        format!(
            "ticking at {} Hz, real-time factor {}",
            looping.rate_hz, looping.real_time_factor
        ),
    ]
}

/// Publishes (and records) one tick's messages. Returns the warnings for `/rosout` and
/// `/diagnostics`: a cloud that could not be built (`/clock` and `~/status` have gone out; a
/// material-point cloud that fails skips the tick's `~/nodes` too).
fn publish_tick(
    pubs: &mut Pubs,
    tap: &mut Option<Box<dyn Tap>>,
    fqn: &str,
    params: &ParamStore,
    out: &TickOutput,
    timings: &mut CloudTimings,
) -> Vec<String> {
    let mut warnings = Vec::new();
    let stamp = Time::from_seconds(out.summary.time);
    let clock = Clock { clock: stamp };
    record(tap, "/clock", &clock);
    let _ = pubs.clock.publish(clock);

    let status = node_status(out, params.string("frame_id"), params.string("accuracy"));
    record(tap, &format!("{fqn}/status"), &status);
    let _ = pubs.status.publish(status);

    if let Some(snap) = &out.snapshot {
        let frame = params.string("frame_id");
        let t0 = Instant::now();
        // publish.max_points: a subset a stock subscriber can take (read every cloud, so a
        // change applies at the next one).
        let max_points = usize::try_from(params.integer("publish.max_points")).unwrap_or(0);
        let stride = decimation_stride(snap.points.len(), max_points);
        // The smoothed density comes with the snapshot (computed on the simulation thread).
        let smoothed = out.density_smoothed.as_deref().map(Smoothed::Given);
        let cloud = match points_cloud_with(snap, frame, stride, smoothed) {
            Ok(c) => c,
            Err(e) => {
                warnings.push(format!("{fqn}/material_points not published: {e}"));
                return warnings;
            }
        };
        let t1 = Instant::now();
        timings.build.push((t1 - t0).as_secs_f64());
        timings.last_bytes = cloud.data.len();
        timings.last_points = cloud.width as usize * cloud.height as usize;
        timings.last_total = snap.points.len();
        timings.last_stride = stride;
        timings.last_max_points = max_points;
        // The recorder gets the cloud as published (the subset, if any): the bag replays what
        // subscribers saw; the full state is in the headless runner's --final-csv and snapshots.
        record(tap, &format!("{fqn}/material_points"), &cloud);
        if tap.is_some() {
            timings.record.push(t1.elapsed().as_secs_f64());
        }
        timings.clouds += 1;
        // Written now, or waiting for the previous cloud's acknowledgement (never blocks).
        let written = pubs.points.report().written;
        pubs.points.offer(cloud, Instant::now());
        if pubs.points.report().written > written {
            timings.write.push(pubs.points.report().last_write_seconds);
        }
        if let Some(p) = &pubs.nodes
            && params.boolean("publish.nodes")
        {
            match nodes_cloud(snap, frame) {
                Ok(cloud) => {
                    record(tap, &format!("{fqn}/nodes"), &cloud);
                    let _ = p.publish(cloud);
                }
                Err(e) => warnings.push(format!("{fqn}/nodes not published: {e}")),
            }
        }
    }
    warnings
}

/// A placeholder left in [`NodeSetup::sim`] after the real one moved to its thread.
struct Idle;

impl Simulation for Idle {
    fn advance(&mut self, _: f64) -> Result<u32, SimError> {
        Err(SimError::Unavailable("no simulation".into()))
    }
    fn summary(&self) -> super::tick_loop::StepReport {
        super::tick_loop::StepReport::default()
    }
    fn snapshot(&self) -> Snapshot {
        Snapshot::default()
    }
    fn apply(&mut self, _: &Physics) -> Result<(), SimError> {
        Ok(())
    }
    fn reset(&mut self) {}
}
