//! The simulation thread against test doubles with known closed-form states.

use super::*;
use crate::config::model::Field;

/// A test double: points on a circle rotating rigidly at `angular_velocity[2]`, spreading
/// as sqrt(1 + 2 kappa t).
pub struct Circle {
    pub t: f64,
    pub kappa: f64,
    pub omega: f64,
    pub steps: u64,
}

impl Simulation for Circle {
    fn advance(&mut self, duration: f64) -> Result<u32, SimError> {
        self.t += duration;
        self.steps += 1;
        Ok(1)
    }
    fn summary(&self) -> StepReport {
        StepReport {
            time: self.t,
            step: self.steps,
            kappa: self.kappa,
            point_count: 8,
            dimension: 2,
            ..StepReport::default()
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
    fn apply(&mut self, p: &Physics) -> Result<(), SimError> {
        self.kappa = p.kappa;
        self.omega = match p.advection {
            Field::Rigid {
                angular_velocity, ..
            } => angular_velocity[2],
            _ => 0.0,
        };
        Ok(())
    }
    fn reset(&mut self) {
        self.t = 0.0;
        self.steps = 0;
    }
}

pub fn physics() -> Physics {
    Physics {
        kappa: 0.0,
        decay_rate: 0.0,
        advection: Field::None,
        accuracy: "balanced".into(),
        solver: crate::solver::Settings::default(),
    }
}

/// The loop on `sim` at `rate_hz` and `real_time_factor`, a snapshot every tick, in a pool
/// of one thread.
fn spawn_loop(sim: impl Simulation + 'static, rate_hz: f64, real_time_factor: f64) -> SimThread {
    let looping = LoopParams {
        rate_hz,
        real_time_factor,
        publish_every: 1,
        density_smoothed: None,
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

/// Steps from simulation time `time` toward `time + duration` with `step(target)` (one step
/// not past `target`, returning the new time), until the target is reached or the next step
/// would end after `deadline`, predicted from the wall time of the step before it; at least one
/// step. A simulation whose steps are cut to land on every tick (the node's solver cuts them
/// only when they are longer than a tick: [`Pacer`]). Returns the steps taken and the simulated
/// seconds advanced.
fn step_within<E>(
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
    Ok((steps, if t >= target { duration } else { t - time }))
}

/// A test double whose steps cost wall time: each step sleeps `cost` (a model of the solver's
/// CPU work, not synchronisation) and advances `dt` \[s\], the last one of a tick cut to land on
/// it ([`step_within`]).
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
    fn advance(&mut self, duration: f64) -> Result<u32, SimError> {
        let target = self.t + duration;
        let mut n = 0;
        while self.t < target {
            self.step(target);
            n += 1;
        }
        Ok(n)
    }
    fn advance_within(&mut self, duration: f64, deadline: Instant) -> Result<(u32, f64), SimError> {
        let t = self.t;
        step_within(t, duration, deadline, |target| {
            Ok::<_, SimError>(self.step(target))
        })
    }
    fn summary(&self) -> StepReport {
        StepReport {
            time: self.t,
            step: self.steps,
            dimension: 2,
            ..StepReport::default()
        }
    }
    fn snapshot(&self) -> Snapshot {
        Snapshot {
            time: self.t,
            ..Snapshot::default()
        }
    }
    fn apply(&mut self, _: &Physics) -> Result<(), SimError> {
        Ok(())
    }
    fn reset(&mut self) {
        self.t = 0.0;
        self.steps = 0;
    }
}

/// Steps of a fixed length `dt` through a [`Pacer`] at tick length `tick`: the times at which
/// the steps end and the state after each tick.
fn paced(dt: f64, tick: f64, ticks: usize) -> (Vec<f64>, Vec<(f64, f64, u32)>) {
    let mut pacer = Pacer::new(0.0);
    let mut ends = Vec::new();
    let mut after = Vec::new();
    let mut t = 0.0;
    for _ in 0..ticks {
        let (n, advanced) = pacer
            .tick(t, tick, dt, None, |t_max| {
                t = (t + dt).min(t_max);
                ends.push(t);
                Ok::<_, SimError>((t, dt))
            })
            .unwrap();
        assert_eq!(advanced, tick);
        after.push((t, pacer.clock(), n));
    }
    (ends, after)
}

/// Steps shorter than a tick are the simulation's own at any tick rate: none is cut to land on
/// a tick, the time after a tick is at or past the clock by less than one step, and the clock
/// is the sum of the ticks.
#[test]
fn a_pacer_takes_the_simulations_own_steps_at_any_rate() {
    let dt = 0.0216;
    let (a, after_a) = paced(dt, 1.0 / 30.0, 60);
    let (b, after_b) = paced(dt, 1.0 / 20.0, 40);
    let own: Vec<f64> = (1..=a.len()).fold(Vec::new(), |mut v, _| {
        v.push(v.last().copied().unwrap_or(0.0) + dt);
        v
    });
    let n = a.len().min(b.len());
    assert!(n > 80, "{n} steps");
    assert_eq!(a[..n], own[..n], "30 Hz: steps cut");
    assert_eq!(b[..n], own[..n], "20 Hz: steps cut");
    for (ticks, after) in [(1.0 / 30.0, &after_a), (1.0 / 20.0, &after_b)] {
        let mut clock = 0.0;
        for &(t, c, steps) in after {
            clock += ticks;
            assert_eq!(c, clock);
            assert!(t >= c && t < c + dt, "time {t} against clock {c}");
            assert!(steps >= 1 && steps <= (ticks / dt).ceil() as u32 + 1);
        }
    }
}

/// Steps predicted to be a tick or longer (no diffusion) are cut at the clock: one per tick,
/// landing on it; a tick cut short by its deadline moves the clock back to the simulation's
/// time; a failed step leaves the clock where it was.
#[test]
fn a_pacer_cuts_long_steps_at_the_clock_and_drops_a_shortfall() {
    let (ends, after) = paced(f64::INFINITY, 0.05, 10);
    assert_eq!(ends.len(), 10);
    for (k, &(t, c, n)) in after.iter().enumerate() {
        assert_eq!((t, n), (c, 1), "tick {k}");
    }
    // A deadline already passed: one step, then the tick stops short.
    let mut pacer = Pacer::new(1.0);
    let mut t = 1.0;
    let past = Instant::now();
    let (n, advanced) = pacer
        .tick(t, 0.1, 0.01, Some(past), |t_max| {
            t = (t + 0.01).min(t_max);
            Ok::<_, SimError>((t, 0.01))
        })
        .unwrap();
    assert_eq!(n, 1);
    assert_eq!(pacer.clock(), t);
    assert_eq!(advanced, t - 1.0);
    // A failed step: the clock stays.
    let before = pacer.clock();
    let r = pacer.tick(t, 0.1, 0.01, None, |_| {
        Err::<(f64, f64), _>(SimError::Unavailable("failed".into()))
    });
    assert!(r.is_err());
    assert_eq!(pacer.clock(), before);
}

/// The node at 1e5 MPs: when every step is longer than the period, every tick is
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
    fn advance(&mut self, duration: f64) -> Result<u32, SimError> {
        let _ = self.started.send(());
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(60) {
            if self.flag.as_ref().is_some_and(|f| f.load(Ordering::SeqCst)) {
                return Err(SimError::Unavailable("interrupted".into()));
            }
            std::hint::spin_loop();
        }
        self.t += duration;
        Ok(1)
    }
    fn summary(&self) -> StepReport {
        StepReport {
            time: self.t,
            ..StepReport::default()
        }
    }
    fn snapshot(&self) -> Snapshot {
        Snapshot::default()
    }
    fn apply(&mut self, _: &Physics) -> Result<(), SimError> {
        Ok(())
    }
    fn reset(&mut self) {
        self.t = 0.0;
    }
    fn set_interrupt(&mut self, flag: Arc<AtomicBool>) {
        self.flag = Some(flag);
    }
}

/// SIGINT while a long solver step runs must not wait for it. Shutdown sets the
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

/// A solver that needs 20 steps of 5 ms per tick at 30 Hz (100 ms of work in a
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

/// A StepSimulation of 100 ticks of 20 ms takes the commands sent while it
/// runs: a kappa set shows in the ticks before the step answers (it waited for all 100
/// before), a second step is refused while the first runs, a pause stops it with how far it
/// got, and 2^64 - 1 steps are refused at once.
#[test]
fn a_long_step_takes_commands_between_its_ticks_and_can_be_stopped() {
    struct SlowCircle(Circle, Duration);
    impl Simulation for SlowCircle {
        fn advance(&mut self, d: f64) -> Result<u32, SimError> {
            std::thread::sleep(self.1);
            self.0.advance(d)
        }
        fn summary(&self) -> StepReport {
            self.0.summary()
        }
        fn snapshot(&self) -> Snapshot {
            self.0.snapshot()
        }
        fn apply(&mut self, p: &Physics) -> Result<(), SimError> {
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
