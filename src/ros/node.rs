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
use super::param_services::{ParamServices, to_wire};
use super::params::{Change, ParamStore};
use super::sim::{
    AdvectionParams, Command, LoopParams, PhysicsParams, SimThread, Simulation, Snapshot,
    TickOutput,
};
use crate::msgs::sim_srv::simulation_state;
use crate::msgs::{
    Clock, DiagnosticArray, Header, Parameter, ParameterEvent, PointCloud2, RosMessage,
    SolverStatus, Time,
};

/// Something that sees every message the node publishes (the recorder). `topic` is the full ROS
/// name after remapping (`/otm_sim/material_points`, `/diagnostics`, `/clock`, `/otm_sim/status`,
/// `/parameter_events`, `/rosout`), `ros_type` `pkg/msg/Type`, `cdr` the serialized message with
/// its 4-byte encapsulation header, `time_ns` the publish time \[ns since the Unix epoch\]. Called
/// on the node thread: it must not block for long (hand the bytes to a writer thread).
pub trait Tap: Send {
    /// One published message.
    fn message(&mut self, topic: &str, ros_type: &str, cdr: &[u8], time_ns: i64);
    /// The recorder's state for `/diagnostics`.
    fn state(&self) -> RecorderState;
}

/// Builds a new simulation from a scene path (LoadScene); the physics parameters are the scene's.
/// Runs on a background thread of its own (a load may take seconds); its `Err` is the reply a
/// remote caller gets, so it must not quote the file (see [`crate::config::scene_file`]).
pub type SceneLoader =
    Arc<dyn Fn(&str) -> Result<(Box<dyn Simulation>, SceneDefaults), String> + Send + Sync>;

/// What a background scene load sends back.
type Loaded = Result<(Box<dyn Simulation>, SceneDefaults), String>;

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
    physics: &'a mut PhysicsParams,
    scene_changes: &'a mut Vec<Change>,
}

impl super::control::SceneLoads for TurnLoads<'_> {
    fn start(&mut self, path: &str) -> Result<(), String> {
        self.loads.start(path)
    }

    fn finished(&mut self) -> Option<super::control::LoadOutcome> {
        let (path, loaded) = self.loads.take_finished()?;
        Some(loaded.and_then(|(new_sim, defaults)| {
            let mut trial = self.params.clone();
            apply_scene_defaults(&mut trial, &defaults)?;
            trial.set_initial(
                "scene",
                crate::config::params_file::ParamValue::String(path),
            )?;
            self.scene_changes.extend(trial.changes_since(self.params));
            *self.params = trial;
            *self.physics = physics_params(self.params);
            Ok((new_sim, self.physics.clone()))
        }))
    }
}

/// The parameter values a scene sets (kappa and the advection field).
#[derive(Clone, Debug, PartialEq)]
pub struct SceneDefaults {
    /// Diffusivity \[m^2/s\].
    pub kappa: f64,
    /// The advection field.
    pub advection: AdvectionParams,
    /// The accuracy preset.
    pub accuracy: String,
    /// The solver settings (the preset with the scene's overrides): the `solver.*` values.
    pub solver: crate::solver::Settings,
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

/// The physics parameters in the store.
pub fn physics_params(p: &ParamStore) -> PhysicsParams {
    PhysicsParams {
        kappa: p.double("kappa"),
        advection: AdvectionParams {
            kind: p.string("advection.type").to_owned(),
            angular_velocity: p.vector3("advection.angular_velocity"),
            center: p.vector3("advection.center"),
            velocity: p.vector3("advection.velocity"),
            period: p.double("advection.period"),
            amplitude: p.double("advection.amplitude"),
            scale: p.double("advection.scale"),
        },
        accuracy: p.string("accuracy").to_owned(),
        solver: super::params::solver_settings(p),
    }
}

/// The loop parameters in the store.
pub fn loop_params(p: &ParamStore) -> LoopParams {
    LoopParams {
        rate_hz: p.double("rate_hz"),
        real_time_factor: p.double("real_time_factor"),
        publish_every: p.integer("publish.every_n_ticks").max(1) as u64,
    }
}

/// Sets the scene's values as start-up values of `kappa`, `advection.*` and `accuracy`.
pub fn apply_scene_defaults(p: &mut ParamStore, d: &SceneDefaults) -> Result<(), String> {
    use crate::config::params_file::ParamValue as V;
    p.set_initial("kappa", V::Double(d.kappa))?;
    p.set_initial("advection.type", V::String(d.advection.kind.clone()))?;
    p.set_initial(
        "advection.angular_velocity",
        V::DoubleArray(d.advection.angular_velocity.to_vec()),
    )?;
    p.set_initial(
        "advection.center",
        V::DoubleArray(d.advection.center.to_vec()),
    )?;
    p.set_initial(
        "advection.velocity",
        V::DoubleArray(d.advection.velocity.to_vec()),
    )?;
    p.set_initial("advection.period", V::Double(d.advection.period))?;
    p.set_initial("advection.amplitude", V::Double(d.advection.amplitude))?;
    p.set_initial("advection.scale", V::Double(d.advection.scale))?;
    p.set_initial("accuracy", V::String(d.accuracy.clone()))?;
    super::params::set_solver_initial(p, &d.solver)?;
    Ok(())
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

    let mut physics = physics_params(&setup.params);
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
    rosout.log(
        &mut tap,
        INFO,
        &format!(
            "{fqn} started (domain {}): {} Hz, real-time factor {}",
            setup.domain_id, looping.rate_hz, looping.real_time_factor
        ),
    );

    let mut last: Option<TickOutput> = None;
    let mut stats = PublisherStats::default();
    let mut timings = CloudTimings::default();
    let mut next_diag = Instant::now();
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
            next_diag = Instant::now();
        }
        // 1. Services.
        let (changes, warnings) = param_services.poll(&mut params);
        for m in warnings {
            // Rate-limited: any peer can cause these at any rate.
            rosout.log_limited(&mut tap, "parameter services", WARN, &m);
        }
        if !changes.is_empty() {
            publish_event(&pubs, &mut tap, &fqn, &changes);
            let p = physics_params(&params);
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
        }
        if !scene_changes.is_empty() {
            // LoadScene set the new scene's values.
            publish_event(&pubs, &mut tap, &fqn, &scene_changes);
        }

        // 2. Tick outputs (bounded wait: also paces this loop).
        match sim.outputs.recv_timeout(Duration::from_millis(5)) {
            Ok(out) => {
                let quitting = out.state == simulation_state::QUITTING;
                publish_tick(&mut pubs, &mut tap, &fqn, &params, &out, &mut timings);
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

        // 4. Diagnostics at their period.
        if Instant::now() >= next_diag {
            rosout.flush_suppressed(&mut tap, Duration::from_secs(1));
            timings.fill(&mut stats, pubs.points.report());
            let period = params.double("diagnostic_updater.period");
            next_diag = Instant::now() + Duration::from_secs_f64(period);
            let recorder = tap.as_ref().map_or(RecorderState::Disabled, |t| t.state());
            let services = {
                let a = param_services.stats();
                let b = control.stats();
                super::service::ServerStats {
                    answered: a.answered + b.answered,
                    malformed: a.malformed + b.malformed,
                    unmatched_replies: a.unmatched_replies + b.unmatched_replies,
                    oversized_replies: a.oversized_replies + b.oversized_replies,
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
                recorder: &recorder,
                stamp: Time::from_seconds(last.as_ref().map_or(0.0, |t| t.summary.time)),
            });
            record(&mut tap, "/diagnostics", &msg);
            if let Err(e) = pubs.diagnostics.publish(msg) {
                eprintln!("/diagnostics not published: {e:?}");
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

fn publish_event(pubs: &Pubs, tap: &mut Option<Box<dyn Tap>>, fqn: &str, changes: &[Change]) {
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
    if let Err(e) = pubs.parameter_events.publish(event) {
        eprintln!("/parameter_events not published: {e:?}");
    }
}

/// The node's `~/status`: the tick's step report with the tick's timing.
pub fn node_status(out: &TickOutput, frame_id: &str, accuracy: &str) -> SolverStatus {
    SolverStatus {
        substeps: out.substeps,
        step_wall_time: out.step_wall,
        real_time_factor: out.achieved_rtf,
        tick_rate: out.achieved_rate_hz,
        short_ticks: out.short_ticks,
        late_ticks: out.late_ticks,
        paused: out.state != simulation_state::PLAYING,
        ..solver_status(&out.summary, frame_id, accuracy)
    }
}

/// The `otm_msgs/SolverStatus` of a step report (the headless bag's; the node's through
/// [`node_status`]): the timing fields are 0 / false, as for a run without ticks.
pub fn solver_status(
    r: &crate::solver::StepReport,
    frame_id: &str,
    accuracy: &str,
) -> SolverStatus {
    SolverStatus {
        header: Header {
            stamp: Time::from_seconds(r.time),
            frame_id: frame_id.to_owned(),
        },
        sim_time: r.time,
        step: r.step,
        dt: r.dt,
        dt_limit_diffusive: r.dt_limit_diffusive,
        dt_limit_advective: r.dt_limit_advective,
        dt_limit_displacement: r.dt_limit_displacement,
        dt_limit_wall: r.dt_limit_wall,
        dt_limited_by: r.dt_limited_by.as_str().to_owned(),
        kappa: r.kappa,
        node_count: r.node_count as u64,
        point_count: r.point_count as u64,
        total_mass: r.total_mass,
        mass_drift: r.mass_drift,
        mean_density: r.mean_density,
        occupied_volume: r.occupied_volume,
        max_node_radius: r.max_node_radius,
        second_moment: r.second_moment,
        min_det_f: r.min_det_f,
        newton_iterations_max: r.newton_iterations_max,
        newton_fallbacks: r.newton_fallbacks,
        neighbourhood_growths: r.neighborhood_growths,
        failed_solves: u32::try_from(r.failed_solves).unwrap_or(u32::MAX),
        rebuilds: r.rebuilds,
        rejected_steps: r.rejected_steps,
        under_resolved: r.under_resolved,
        spill_ratio: r.spill_ratio,
        spill_measured: r.spill_measured,
        nodes_projected: r.nodes_projected,
        points_projected: r.points_projected,
        accuracy: accuracy.to_owned(),
        ..SolverStatus::default()
    }
}

/// The PointCloud2 of a snapshot's material points: x y z density volume mass, FLOAT32.
pub fn points_cloud(snapshot: &Snapshot, frame_id: &str) -> PointCloud2 {
    points_cloud_subset(snapshot, frame_id, 1)
}

/// The decimation stride for `publish.max_points`: every `k`-th material point, `k = ceil(n /
/// max_points)`, so that at most `max_points` of the `n` are published; 1 (all) when
/// `max_points` is 0 (no limit) or `n <= max_points`.
pub fn decimation_stride(n: usize, max_points: usize) -> usize {
    if max_points == 0 || n <= max_points {
        1
    } else {
        n.div_ceil(max_points)
    }
}

/// The material points a cloud with decimation stride `stride` carries: indices `0, k, 2k, ...`
/// below `n` (`ceil(n / k)` of them). Deterministic (the same `n` and `k` give the same rows
/// every tick, so a viewer's points do not flicker) and spread evenly over the solver's MP order,
/// which follows the scene's lattice: the subset covers the body uniformly, each point with its
/// own values (nothing averaged).
pub fn subset_indices(n: usize, stride: usize) -> impl Iterator<Item = usize> {
    (0..n).step_by(stride.max(1))
}

/// The PointCloud2 of every `stride`-th material point of a snapshot (see [`subset_indices`];
/// 1: all): x y z density volume mass, FLOAT32, each row the MP's own values.
pub fn points_cloud_subset(snapshot: &Snapshot, frame_id: &str, stride: usize) -> PointCloud2 {
    let n = snapshot.points.len();
    // All MPs: the snapshot's own columns, no copy.
    fn pick(v: &[f64], n: usize, stride: usize) -> std::borrow::Cow<'_, [f64]> {
        if stride <= 1 {
            std::borrow::Cow::Borrowed(v)
        } else {
            subset_indices(n, stride)
                .map(|i| v.get(i).copied().unwrap_or(f64::NAN))
                .collect()
        }
    }
    let col = |k: usize| {
        subset_indices(n, stride)
            .map(|i| snapshot.points[i][k])
            .collect::<Vec<f64>>()
    };
    let (x, y, z) = (col(0), col(1), col(2));
    PointCloud2::from_columns(
        Header {
            stamp: Time::from_seconds(snapshot.time),
            frame_id: frame_id.to_owned(),
        },
        &[
            ("x", &x),
            ("y", &y),
            ("z", &z),
            ("density", &pick(&snapshot.densities, n, stride)),
            ("volume", &pick(&snapshot.volumes, n, stride)),
            ("mass", &pick(&snapshot.masses, n, stride)),
        ],
    )
    .unwrap_or_else(|e| {
        // Columns come from one solver state: equal lengths; only an absurd size fails.
        eprintln!("point cloud not built: {e}");
        PointCloud2::default()
    })
}

fn nodes_cloud(snapshot: &Snapshot, frame_id: &str) -> PointCloud2 {
    let col = |k: usize| snapshot.nodes.iter().map(|p| p[k]).collect::<Vec<f64>>();
    let (x, y, z) = (col(0), col(1), col(2));
    PointCloud2::from_columns(
        Header {
            stamp: Time::from_seconds(snapshot.time),
            frame_id: frame_id.to_owned(),
        },
        &[("x", &x), ("y", &y), ("z", &z)],
    )
    .unwrap_or_default()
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

fn publish_tick(
    pubs: &mut Pubs,
    tap: &mut Option<Box<dyn Tap>>,
    fqn: &str,
    params: &ParamStore,
    out: &TickOutput,
    timings: &mut CloudTimings,
) {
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
        let cloud = points_cloud_subset(snap, frame, stride);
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
            let cloud = nodes_cloud(snap, frame);
            record(tap, &format!("{fqn}/nodes"), &cloud);
            let _ = p.publish(cloud);
        }
    }
}

/// A placeholder left in [`NodeSetup::sim`] after the real one moved to its thread.
struct Idle;

impl Simulation for Idle {
    fn advance(&mut self, _: f64) -> Result<u32, String> {
        Err("no simulation".into())
    }
    fn summary(&self) -> super::sim::Summary {
        super::sim::Summary::default()
    }
    fn snapshot(&self) -> Snapshot {
        Snapshot::default()
    }
    fn apply(&mut self, _: &PhysicsParams) -> Result<(), String> {
        Ok(())
    }
    fn reset(&mut self) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` MPs on a line, MP i at x = i with density 2i, volume 3i, mass 4i (exact in FLOAT32).
    fn line(n: usize) -> Snapshot {
        let f = |k: f64| (0..n).map(|i| k * i as f64).collect::<Vec<f64>>();
        Snapshot {
            time: 1.5,
            points: (0..n).map(|i| [i as f64, 0.0, 0.0]).collect(),
            densities: f(2.0),
            volumes: f(3.0),
            masses: f(4.0),
            nodes: vec![],
        }
    }

    fn rows(c: &PointCloud2) -> Vec<[f32; 6]> {
        c.data
            .chunks_exact(24)
            .map(|r| {
                std::array::from_fn(|k| f32::from_le_bytes(r[4 * k..4 * k + 4].try_into().unwrap()))
            })
            .collect()
    }

    /// Every number of ~/status comes from its source field (the report's and the tick's) (distinct values: a field copied
    /// from the wrong one shows).
    #[test]
    fn solver_status_carries_the_step_report_and_the_tick() {
        let r = crate::solver::StepReport {
            time: 1.0,
            step: 2,
            dt: 3.0,
            dt_limit_diffusive: 4.0,
            dt_limit_advective: 5.0,
            dt_limit_displacement: 6.0,
            dt_limit_wall: 7.0,
            dt_limited_by: crate::solver::DtLimit::Wall,
            kappa: 8.0,
            node_count: 9,
            point_count: 10,
            total_mass: 11.0,
            mass_drift: 12.0,
            mean_density: 13.0,
            occupied_volume: 14.0,
            max_node_radius: 15.0,
            second_moment: 16.0,
            min_det_f: 17.0,
            newton_iterations_max: 18,
            newton_fallbacks: 19,
            neighborhood_growths: 20,
            failed_solves: 33,
            rebuilds: 21,
            rejected_steps: 22,
            nodes_projected: 23,
            points_projected: 24,
            spill_ratio: 25.0,
            spill_measured: 26.0,
            under_resolved: true,
            ..Default::default()
        };
        let out = TickOutput {
            summary: r.clone(),
            substeps: 27,
            step_wall: 28.0,
            achieved_rtf: 29.0,
            achieved_rate_hz: 30.0,
            short_ticks: 31,
            late_ticks: 32,
            state: simulation_state::PAUSED,
            ..TickOutput::default()
        };
        let s = node_status(&out, "map", "precise");
        assert_eq!(s.header.stamp, Time::from_seconds(1.0));
        assert_eq!(s.header.frame_id, "map");
        let floats = [
            s.sim_time,
            s.dt,
            s.dt_limit_diffusive,
            s.dt_limit_advective,
            s.dt_limit_displacement,
            s.dt_limit_wall,
            s.kappa,
            s.total_mass,
            s.mass_drift,
            s.mean_density,
            s.occupied_volume,
            s.max_node_radius,
            s.second_moment,
            s.min_det_f,
            s.spill_ratio,
            s.spill_measured,
            s.step_wall_time,
            s.real_time_factor,
            s.tick_rate,
        ];
        assert_eq!(
            floats,
            [
                1.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 17.0, 25.0,
                26.0, 28.0, 29.0, 30.0
            ]
        );
        let ints = [
            s.step,
            s.node_count,
            s.point_count,
            u64::from(s.newton_iterations_max),
            s.newton_fallbacks,
            s.neighbourhood_growths,
            u64::from(s.failed_solves),
            s.rebuilds,
            s.rejected_steps,
            s.nodes_projected,
            s.points_projected,
            u64::from(s.substeps),
            s.short_ticks,
            s.late_ticks,
        ];
        assert_eq!(ints, [2, 9, 10, 18, 19, 20, 33, 21, 22, 23, 24, 27, 31, 32]);
        assert_eq!(s.dt_limited_by, "wall");
        assert!(s.under_resolved && s.paused);
        assert_eq!(s.accuracy, "precise");
        let h = SolverStatus {
            substeps: 1,
            step_wall_time: 0.5,
            ..solver_status(&r, "map", "precise")
        };
        assert_eq!((h.substeps, h.step_wall_time, h.tick_rate), (1, 0.5, 0.0));
        // Without a tick the report's numbers are the same.
        assert_eq!((h.sim_time, h.dt_limited_by.as_str()), (1.0, "wall"));
    }

    #[test]
    fn the_subset_has_at_most_max_points_and_all_below_it() {
        for (n, max, want) in [
            (10, 0, 10),
            (10, 10, 10),
            (10, 20, 10),
            (10, 3, 3),
            (11, 3, 3),
            (12, 5, 4),
            (100_001, 1000, 991),
            (1_000_000, 100_000, 100_000),
            (999_999, 100_000, 100_000),
            (5, 1, 1),
        ] {
            let k = decimation_stride(n, max);
            let got = subset_indices(n, k).count();
            assert_eq!(got, want, "n {n}, max {max}, stride {k}");
            assert!(max == 0 || got <= max);
            // The largest stride that still fits: one less would exceed max_points.
            if k > 1 {
                assert!(
                    n.div_ceil(k - 1) > max,
                    "n {n}, max {max}: stride {k} too coarse"
                );
            }
        }
        assert_eq!(decimation_stride(0, 5), 1);
        assert_eq!(subset_indices(0, 3).count(), 0);
    }

    #[test]
    fn the_subset_is_deterministic_and_evenly_spread() {
        let (n, max) = (100_003, 1000);
        let k = decimation_stride(n, max);
        let a: Vec<usize> = subset_indices(n, k).collect();
        assert_eq!(a, subset_indices(n, k).collect::<Vec<_>>());
        // Equal gaps of k over the whole range: the first MP, and the last within k of the end.
        assert_eq!(a[0], 0);
        assert!(a.windows(2).all(|w| w[1] - w[0] == k));
        assert!(n - 1 - a[a.len() - 1] < k);
        // Every tenth of the index range holds a tenth of the subset (to one point).
        for d in 0..10 {
            let (lo, hi) = (d * n / 10, (d + 1) * n / 10);
            let c = a.iter().filter(|&&i| i >= lo && i < hi).count();
            assert!(c.abs_diff(a.len() / 10) <= 1, "decile {d}: {c}");
        }
    }

    #[test]
    fn subset_rows_are_the_mps_own_values() {
        let snap = line(1000);
        let full = points_cloud(&snap, "world");
        assert_eq!(full.width, 1000);
        let k = decimation_stride(1000, 64);
        assert_eq!(k, 16);
        let sub = points_cloud_subset(&snap, "world", k);
        assert_eq!(sub.width, 63);
        assert_eq!(sub.height, 1);
        assert_eq!(sub.fields.len(), 6);
        assert_eq!(sub.header.stamp, full.header.stamp);
        let (f, s) = (rows(&full), rows(&sub));
        for (j, r) in s.iter().enumerate() {
            assert_eq!(*r, f[j * k], "row {j}");
            let i = (j * k) as f32;
            assert_eq!(*r, [i, 0.0, 0.0, 2.0 * i, 3.0 * i, 4.0 * i]);
        }
    }
}
