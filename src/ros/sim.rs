//! The simulation thread: drives a [`Simulation`] at a fixed tick rate on its own thread (with
//! its own rayon pool), takes [`Command`]s over a channel and sends [`TickOutput`]s back.
//!
//! Each tick advances simulated time by `real_time_factor / rate_hz` (the solver takes as many
//! substeps as stability needs). Ticks are scheduled every `1 / rate_hz` of wall time; a tick that
//! overruns is never skipped or shortened: the next one starts at once and the schedule restarts
//! from there (no burst to catch up), so the achieved real-time factor drops and is reported.
//! Parameter changes are applied between ticks, i.e. at the next step.
//!
//! The output channel is bounded: when the publisher side is behind, a tick's output is dropped
//! (counted in [`TickOutput::dropped_outputs`]) rather than blocking the solver.

use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::msgs::sim_srv::{SimResult, result_code, simulation_state};

/// The advection field as the parameters give it (3-D; 2-D scenes use x, y and the z rotation).
#[derive(Clone, Debug, PartialEq)]
pub struct AdvectionParams {
    /// `none`, `rigid` or `swirl`.
    pub kind: String,
    /// Angular velocity \[rad/s\].
    pub angular_velocity: [f64; 3],
    /// Rotation centre \[m\].
    pub center: [f64; 3],
    /// Translation velocity \[m/s\].
    pub velocity: [f64; 3],
    /// Swirl: reversal period \[s\].
    pub period: f64,
    /// Swirl: rate \[1/s\].
    pub amplitude: f64,
    /// Swirl: cube side \[m\].
    pub scale: f64,
}

/// The parameters that change the physics (applied by [`Simulation::apply`]).
#[derive(Clone, Debug, PartialEq)]
pub struct PhysicsParams {
    /// Diffusivity \[m^2/s\].
    pub kappa: f64,
    /// The advection field.
    pub advection: AdvectionParams,
    /// Accuracy preset name.
    pub accuracy: String,
    /// The solver settings (the preset's, with the `solver.*` parameters applied).
    pub solver: crate::solver::Settings,
}

/// The parameters of the tick loop.
#[derive(Clone, Debug, PartialEq)]
pub struct LoopParams {
    /// Tick rate \[Hz\].
    pub rate_hz: f64,
    /// Requested simulated seconds per wall second \[1\].
    pub real_time_factor: f64,
    /// Snapshot every N ticks \[ticks\].
    pub publish_every: u64,
}

/// A copy of the state for publishing: the solver's own snapshot (one array per field).
pub use crate::solver::Snapshot;

/// The numbers of the last solver step that the node reports (a copy of the solver's step report).
#[derive(Clone, Debug, Default, PartialEq)]
#[allow(missing_docs)]
pub struct Summary {
    /// \[s\]
    pub time: f64,
    pub step: u64,
    /// \[s\]
    pub dt: f64,
    /// \[s\]
    pub dt_limit_diffusive: f64,
    /// \[s\]
    pub dt_limit_advective: f64,
    /// \[s\]
    pub dt_limit_displacement: f64,
    /// \[m^2/s\]
    pub kappa: f64,
    pub node_count: usize,
    pub point_count: usize,
    /// \[kg\]
    pub total_mass: f64,
    /// (M - M0) / M0 \[1\]
    pub mass_drift: f64,
    /// \[kg/m^D\]
    pub mean_density: f64,
    /// \[m^D\]
    pub occupied_volume: f64,
    /// \[m\]
    pub max_node_radius: f64,
    /// \[kg m^2\]
    pub second_moment: f64,
    pub min_det_f: f64,
    pub newton_iterations_max: u32,
    pub newton_fallbacks: u64,
    pub neighbourhood_growths: u64,
    pub rebuilds: u64,
    pub rejected_steps: u64,
    pub nodes_projected: u64,
    pub under_resolved: bool,
    /// 2 or 3.
    pub dimension: usize,
}

/// What the node drives: the solver (see `solver_sim.rs`) or a test double.
pub trait Simulation: Send {
    /// Advances simulated time by exactly `duration` \[s\]; returns the substeps taken.
    fn advance(&mut self, duration: f64) -> Result<u32, String>;
    /// The last step's numbers.
    fn summary(&self) -> Summary;
    /// A copy of the state.
    fn snapshot(&self) -> Snapshot;
    /// Applies changed physics parameters (at the next step); `Err` leaves the old ones.
    fn apply(&mut self, params: &PhysicsParams) -> Result<(), String>;
    /// Back to the initial state at t = 0 (current parameters kept).
    fn reset(&mut self);
}

/// A request to the simulation thread.
pub enum Command {
    /// New physics parameters.
    Physics(PhysicsParams),
    /// New loop parameters.
    Loop(LoopParams),
    /// `simulation_interfaces/SetSimulationState`.
    SetState(u8, Sender<SimResult>),
    /// `simulation_interfaces/ResetSimulation`.
    Reset(Sender<SimResult>),
    /// `simulation_interfaces/StepSimulation` (only while paused).
    Step(u64, Sender<SimResult>),
    /// Replace the simulation and its physics parameters (LoadScene).
    Replace(Box<dyn Simulation>, PhysicsParams, Sender<SimResult>),
    /// End the thread.
    Shutdown,
}

/// What one tick produced.
#[derive(Clone, Debug, Default)]
pub struct TickOutput {
    /// Ticks since start.
    pub tick: u64,
    /// The last step's numbers.
    pub summary: Summary,
    /// Solver substeps in this tick.
    pub substeps: u32,
    /// Wall time of this tick's solver work \[s\].
    pub step_wall: f64,
    /// Achieved ticks per wall second over the last second \[Hz\].
    pub achieved_rate_hz: f64,
    /// Achieved simulated seconds per wall second over the last second \[1\].
    pub achieved_rtf: f64,
    /// Ticks that started late (overran their period) since start.
    pub late_ticks: u64,
    /// Outputs dropped because the publisher was behind, since start.
    pub dropped_outputs: u64,
    /// `simulation_interfaces/SimulationState` value.
    pub state: u8,
    /// The last solver error, if the last tick failed.
    pub error: Option<String>,
    /// The state, every `publish_every` ticks.
    pub snapshot: Option<Snapshot>,
}

/// The running simulation thread.
pub struct SimThread {
    /// Commands in.
    pub commands: Sender<Command>,
    /// Tick outputs out.
    pub outputs: Receiver<TickOutput>,
    /// The current `SimulationState` value, updated as soon as it changes.
    pub state: Arc<AtomicU8>,
    handle: Option<JoinHandle<()>>,
}

impl SimThread {
    /// Starts the thread. `threads > 0` runs it inside a rayon pool of that many named workers;
    /// 0 runs it bare, for a simulation with its own pool (the solver has one: `Settings::threads`).
    pub fn spawn(
        sim: Box<dyn Simulation>,
        physics: PhysicsParams,
        looping: LoopParams,
        threads: usize,
    ) -> std::io::Result<Self> {
        let (ctx, crx) = mpsc::channel();
        // Two outputs in flight at most: the publisher is never more than a tick behind.
        let (otx, orx) = mpsc::sync_channel(2);
        let state = Arc::new(AtomicU8::new(simulation_state::PLAYING));
        let shared = state.clone();
        let handle = std::thread::Builder::new()
            .name("otm-sim".into())
            .spawn(move || {
                let mut looper = LoopState::new(sim, physics, looping, otx, shared);
                if threads == 0 {
                    // The simulation brings its own pool (the solver does).
                    return looper.run(crx);
                }
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .thread_name(|i| format!("otm-solver-{i}"))
                    .build();
                match pool {
                    Ok(pool) => pool.install(|| looper.run(crx)),
                    Err(e) => {
                        eprintln!("otm-sim: no rayon pool ({e}); running on the global pool");
                        looper.run(crx)
                    }
                }
            })?;
        Ok(Self {
            commands: ctx,
            outputs: orx,
            state,
            handle: Some(handle),
        })
    }

    /// Stops the thread and waits for it.
    pub fn shutdown(&mut self) {
        let _ = self.commands.send(Command::Shutdown);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl Drop for SimThread {
    fn drop(&mut self) {
        self.shutdown();
    }
}

struct LoopState {
    sim: Box<dyn Simulation>,
    physics: PhysicsParams,
    looping: LoopParams,
    out: SyncSender<TickOutput>,
    state: u8,
    shared_state: Arc<AtomicU8>,
    tick: u64,
    late_ticks: u64,
    dropped: u64,
    window: Vec<(Instant, f64)>,
}

impl LoopState {
    fn new(
        mut sim: Box<dyn Simulation>,
        physics: PhysicsParams,
        looping: LoopParams,
        out: SyncSender<TickOutput>,
        shared_state: Arc<AtomicU8>,
    ) -> Self {
        if let Err(e) = sim.apply(&physics) {
            eprintln!("otm-sim: initial parameters rejected by the solver: {e}");
        }
        Self {
            sim,
            physics,
            looping,
            out,
            state: simulation_state::PLAYING,
            shared_state,
            tick: 0,
            late_ticks: 0,
            dropped: 0,
            window: Vec::new(),
        }
    }

    fn set_state(&mut self, state: u8) {
        self.state = state;
        self.shared_state.store(state, Ordering::SeqCst);
    }

    fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.looping.rate_hz.max(1e-3))
    }

    fn run(&mut self, commands: Receiver<Command>) {
        let mut next = Instant::now();
        loop {
            // Sleep until the next tick, taking commands as they come.
            loop {
                let now = Instant::now();
                let wait = if self.state == simulation_state::PLAYING {
                    next.saturating_duration_since(now)
                } else {
                    Duration::from_millis(100)
                };
                if self.state == simulation_state::PLAYING && wait.is_zero() {
                    break;
                }
                match commands.recv_timeout(wait) {
                    Ok(cmd) => {
                        if !self.command(cmd) {
                            return;
                        }
                    }
                    Err(RecvTimeoutError::Timeout) => {
                        if self.state != simulation_state::PLAYING {
                            // Paused: keep reporting (diagnostics stay fresh), no stepping.
                            self.emit(0, 0.0, None, false);
                            next = Instant::now();
                        }
                    }
                    Err(RecvTimeoutError::Disconnected) => return,
                }
            }
            self.tick_once();
            next += self.period();
            let now = Instant::now();
            if next < now {
                self.late_ticks += 1;
                next = now;
            }
        }
    }

    /// Handles a command; `false` ends the thread.
    fn command(&mut self, cmd: Command) -> bool {
        use simulation_state::*;
        match cmd {
            Command::Physics(p) => match self.sim.apply(&p) {
                Ok(()) => self.physics = p,
                Err(e) => eprintln!("otm-sim: parameters rejected by the solver: {e}"),
            },
            Command::Loop(l) => self.looping = l,
            Command::SetState(target, reply) => {
                let r = match (self.state, target) {
                    (s, t) if s == t => SimResult::err(
                        result_code::ALREADY_IN_TARGET_STATE,
                        "already in the target state",
                    ),
                    (_, PLAYING) | (PLAYING, PAUSED) => {
                        self.set_state(target);
                        SimResult::ok()
                    }
                    (STOPPED, PAUSED) => {
                        self.set_state(PAUSED);
                        SimResult::ok()
                    }
                    (_, STOPPED) => {
                        self.sim.reset();
                        self.set_state(STOPPED);
                        self.emit(0, 0.0, None, true);
                        SimResult::ok()
                    }
                    (_, QUITTING) => {
                        self.set_state(QUITTING);
                        let _ = reply.send(SimResult::ok());
                        self.emit(0, 0.0, None, false);
                        return true;
                    }
                    (_, t) => SimResult::err(
                        result_code::INCORRECT_TRANSITION,
                        format!("no transition to state {t}"),
                    ),
                };
                let _ = reply.send(r);
            }
            Command::Reset(reply) => {
                self.sim.reset();
                self.emit(0, 0.0, None, true);
                let _ = reply.send(SimResult::ok());
            }
            Command::Step(n, reply) => {
                if self.state != PAUSED {
                    let _ = reply.send(SimResult::err(
                        result_code::INCORRECT_STATE,
                        "StepSimulation needs the simulation PAUSED",
                    ));
                } else {
                    let mut result = SimResult::ok();
                    for _ in 0..n {
                        if let Some(e) = self.tick_once() {
                            result = SimResult::err(result_code::OPERATION_FAILED, e);
                            break;
                        }
                    }
                    let _ = reply.send(result);
                }
            }
            Command::Replace(mut sim, physics, reply) => {
                let r = match sim.apply(&physics) {
                    Ok(()) => {
                        self.sim = sim;
                        self.physics = physics;
                        self.emit(0, 0.0, None, true);
                        SimResult::ok()
                    }
                    Err(e) => SimResult::err(result_code::OPERATION_FAILED, e),
                };
                let _ = reply.send(r);
            }
            Command::Shutdown => return false,
        }
        true
    }

    /// One tick; returns the solver error, if any.
    fn tick_once(&mut self) -> Option<String> {
        let duration = self.looping.real_time_factor / self.looping.rate_hz;
        let start = Instant::now();
        let result = self.sim.advance(duration);
        let wall = start.elapsed().as_secs_f64();
        self.tick += 1;
        let now = Instant::now();
        self.window.push((now, duration));
        self.window
            .retain(|(t, _)| now.duration_since(*t) <= Duration::from_secs(1));
        let snapshot = self.tick.is_multiple_of(self.looping.publish_every.max(1));
        match result {
            Ok(substeps) => {
                self.emit(substeps, wall, None, snapshot);
                None
            }
            Err(e) => {
                // A failed tick pauses the simulation: nothing half-done is published.
                self.set_state(simulation_state::PAUSED);
                self.emit(0, wall, Some(e.clone()), false);
                Some(e)
            }
        }
    }

    fn emit(&mut self, substeps: u32, wall: f64, error: Option<String>, with_snapshot: bool) {
        let (rate, rtf) = match (self.window.first(), self.window.last()) {
            (Some(first), Some(last)) if self.window.len() > 1 => {
                let span = last.0.duration_since(first.0).as_secs_f64();
                let sim: f64 = self.window[1..].iter().map(|(_, d)| d).sum();
                if span > 0.0 {
                    ((self.window.len() - 1) as f64 / span, sim / span)
                } else {
                    (0.0, 0.0)
                }
            }
            _ => (0.0, 0.0),
        };
        let out = TickOutput {
            tick: self.tick,
            summary: self.sim.summary(),
            substeps,
            step_wall: wall,
            achieved_rate_hz: if self.state == simulation_state::PLAYING {
                rate
            } else {
                0.0
            },
            achieved_rtf: if self.state == simulation_state::PLAYING {
                rtf
            } else {
                0.0
            },
            late_ticks: self.late_ticks,
            dropped_outputs: self.dropped,
            state: self.state,
            error,
            snapshot: with_snapshot.then(|| self.sim.snapshot()),
        };
        match self.out.try_send(out) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => self.dropped += 1,
            Err(TrySendError::Disconnected(_)) => {}
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A test double: points on a circle rotating rigidly at `angular_velocity[2]`, spreading
    /// as sqrt(1 + 2 kappa t).
    pub struct Circle {
        pub t: f64,
        pub kappa: f64,
        pub omega: f64,
        pub steps: u64,
    }

    impl Simulation for Circle {
        fn advance(&mut self, duration: f64) -> Result<u32, String> {
            self.t += duration;
            self.steps += 1;
            Ok(1)
        }
        fn summary(&self) -> Summary {
            Summary {
                time: self.t,
                step: self.steps,
                kappa: self.kappa,
                point_count: 8,
                dimension: 2,
                ..Summary::default()
            }
        }
        fn snapshot(&self) -> Snapshot {
            let r = (1.0 + 2.0 * self.kappa * self.t).sqrt();
            let points: Vec<[f64; 3]> = (0..8)
                .map(|i| {
                    let a = i as f64 * std::f64::consts::FRAC_PI_4 + self.omega * self.t;
                    [r * a.cos(), r * a.sin(), 0.0]
                })
                .collect();
            Snapshot {
                time: self.t,
                densities: vec![1.0; 8],
                volumes: vec![1.0; 8],
                masses: vec![1.0; 8],
                nodes: points.clone(),
                points,
            }
        }
        fn apply(&mut self, p: &PhysicsParams) -> Result<(), String> {
            self.kappa = p.kappa;
            self.omega = p.advection.angular_velocity[2];
            Ok(())
        }
        fn reset(&mut self) {
            self.t = 0.0;
            self.steps = 0;
        }
    }

    pub fn physics() -> PhysicsParams {
        PhysicsParams {
            kappa: 0.0,
            advection: AdvectionParams {
                kind: "none".into(),
                angular_velocity: [0.0; 3],
                center: [0.0; 3],
                velocity: [0.0; 3],
                period: 1.0,
                amplitude: 1.0,
                scale: 1.0,
            },
            accuracy: "balanced".into(),
            solver: crate::solver::Settings::default(),
        }
    }

    fn recv_until(t: &SimThread, pred: impl Fn(&TickOutput) -> bool) -> TickOutput {
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(o) = t.outputs.recv_timeout(Duration::from_millis(200))
                && pred(&o)
            {
                return o;
            }
        }
        panic!("no matching tick output within 10 s");
    }

    #[test]
    fn ticks_advance_rtf_over_rate_and_commands_apply() {
        let sim = Circle {
            t: 0.0,
            kappa: 0.0,
            omega: 0.0,
            steps: 0,
        };
        let looping = LoopParams {
            rate_hz: 100.0,
            real_time_factor: 0.5,
            publish_every: 1,
        };
        let mut t = SimThread::spawn(Box::new(sim), physics(), looping, 1).unwrap();
        let o = recv_until(&t, |o| o.tick >= 3 && o.snapshot.is_some());
        // Each tick adds exactly 0.5 / 100 s of simulated time.
        assert!((o.summary.time - o.tick as f64 * 0.005).abs() < 1e-12);

        let (tx, rx) = mpsc::channel();
        t.commands
            .send(Command::SetState(simulation_state::PAUSED, tx.clone()))
            .unwrap();
        assert_eq!(
            rx.recv_timeout(Duration::from_secs(5)).unwrap().result,
            result_code::OK
        );
        let paused = recv_until(&t, |o| o.state == simulation_state::PAUSED);
        t.commands.send(Command::Step(3, tx.clone())).unwrap();
        assert_eq!(
            rx.recv_timeout(Duration::from_secs(5)).unwrap().result,
            result_code::OK
        );
        let stepped = recv_until(&t, |o| o.tick >= paused.tick + 3);
        assert_eq!(stepped.state, simulation_state::PAUSED);

        let mut p = physics();
        p.kappa = 0.25;
        t.commands.send(Command::Physics(p)).unwrap();
        t.commands.send(Command::Reset(tx.clone())).unwrap();
        rx.recv_timeout(Duration::from_secs(5)).unwrap();
        let o = recv_until(&t, |o| o.summary.kappa == 0.25 && o.summary.time == 0.0);
        assert_eq!(o.summary.step, 0);

        t.commands.send(Command::Step(1, tx.clone())).unwrap();
        rx.recv_timeout(Duration::from_secs(5)).unwrap();
        t.commands
            .send(Command::SetState(simulation_state::PLAYING, tx.clone()))
            .unwrap();
        rx.recv_timeout(Duration::from_secs(5)).unwrap();
        t.commands
            .send(Command::SetState(simulation_state::PLAYING, tx))
            .unwrap();
        assert_eq!(
            rx.recv_timeout(Duration::from_secs(5)).unwrap().result,
            result_code::ALREADY_IN_TARGET_STATE
        );
        t.shutdown();
    }
}
