//! The simulation thread: drives a [`Simulation`] at a fixed tick rate on its own thread (with
//! its own rayon pool), takes [`Command`]s over a channel and sends [`TickOutput`]s back.
//!
//! Ticks are scheduled every `1 / rate_hz` of wall time. Each tick moves the node's simulated
//! clock on by `real_time_factor / rate_hz` and steps the simulation until its time has reached
//! the clock. The solver ([`crate::ros::simulation::SolverSim`], through [`Pacer`]) takes steps of
//! the size stability allows and does not cut the last one to land on the tick: a step may end up
//! to one step past the clock, and the next tick starts from there. The steps are then the
//! solver's own, the same as headless and at any tick rate (only a solver whose steps are longer
//! than a tick, e.g. pure advection, has them cut at the clock, one step per tick). The solver work
//! of a tick has a wall-clock budget of
//! [`TICK_BUDGET_FRACTION`] of the period: once a further step would not fit in it, the tick stops
//! stepping and advances less than it asked for (always at least one step, so time progresses).
//! The tick rate holds; the achieved real-time factor drops and is reported
//! ([`TickOutput::achieved_rtf`], [`TickOutput::short_ticks`]). The clock then restarts from where
//! the simulation is: the shortfall is not caught up
//! (a solver that is behind would never catch up). Only a single step longer than the period makes
//! a tick late ([`TickOutput::late_ticks`]); the next tick then starts at once and the schedule
//! restarts from there (no burst). Ticks of `StepSimulation` (while paused) have no budget: each
//! moves the clock by exactly `real_time_factor / rate_hz` and steps up to it, a deterministic
//! control.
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

/// The parameters that change the physics (applied by [`Simulation::apply`]): the parameter
/// model's typed physics.
pub use crate::config::model::Physics;
/// Why the simulation refused a change or a step.
pub use crate::config::model::SimError;

/// The parameters of the tick loop.
#[derive(Clone, Debug, PartialEq)]
pub struct LoopParams {
    /// Tick rate \[Hz\].
    pub rate_hz: f64,
    /// Requested simulated seconds per wall second \[1\].
    pub real_time_factor: f64,
    /// Snapshot every N ticks \[ticks\].
    pub publish_every: u64,
    /// `publish.density_smoothed`: the neighbours of the smoothed-density fit computed with each
    /// snapshot, here on the simulation thread (at 1e5 MPs it takes about a second; on the node's
    /// thread it would hold up every service for that long). None: off.
    pub density_smoothed: Option<usize>,
}

/// A copy of the state for publishing: the solver's own snapshot (one array per field).
pub use crate::solver::Snapshot;

/// The numbers of the last solver step that the node reports: the solver's own step report
/// (test doubles fill the fields they model and leave the rest at their defaults).
pub use crate::solver::StepReport;

/// The most ticks one `StepSimulation` request may ask for \[ticks\] (at the default 30 Hz and a
/// real-time factor of 1, about 55 minutes of simulated time).
pub const MAX_STEP_TICKS: u64 = 100_000;

/// The fraction of the tick period \[1\] that a tick's solver steps may use. The rest is left for
/// copying the snapshot and for the publisher thread, which serialises and writes the cloud on
/// the same cores.
pub const TICK_BUDGET_FRACTION: f64 = 0.75;

/// The node's simulated clock, for a simulation that takes steps of its own size: each tick
/// moves the clock on by the tick's duration and steps while the simulation is behind it.
///
/// A step is not cut to land on the clock when the steps are shorter than a tick: it may end
/// anywhere before `clock + duration`, so the simulation runs at most one step ahead of the
/// clock and takes the same steps at any tick rate. Steps predicted to be at least a tick long
/// (no diffusion: pure advection is exact at any dt) are cut at the clock, one per tick.
/// A tick cut short by its deadline moves the clock back to the simulation's time: the
/// shortfall is dropped, not caught up later.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Pacer {
    clock: f64,
}

impl Pacer {
    /// A clock at simulation time `time` \[s\].
    pub fn new(time: f64) -> Self {
        Self { clock: time }
    }

    /// The clock \[s\]: the simulated time the ticks so far have asked for.
    pub fn clock(&self) -> f64 {
        self.clock
    }

    /// One tick of `duration` \[s\] from simulation time `time`. `predicted` is the length of
    /// the next step if known (0 if not: the step is then not cut); `step(t_max)` takes one step
    /// ending at or before `t_max` and returns the new time and the length the step after it
    /// is predicted to take. Without a `deadline` the tick steps until the clock is reached;
    /// with one it takes no step that would end after it (predicted from the wall time of the
    /// step before), but at least one. Returns the steps taken and the simulated seconds the
    /// clock advanced (`duration`, or less when the deadline cut the tick short).
    pub fn tick<E>(
        &mut self,
        mut time: f64,
        duration: f64,
        mut predicted: f64,
        deadline: Option<Instant>,
        mut step: impl FnMut(f64) -> Result<(f64, f64), E>,
    ) -> Result<(u32, f64), E> {
        let start_clock = self.clock;
        self.clock += duration;
        let mut steps = 0u32;
        let mut cut = false;
        let mut last = Duration::ZERO;
        while time < self.clock {
            let now = Instant::now();
            if steps > 0 && deadline.is_some_and(|d| now + last > d) {
                cut = true;
                break;
            }
            let t_max = if predicted < duration {
                self.clock + duration
            } else {
                self.clock
            };
            match step(t_max) {
                Ok(next) => (time, predicted) = next,
                Err(e) => {
                    // A failed step leaves the state of the step before: so does the clock.
                    self.clock = start_clock;
                    return Err(e);
                }
            }
            steps += 1;
            last = now.elapsed();
        }
        if !cut {
            // The clock was reached: the tick advanced exactly what it asked for (not
            // `clock - start_clock`, which may differ from it by round-off).
            return Ok((steps, duration));
        }
        self.clock = time.max(start_clock);
        Ok((steps, self.clock - start_clock))
    }
}

/// What the node drives: the solver (see `simulation.rs`) or a test double.
pub trait Simulation: Send {
    /// Advances the node's clock by exactly `duration` \[s\] and the simulation up to it (a
    /// simulation in steps of its own size, as [`Pacer`], may end up to one step past it);
    /// returns the substeps taken.
    fn advance(&mut self, duration: f64) -> Result<u32, SimError>;
    /// Advances the node's clock toward `duration` \[s\] in whole steps, taking no step that would
    /// end after `deadline` (but at least one); returns the substeps taken and the simulated
    /// seconds the clock advanced (`<= duration`). The default has no steps to cut: it advances exactly
    /// `duration` with [`Simulation::advance`].
    fn advance_within(&mut self, duration: f64, deadline: Instant) -> Result<(u32, f64), SimError> {
        let _ = deadline;
        self.advance(duration).map(|n| (n, duration))
    }
    /// The last step's numbers.
    fn summary(&self) -> StepReport;
    /// A copy of the state.
    fn snapshot(&self) -> Snapshot;
    /// Applies changed physics parameters (at the next step); `Err` leaves the old ones.
    fn apply(&mut self, params: &Physics) -> Result<(), SimError>;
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
    Physics(Physics),
    /// New loop parameters.
    Loop(LoopParams),
    /// `simulation_interfaces/SetSimulationState`.
    SetState(u8, Sender<SimResult>),
    /// `simulation_interfaces/ResetSimulation`.
    Reset(Sender<SimResult>),
    /// `simulation_interfaces/StepSimulation` (only while paused).
    Step(u64, Sender<SimResult>),
    /// Replace the simulation and its physics parameters (LoadScene).
    Replace(Box<dyn Simulation>, Physics, Sender<SimResult>),
    /// End the thread.
    Shutdown,
}

/// What one tick produced.
#[derive(Clone, Debug, Default)]
pub struct TickOutput {
    /// Ticks since start.
    pub tick: u64,
    /// The last step's numbers.
    pub summary: StepReport,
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
    /// Warnings since the last output, for /rosout and /diagnostics (a change the simulation
    /// refused; the node validates a set against the same checks before it answers, so this
    /// is a safety net, not the normal path).
    pub warnings: Vec<String>,
    /// The state, every `publish_every` ticks.
    pub snapshot: Option<Snapshot>,
    /// The smoothed density at every MP of `snapshot` when [`LoopParams::density_smoothed`] is
    /// on ([`crate::ros::messages::smoothed_densities`]).
    pub density_smoothed: Option<Vec<f64>>,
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
        physics: Physics,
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
                        looper
                            .warnings
                            .push(format!("no rayon pool ({e}); running on the global pool"));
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
    physics: Physics,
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
    /// Warnings for the next output.
    warnings: Vec<String>,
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
        physics: Physics,
        looping: LoopParams,
        out: SyncSender<TickOutput>,
        shared_state: Arc<AtomicU8>,
        interrupt: Arc<AtomicBool>,
    ) -> Self {
        sim.set_interrupt(interrupt.clone());
        let mut warnings = Vec::new();
        if let Err(e) = sim.apply(&physics) {
            warnings.push(format!("initial parameters rejected by the solver: {e}"));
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
            warnings,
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
                Err(e) => self
                    .warnings
                    .push(format!("parameters rejected by the solver: {e}")),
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
                    Err(e) => SimResult::err(result_code::OPERATION_FAILED, e.to_string()),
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
        let result = result.map_err(|e| e.to_string());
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
            warnings: std::mem::take(&mut self.warnings),
            snapshot: with_snapshot.then(|| self.sim.snapshot()),
            density_smoothed: None,
        };
        let mut out = out;
        if let (Some(k), Some(snap)) = (self.looping.density_smoothed, &out.snapshot) {
            let all: Vec<usize> = (0..snap.points.len()).collect();
            out.density_smoothed = Some(crate::ros::messages::smoothed_densities(snap, k, &all));
        }
        match self.out.try_send(out) {
            Ok(()) => {}
            Err(TrySendError::Full(out)) => {
                self.dropped += 1;
                // Warnings are not dropped with the output: they go with the next one.
                self.warnings = out.warnings;
            }
            Err(TrySendError::Disconnected(_)) => {}
        }
    }
}

#[cfg(test)]
#[path = "tick_loop_tests.rs"]
pub(crate) mod tests;
