//! The simulation thread: drives a [`Simulation`] at a fixed tick rate on its own thread (with
//! its own rayon pool), takes [`Command`]s over a channel and sends [`TickOutput`]s back.
//!
//! Ticks are scheduled every `1 / rate_hz` of wall time. Each tick asks for `real_time_factor /
//! rate_hz` of simulated time, taken in whole solver steps of the size stability allows (the last
//! one cut to land exactly on the target). The solver work of a tick has a wall-clock budget of
//! [`TICK_BUDGET_FRACTION`] of the period: once a further step would not fit in it, the tick stops
//! stepping and advances less than it asked for (always at least one step, so time progresses).
//! The tick rate holds; the achieved real-time factor drops and is reported
//! ([`TickOutput::achieved_rtf`], [`TickOutput::short_ticks`]). The next tick asks for its own
//! `real_time_factor / rate_hz` from where the simulation is: the shortfall is not caught up
//! (a solver that is behind would never catch up). Only a single step longer than the period makes
//! a tick late ([`TickOutput::late_ticks`]); the next tick then starts at once and the schedule
//! restarts from there (no burst). Ticks of `StepSimulation` (while paused) have no budget: each
//! advances exactly `real_time_factor / rate_hz`, a deterministic control.
//! Commands (parameter changes, shutdown) are taken between ticks, i.e. at the next step; with the
//! budget a tick ends within about one step of its budget. A due tick first takes the commands
//! already sent, so they are taken even when every tick is late (steps longer than the period).
//! `StepSimulation` runs one tick per loop turn, taking the commands sent meanwhile between two
//! of its ticks (parameter sets apply to the next tick; shutdown is taken); it ends early, answering
//! `OPERATION_FAILED` with how far it got, when `SetSimulationState`, `ResetSimulation` or a scene
//! load comes in while it runs (a pause request stops it and answers OK: the simulation is paused
//! either way). At most [`MAX_STEP_TICKS`] ticks per request.
//! Shutdown does not wait for a step: it also sets the simulation's interrupt flag
//! ([`Simulation::set_interrupt`]), which abandons the step in progress at its next stage
//! boundary (one step of a 1e5-MP scene takes about a second).
//!
//! The output channel is bounded: when the publisher side is behind, a tick's output is dropped
//! (counted in [`TickOutput::dropped_outputs`]) rather than blocking the solver.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::mpsc::{
    self, Receiver, RecvTimeoutError, Sender, SyncSender, TryRecvError, TrySendError,
};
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

/// The numbers of the last solver step that the node reports: the solver's own step report
/// (test doubles fill the fields they model and leave the rest at their defaults).
pub use crate::solver::StepReport as Summary;

/// The most ticks one `StepSimulation` request may ask for \[ticks\] (at the default 30 Hz and a
/// real-time factor of 1, about 55 minutes of simulated time).
pub const MAX_STEP_TICKS: u64 = 100_000;

/// The fraction of the tick period \[1\] that a tick's solver steps may use. The rest is left for
/// copying the snapshot and for the publisher thread, which serialises and writes the cloud on
/// the same cores.
pub const TICK_BUDGET_FRACTION: f64 = 0.75;

/// Steps from simulation time `time` toward `time + duration` \[s\] with `step(target)` (one
/// solver step not past `target`, returning the new time), until the target is reached or the
/// next step would end after `deadline`, predicted from the wall time of the step before it. At
/// least one step is taken (unless `duration` is 0). Returns the steps taken and the simulated
/// seconds advanced.
pub fn step_within<E>(
    time: f64,
    duration: f64,
    deadline: Instant,
    mut step: impl FnMut(f64) -> Result<f64, E>,
) -> Result<(u32, f64), E> {
    let target = time + duration;
    let mut t = time;
    let mut steps = 0u32;
    let mut last = Duration::ZERO;
    while t < target {
        let now = Instant::now();
        if steps > 0 && now + last > deadline {
            break;
        }
        t = step(target)?;
        steps += 1;
        last = now.elapsed();
    }
    // Reaching the target reports `duration` itself (not `t - time`, which may differ from it by
    // round-off): a tick that was not cut short advanced exactly what it asked for.
    Ok((steps, if t >= target { duration } else { t - time }))
}

/// What the node drives: the solver (see `solver_sim.rs`) or a test double.
pub trait Simulation: Send {
    /// Advances simulated time by exactly `duration` \[s\]; returns the substeps taken.
    fn advance(&mut self, duration: f64) -> Result<u32, String>;
    /// Advances simulated time toward `duration` \[s\] in whole steps, taking no step that would
    /// end after `deadline` (but at least one); returns the substeps taken and the simulated
    /// seconds advanced (`<= duration`). The default has no steps to cut: it advances exactly
    /// `duration` with [`Simulation::advance`].
    fn advance_within(&mut self, duration: f64, deadline: Instant) -> Result<(u32, f64), String> {
        let _ = deadline;
        self.advance(duration).map(|n| (n, duration))
    }
    /// The last step's numbers.
    fn summary(&self) -> Summary;
    /// A copy of the state.
    fn snapshot(&self) -> Snapshot;
    /// Applies changed physics parameters (at the next step); `Err` leaves the old ones.
    fn apply(&mut self, params: &PhysicsParams) -> Result<(), String>;
    /// Back to the initial state at t = 0 (current parameters kept).
    fn reset(&mut self);
    /// Takes the flag that [`SimThread::shutdown`] sets to abandon a step in progress (the
    /// solver's [`crate::solver::Solver::set_interrupt_handle`]). The default ignores it: a
    /// simulation whose steps are short needs none.
    fn set_interrupt(&mut self, flag: Arc<AtomicBool>) {
        let _ = flag;
    }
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
    /// Simulated time this tick asked for, `real_time_factor / rate_hz` \[s\].
    pub requested_seconds: f64,
    /// Simulated time this tick advanced (less than requested when the budget ran out) \[s\].
    pub advanced_seconds: f64,
    /// Wall-clock budget of this tick's solver work (0: none, a `StepSimulation` tick) \[s\].
    pub budget_seconds: f64,
    /// Ticks since start that advanced less than requested because the budget ran out.
    pub short_ticks: u64,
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
    /// Set by [`Self::shutdown`]: abandons the step in progress.
    interrupt: Arc<AtomicBool>,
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
        let interrupt = Arc::new(AtomicBool::new(false));
        let flag = interrupt.clone();
        let handle = std::thread::Builder::new()
            .name("otm-sim".into())
            .spawn(move || {
                let mut looper = LoopState::new(sim, physics, looping, otx, shared, flag);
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
            interrupt,
            handle: Some(handle),
        })
    }

    /// Stops the thread and waits for it: a step in progress is abandoned (its state is not
    /// committed), not waited for.
    pub fn shutdown(&mut self) {
        self.interrupt.store(true, Ordering::SeqCst);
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

/// One tick's numbers, for [`TickOutput`].
struct Tick {
    substeps: u32,
    /// \[s\]
    wall: f64,
    /// \[s\]
    requested: f64,
    /// \[s\]
    advanced: f64,
    /// \[s\]
    budget: f64,
}

impl Tick {
    /// No stepping (paused, reset, replaced).
    fn idle() -> Self {
        Self {
            substeps: 0,
            wall: 0.0,
            requested: 0.0,
            advanced: 0.0,
            budget: 0.0,
        }
    }
}

struct LoopState {
    sim: Box<dyn Simulation>,
    physics: PhysicsParams,
    looping: LoopParams,
    out: SyncSender<TickOutput>,
    state: u8,
    shared_state: Arc<AtomicU8>,
    interrupt: Arc<AtomicBool>,
    tick: u64,
    late_ticks: u64,
    short_ticks: u64,
    dropped: u64,
    /// (end of a tick, simulated seconds it advanced) over the last second.
    window: Vec<(Instant, f64)>,
    /// The `StepSimulation` in progress, if any.
    stepping: Option<Stepping>,
}

/// A `StepSimulation` in progress: `done` of `total` ticks taken.
struct Stepping {
    total: u64,
    done: u64,
    reply: Sender<SimResult>,
}

impl LoopState {
    fn new(
        mut sim: Box<dyn Simulation>,
        physics: PhysicsParams,
        looping: LoopParams,
        out: SyncSender<TickOutput>,
        shared_state: Arc<AtomicU8>,
        interrupt: Arc<AtomicBool>,
    ) -> Self {
        sim.set_interrupt(interrupt.clone());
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
            interrupt,
            tick: 0,
            late_ticks: 0,
            short_ticks: 0,
            dropped: 0,
            window: Vec::new(),
            stepping: None,
        }
    }

    /// Whether shutdown has begun (the step in progress was abandoned, or will be).
    fn interrupted(&self) -> bool {
        self.interrupt.load(Ordering::SeqCst)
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
                let stepping = self.stepping.is_some();
                let wait = if stepping {
                    Duration::ZERO
                } else if self.state == simulation_state::PLAYING {
                    next.saturating_duration_since(now)
                } else {
                    Duration::from_millis(100)
                };
                if (stepping || self.state == simulation_state::PLAYING) && wait.is_zero() {
                    // A due tick first takes the commands already sent. When every tick is late
                    // (one solver step longer than the period, e.g. 1e5 MPs) the wait is always
                    // zero, and without this no command (parameters, pause, shutdown) was ever
                    // taken: SIGINT waited forever.
                    match commands.try_recv() {
                        Ok(cmd) => {
                            if !self.command(cmd) {
                                return;
                            }
                            continue;
                        }
                        Err(TryRecvError::Empty) => break,
                        Err(TryRecvError::Disconnected) => return,
                    }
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
                            self.emit(Tick::idle(), None, false);
                            next = Instant::now();
                        }
                    }
                    Err(RecvTimeoutError::Disconnected) => return,
                }
            }
            if self.stepping.is_some() {
                // One tick of the StepSimulation in progress, then the commands again.
                if !self.step_tick() {
                    return;
                }
                next = Instant::now();
                continue;
            }
            self.tick_once(true);
            if self.interrupted() {
                return;
            }
            next += self.period();
            let now = Instant::now();
            if next < now {
                self.late_ticks += 1;
                next = now;
            }
        }
    }

    /// One tick of the `StepSimulation` in progress; answers it when it is done or failed.
    /// `false`: shutdown has begun.
    fn step_tick(&mut self) -> bool {
        if self.interrupted() {
            self.cancel_step("the node is shutting down");
            return false;
        }
        let error = self.tick_once(false);
        if let Some(s) = self.stepping.as_mut() {
            s.done += 1;
            let result = match error {
                Some(e) => Some(SimResult::err(
                    result_code::OPERATION_FAILED,
                    format!("step {} of {} failed: {e}", s.done, s.total),
                )),
                None if s.done >= s.total => Some(SimResult::ok()),
                None => None,
            };
            if let Some(r) = result
                && let Some(s) = self.stepping.take()
            {
                let _ = s.reply.send(r);
            }
        }
        !self.interrupted()
    }

    /// Ends the `StepSimulation` in progress (if any), answering `OPERATION_FAILED` with `why`.
    fn cancel_step(&mut self, why: &str) {
        if let Some(s) = self.stepping.take() {
            let _ = s.reply.send(SimResult::err(
                result_code::OPERATION_FAILED,
                format!("{why} after {} of {} steps", s.done, s.total),
            ));
        }
    }

    /// Handles a command; `false` ends the thread.
    fn command(&mut self, cmd: Command) -> bool {
        use simulation_state::*;
        match &cmd {
            Command::SetState(PAUSED, _) if self.stepping.is_some() => {
                // Pausing stops the stepping; the simulation is paused, as asked.
                self.cancel_step("stopped by SetSimulationState(PAUSED)");
                if let Command::SetState(_, reply) = cmd {
                    let _ = reply.send(SimResult::ok());
                }
                return true;
            }
            Command::SetState(t, _) => {
                let why = format!("cancelled by SetSimulationState({t})");
                self.cancel_step(&why);
            }
            Command::Reset(_) => self.cancel_step("cancelled by ResetSimulation"),
            Command::Replace(..) => self.cancel_step("cancelled by LoadScene"),
            Command::Shutdown => self.cancel_step("the node is shutting down"),
            _ => {}
        }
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
                    // simulation_interfaces' own example of an incorrect transition.
                    (STOPPED, PAUSED) => SimResult::err(
                        result_code::INCORRECT_TRANSITION,
                        "cannot pause a STOPPED simulation: set PLAYING first",
                    ),
                    (_, STOPPED) => {
                        self.sim.reset();
                        self.set_state(STOPPED);
                        self.emit(Tick::idle(), None, true);
                        SimResult::ok()
                    }
                    (_, QUITTING) => {
                        self.set_state(QUITTING);
                        let _ = reply.send(SimResult::ok());
                        self.emit(Tick::idle(), None, false);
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
                self.emit(Tick::idle(), None, true);
                let _ = reply.send(SimResult::ok());
            }
            Command::Step(n, reply) => {
                if self.state != PAUSED {
                    let _ = reply.send(SimResult::err(
                        result_code::INCORRECT_STATE,
                        "StepSimulation needs the simulation PAUSED",
                    ));
                } else if let Some(s) = &self.stepping {
                    let _ = reply.send(SimResult::err(
                        result_code::OPERATION_FAILED,
                        format!(
                            "a StepSimulation is already running ({} of {} steps done)",
                            s.done, s.total
                        ),
                    ));
                } else if n == 0 || n > MAX_STEP_TICKS {
                    let _ = reply.send(SimResult::err(
                        result_code::OPERATION_FAILED,
                        format!("steps must be in [1, {MAX_STEP_TICKS}], got {n}"),
                    ));
                } else {
                    // Taken one tick per loop turn (run), commands in between.
                    self.stepping = Some(Stepping {
                        total: n,
                        done: 0,
                        reply,
                    });
                }
            }
            Command::Replace(mut sim, physics, reply) => {
                sim.set_interrupt(self.interrupt.clone());
                let r = match sim.apply(&physics) {
                    Ok(()) => {
                        self.sim = sim;
                        self.physics = physics;
                        self.emit(Tick::idle(), None, true);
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

    /// One tick; `budgeted` gives it the wall-clock budget (playing), otherwise it advances
    /// exactly (`StepSimulation`). Returns the solver error, if any.
    fn tick_once(&mut self, budgeted: bool) -> Option<String> {
        let requested = self.looping.real_time_factor / self.looping.rate_hz;
        let start = Instant::now();
        let budget = if budgeted {
            self.period().mul_f64(TICK_BUDGET_FRACTION)
        } else {
            Duration::ZERO
        };
        let result = if budgeted {
            self.sim.advance_within(requested, start + budget)
        } else {
            self.sim.advance(requested).map(|n| (n, requested))
        };
        let wall = start.elapsed().as_secs_f64();
        self.tick += 1;
        let now = Instant::now();
        let advanced = result.as_ref().map_or(0.0, |(_, a)| *a);
        self.window.push((now, advanced));
        self.window
            .retain(|(t, _)| now.duration_since(*t) <= Duration::from_secs(1));
        let snapshot = self.tick.is_multiple_of(self.looping.publish_every.max(1));
        let mut tick = Tick {
            substeps: 0,
            wall,
            requested,
            advanced,
            budget: budget.as_secs_f64(),
        };
        match result {
            Ok((substeps, _)) => {
                if advanced < requested {
                    self.short_ticks += 1;
                }
                tick.substeps = substeps;
                self.emit(tick, None, snapshot);
                None
            }
            Err(e) if self.interrupted() => Some(e),
            Err(e) => {
                // A failed tick pauses the simulation: nothing half-done is published.
                self.set_state(simulation_state::PAUSED);
                self.emit(tick, Some(e.clone()), false);
                Some(e)
            }
        }
    }

    fn emit(&mut self, tick: Tick, error: Option<String>, with_snapshot: bool) {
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
            substeps: tick.substeps,
            step_wall: tick.wall,
            requested_seconds: tick.requested,
            advanced_seconds: tick.advanced,
            budget_seconds: tick.budget,
            short_ticks: self.short_ticks,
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

    /// The loop on `sim` at `rate_hz` and `real_time_factor`, a snapshot every tick, in a pool
    /// of one thread.
    fn spawn_loop(
        sim: impl Simulation + 'static,
        rate_hz: f64,
        real_time_factor: f64,
    ) -> SimThread {
        let looping = LoopParams {
            rate_hz,
            real_time_factor,
            publish_every: 1,
        };
        SimThread::spawn(Box::new(sim), physics(), looping, 1).unwrap()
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
        let mut t = spawn_loop(sim, 100.0, 0.5);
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

    /// A test double whose steps cost wall time: each step sleeps `cost` (a model of the solver's
    /// CPU work, not synchronisation) and advances `dt` \[s\], through [`step_within`] as the
    /// solver does.
    struct Costly {
        t: f64,
        dt: f64,
        cost: Duration,
        steps: u64,
    }

    impl Costly {
        /// At t = 0, steps of `dt` \[s\] costing `cost` of wall time each.
        fn new(dt: f64, cost: Duration) -> Self {
            Self {
                t: 0.0,
                dt,
                cost,
                steps: 0,
            }
        }

        fn step(&mut self, target: f64) -> f64 {
            std::thread::sleep(self.cost);
            self.steps += 1;
            self.t = (self.t + self.dt).min(target);
            self.t
        }
    }

    impl Simulation for Costly {
        fn advance(&mut self, duration: f64) -> Result<u32, String> {
            let target = self.t + duration;
            let mut n = 0;
            while self.t < target {
                self.step(target);
                n += 1;
            }
            Ok(n)
        }
        fn advance_within(
            &mut self,
            duration: f64,
            deadline: Instant,
        ) -> Result<(u32, f64), String> {
            let t = self.t;
            step_within(t, duration, deadline, |target| {
                Ok::<_, String>(self.step(target))
            })
        }
        fn summary(&self) -> Summary {
            Summary {
                time: self.t,
                step: self.steps,
                dimension: 2,
                ..Summary::default()
            }
        }
        fn snapshot(&self) -> Snapshot {
            Snapshot {
                time: self.t,
                ..Snapshot::default()
            }
        }
        fn apply(&mut self, _: &PhysicsParams) -> Result<(), String> {
            Ok(())
        }
        fn reset(&mut self) {
            self.t = 0.0;
            self.steps = 0;
        }
    }

    /// Issue 4 (the node at 1e5 MPs): when every step is longer than the period, every tick is
    /// late and the next one is due at once; commands must still be taken between ticks (they
    /// were not: parameters, pause and shutdown waited forever). Steps of 60 ms at 30 Hz.
    #[test]
    fn commands_are_taken_when_every_tick_is_late() {
        let rate = 30.0;
        let sim = Costly::new(1.0 / rate, Duration::from_millis(60));
        let mut t = spawn_loop(sim, rate, 1.0);
        // Two late ticks first.
        let late = recv_until(&t, |o| o.late_ticks >= 2);
        assert_eq!(late.state, simulation_state::PLAYING);
        let (tx, rx) = mpsc::channel();
        t.commands
            .send(Command::SetState(simulation_state::PAUSED, tx))
            .unwrap();
        let reply = rx
            .recv_timeout(Duration::from_secs(5))
            .expect("the pause is taken between two late ticks");
        assert_eq!(reply.result, result_code::OK);
        assert_eq!(t.state.load(Ordering::SeqCst), simulation_state::PAUSED);
        t.shutdown();
    }

    /// A test double whose one step never ends on its own (within a 60 s bound): it works until
    /// the interrupt flag is set (a model of any step longer than a user will wait for a
    /// shutdown). It says on `started` when the step has begun.
    struct Endless {
        flag: Option<Arc<AtomicBool>>,
        started: mpsc::Sender<()>,
        t: f64,
    }

    impl Simulation for Endless {
        fn advance(&mut self, duration: f64) -> Result<u32, String> {
            let _ = self.started.send(());
            let start = Instant::now();
            while start.elapsed() < Duration::from_secs(60) {
                if self.flag.as_ref().is_some_and(|f| f.load(Ordering::SeqCst)) {
                    return Err("interrupted".into());
                }
                std::hint::spin_loop();
            }
            self.t += duration;
            Ok(1)
        }
        fn summary(&self) -> Summary {
            Summary {
                time: self.t,
                ..Summary::default()
            }
        }
        fn snapshot(&self) -> Snapshot {
            Snapshot::default()
        }
        fn apply(&mut self, _: &PhysicsParams) -> Result<(), String> {
            Ok(())
        }
        fn reset(&mut self) {
            self.t = 0.0;
        }
        fn set_interrupt(&mut self, flag: Arc<AtomicBool>) {
            self.flag = Some(flag);
        }
    }

    /// Issue 4: SIGINT while a long solver step runs must not wait for it. Shutdown sets the
    /// interrupt flag; the step is abandoned uncommitted and the thread ends at once, publishing
    /// no error for it (without the flag: 60 s).
    #[test]
    fn shutdown_abandons_a_step_in_progress() {
        let (started, step_began) = mpsc::channel();
        let sim = Endless {
            flag: None,
            started,
            t: 0.0,
        };
        let mut t = spawn_loop(sim, 30.0, 1.0);
        step_began.recv_timeout(Duration::from_secs(10)).unwrap();
        let start = Instant::now();
        t.shutdown();
        let shutdown = start.elapsed();
        assert!(
            shutdown < Duration::from_secs(2),
            "shutdown took {shutdown:?}"
        );
        let outputs: Vec<TickOutput> = t.outputs.try_iter().collect();
        assert!(
            outputs
                .iter()
                .all(|o| o.error.is_none() && o.summary.time == 0.0),
            "{:?}",
            outputs.iter().map(|o| &o.error).collect::<Vec<_>>()
        );
    }

    /// Issue 14 item 3: a StepSimulation of 100 ticks of 20 ms takes the commands sent while it
    /// runs: a kappa set shows in the ticks before the step answers (it waited for all 100
    /// before), a second step is refused while the first runs, a pause stops it with how far it
    /// got, and 2^64 - 1 steps are refused at once.
    #[test]
    fn a_long_step_takes_commands_between_its_ticks_and_can_be_stopped() {
        struct SlowCircle(Circle, Duration);
        impl Simulation for SlowCircle {
            fn advance(&mut self, d: f64) -> Result<u32, String> {
                std::thread::sleep(self.1);
                self.0.advance(d)
            }
            fn summary(&self) -> Summary {
                self.0.summary()
            }
            fn snapshot(&self) -> Snapshot {
                self.0.snapshot()
            }
            fn apply(&mut self, p: &PhysicsParams) -> Result<(), String> {
                self.0.apply(p)
            }
            fn reset(&mut self) {
                self.0.reset()
            }
        }
        let sim = SlowCircle(
            Circle {
                t: 0.0,
                kappa: 0.0,
                omega: 0.0,
                steps: 0,
            },
            Duration::from_millis(20),
        );
        let mut t = spawn_loop(sim, 50.0, 1.0);
        let (tx, rx) = mpsc::channel();
        t.commands
            .send(Command::SetState(simulation_state::PAUSED, tx.clone()))
            .unwrap();
        assert_eq!(rx.recv_timeout(Duration::from_secs(5)).unwrap().result, 1);
        let (step_tx, step_rx) = mpsc::channel();
        t.commands
            .send(Command::Step(u64::MAX, step_tx.clone()))
            .unwrap();
        let r = step_rx.recv_timeout(Duration::from_secs(5)).unwrap();
        assert_eq!(
            r.result,
            result_code::OPERATION_FAILED,
            "{}",
            r.error_message
        );
        t.commands
            .send(Command::Step(100, step_tx.clone()))
            .unwrap();
        let mut p = physics();
        p.kappa = 0.25;
        t.commands.send(Command::Physics(p)).unwrap();
        t.commands.send(Command::Step(1, tx.clone())).unwrap();
        let busy = rx.recv_timeout(Duration::from_secs(5)).unwrap();
        assert!(busy.error_message.contains("already running"), "{busy:?}");
        // A tick with the new kappa while the 100 ticks are still running.
        let o = recv_until(&t, |o| o.summary.kappa == 0.25);
        assert_eq!(o.state, simulation_state::PAUSED);
        assert!(
            step_rx.try_recv().is_err(),
            "the step answered before its 100 ticks"
        );
        t.commands
            .send(Command::SetState(simulation_state::PAUSED, tx.clone()))
            .unwrap();
        assert_eq!(rx.recv_timeout(Duration::from_secs(5)).unwrap().result, 1);
        let stopped = step_rx.recv_timeout(Duration::from_secs(5)).unwrap();
        assert_eq!(stopped.result, result_code::OPERATION_FAILED);
        assert!(
            stopped.error_message.contains("of 100 steps"),
            "{}",
            stopped.error_message
        );
        // STOPPED -> PAUSED is an incorrect transition (simulation_interfaces' example).
        t.commands
            .send(Command::SetState(simulation_state::STOPPED, tx.clone()))
            .unwrap();
        assert_eq!(rx.recv_timeout(Duration::from_secs(5)).unwrap().result, 1);
        t.commands
            .send(Command::SetState(simulation_state::PAUSED, tx))
            .unwrap();
        assert_eq!(
            rx.recv_timeout(Duration::from_secs(5)).unwrap().result,
            result_code::INCORRECT_TRANSITION
        );
        t.shutdown();
    }

    /// Collects tick outputs for `span` of wall time, with their arrival instants.
    fn collect(t: &SimThread, span: Duration) -> Vec<(Instant, TickOutput)> {
        let end = Instant::now() + span;
        let mut v = Vec::new();
        while Instant::now() < end {
            if let Ok(o) = t.outputs.recv_timeout(Duration::from_millis(100)) {
                v.push((Instant::now(), o));
            }
        }
        v
    }

    /// Issue 4: a solver that needs 20 steps of 5 ms per tick at 30 Hz (100 ms of work in a
    /// 33 ms period) keeps the tick rate; each tick advances less simulated time than it asks
    /// for, and the achieved real-time factor reported matches simulated time over wall time.
    #[test]
    fn tick_rate_holds_when_the_solver_is_behind() {
        let rate = 30.0;
        let requested = 1.0 / rate;
        let sim = Costly::new(requested / 20.0, Duration::from_millis(5));
        let mut t = spawn_loop(sim, rate, 1.0);
        // Skip the first ticks (the 1 s window of the reported rates fills up).
        collect(&t, Duration::from_millis(1100));
        let ticks = collect(&t, Duration::from_millis(1500));
        let start = Instant::now();
        t.shutdown();
        let shutdown = start.elapsed();

        assert!(ticks.len() > 20, "{} ticks in 1.5 s", ticks.len());
        let (t0, first) = &ticks[0];
        let (t1, last) = &ticks[ticks.len() - 1];
        let wall = t1.duration_since(*t0).as_secs_f64();
        // Tolerance 15 %: the ticks are measured where they arrive, on a 2-core machine shared
        // with builds; scheduling jitter moves single ticks by milliseconds. The old behaviour
        // (every step of every tick) ran at 10 Hz, far outside.
        let measured_rate = (last.tick - first.tick) as f64 / wall;
        assert!(
            (measured_rate - rate).abs() < 0.15 * rate,
            "tick rate {measured_rate:.2} Hz, asked {rate} Hz"
        );
        assert!(
            (last.achieved_rate_hz - rate).abs() < 0.15 * rate,
            "reported tick rate {:.2} Hz",
            last.achieved_rate_hz
        );
        for (_, o) in &ticks {
            assert_eq!(o.requested_seconds, requested);
            assert!(
                o.advanced_seconds < requested && o.advanced_seconds > 0.0,
                "tick {} advanced {} s of {requested} s",
                o.tick,
                o.advanced_seconds
            );
            assert!(
                o.substeps >= 1 && o.substeps < 20,
                "{} substeps",
                o.substeps
            );
            assert!(o.budget_seconds > 0.0 && o.budget_seconds < 1.0 / rate);
        }
        // Achieved rtf: simulated seconds over wall seconds, as measured here and as reported
        // (same 15 % for the same jitter); the solver does ~5 of 20 steps, so well below 1.
        let measured_rtf = (last.summary.time - first.summary.time) / wall;
        eprintln!(
            "{} ticks: {measured_rate:.2} Hz (reported {:.2}), rtf {measured_rtf:.3} (reported {:.3}), {} substeps/tick",
            last.tick - first.tick,
            last.achieved_rate_hz,
            last.achieved_rtf,
            last.substeps
        );
        assert!(measured_rtf < 0.5, "achieved rtf {measured_rtf}");
        assert!(
            (last.achieved_rtf - measured_rtf).abs() < 0.15 * measured_rtf,
            "reported rtf {} vs measured {measured_rtf}",
            last.achieved_rtf
        );
        assert!(last.short_ticks >= last.tick - first.tick);
        // Only a step longer than the period makes a tick late: none here, bar scheduling
        // jitter on the loaded machine (allowed: 10 % of the ticks; the old behaviour made all
        // of them late).
        let late = last.late_ticks - first.late_ticks;
        let n = last.tick - first.tick;
        assert!(late * 10 <= n, "{late} late ticks of {n}");
        // Shutdown is taken after the current tick: within its budget and a step or two
        // (bound generous for scheduling on a loaded machine).
        assert!(
            shutdown < Duration::from_millis(300),
            "shutdown took {shutdown:?}"
        );
    }

    /// A solver that keeps up advances exactly `real_time_factor / rate_hz` per tick: the
    /// simulated time is the bitwise sum of the tick durations; `StepSimulation` ticks have no
    /// budget and are exact even when their steps are slow.
    #[test]
    fn ticks_that_keep_up_are_exact_and_step_simulation_has_no_budget() {
        let rate = 100.0;
        let requested = 0.5 / rate;
        let sim = Costly::new(requested / 4.0, Duration::ZERO);
        let mut t = spawn_loop(sim, rate, 0.5);
        let o = recv_until(&t, |o| o.tick >= 20);
        let sum = (0..o.tick).fold(0.0, |t: f64, _| t + requested);
        assert_eq!(o.summary.time, sum);
        assert_eq!(o.advanced_seconds, requested);
        assert_eq!(o.short_ticks, 0);
        t.shutdown();

        // Steps of 5 ms, 20 per tick: StepSimulation still advances whole ticks.
        let sim = Costly::new(1.0 / 30.0 / 20.0, Duration::from_millis(5));
        let mut t = spawn_loop(sim, 30.0, 1.0);
        let (tx, rx) = mpsc::channel();
        t.commands
            .send(Command::SetState(simulation_state::PAUSED, tx.clone()))
            .unwrap();
        assert_eq!(
            rx.recv_timeout(Duration::from_secs(5)).unwrap().result,
            result_code::OK
        );
        let paused = recv_until(&t, |o| o.state == simulation_state::PAUSED);
        t.commands.send(Command::Step(2, tx)).unwrap();
        assert_eq!(
            rx.recv_timeout(Duration::from_secs(5)).unwrap().result,
            result_code::OK
        );
        let stepped = recv_until(&t, |o| o.tick >= paused.tick + 2);
        assert_eq!(stepped.advanced_seconds, 1.0 / 30.0);
        assert_eq!(stepped.budget_seconds, 0.0);
        // 20 steps of dt = period / 20, or 21 when round-off leaves a sliver for a last step.
        assert!(
            (20..=21).contains(&stepped.substeps),
            "{}",
            stepped.substeps
        );
        let expected = paused.summary.time + 1.0 / 30.0 + 1.0 / 30.0;
        // Round-off of two additions: each tick lands exactly on its target.
        assert!((stepped.summary.time - expected).abs() < 1e-15);
        t.shutdown();
    }
}
