//! The solver as the node's [`Simulation`]: an [`AnySolver`] built from a scene, with the
//! parameter model's [`Physics`] mapped onto `set_kappa`, `set_advection` and `set_settings`
//! (the mapping itself is [`crate::config::model::Field::to_solver`]).

use std::path::Path;

use super::tick_loop::{Pacer, Physics, SimError, Simulation, Snapshot, StepReport};
use crate::config::scene::Scene;
use crate::solver::any::AnySolver;

/// A scene's solver, driven by the node.
pub struct SolverSim {
    solver: AnySolver,
    /// The physics in force (the advection field is compared here: the solver's own is in `D`
    /// dimensions).
    physics: Physics,
    /// The node's clock against the solver's own steps.
    pacer: Pacer,
}

impl SolverSim {
    /// Loads a scene and builds its solver with the scene's own physics; also returns that
    /// physics (the parameter values the scene sets).
    pub fn from_scene(path: &Path) -> Result<(Self, Physics), SimError> {
        let scene = Scene::load(path)?;
        Self::from_loaded(&scene)
    }

    /// The solver of a scene already read (the node's background loader reads the file with
    /// its limits first), and the scene's physics.
    pub fn from_loaded(scene: &Scene) -> Result<(Self, Physics), SimError> {
        let physics = scene.physics()?;
        let solver = scene.build_with(&physics)?;
        Ok((Self::new(solver, physics.clone()), physics))
    }

    /// A solver built with `physics`.
    pub fn new(solver: AnySolver, physics: Physics) -> Self {
        let pacer = Pacer::new(solver.time());
        Self {
            solver,
            physics,
            pacer,
        }
    }

    /// One tick of the node's clock ([`Pacer::tick`]) in the solver's own steps.
    fn tick(
        &mut self,
        duration: f64,
        deadline: Option<std::time::Instant>,
    ) -> Result<(u32, f64), SimError> {
        if !(duration.is_finite() && duration >= 0.0) {
            return Err(SimError::Parameter(format!(
                "tick duration {duration} s must be finite and >= 0"
            )));
        }
        let solver = &mut self.solver;
        let predicted = next_step_length(solver);
        Ok(self
            .pacer
            .tick(solver.time(), duration, predicted, deadline, |t_max| {
                solver.step_until(t_max)?;
                Ok::<_, crate::solver::SolverError>((solver.time(), next_step_length(solver)))
            })?)
    }

    /// The solver (for the headless runner and tests).
    pub fn solver(&self) -> &AnySolver {
        &self.solver
    }
}

/// The length \[s\] the solver's next step is expected to take: infinite without diffusion
/// (no bound applies), else the smallest of the last step's stability bounds (0, i.e. unknown,
/// before the first step).
fn next_step_length(solver: &AnySolver) -> f64 {
    if solver.kappa() == 0.0 {
        return f64::INFINITY;
    }
    let r = solver.report();
    if r.step == 0 {
        return 0.0;
    }
    r.dt_limit_diffusive
        .min(r.dt_limit_advective)
        .min(r.dt_limit_displacement)
        .min(r.dt_limit_wall)
}

impl Simulation for SolverSim {
    fn advance(&mut self, duration: f64) -> Result<u32, SimError> {
        self.tick(duration, None).map(|(n, _)| n)
    }

    fn advance_within(
        &mut self,
        duration: f64,
        deadline: std::time::Instant,
    ) -> Result<(u32, f64), SimError> {
        self.tick(duration, Some(deadline))
    }

    fn summary(&self) -> StepReport {
        self.solver.report().clone()
    }

    fn snapshot(&self) -> Snapshot {
        self.solver.snapshot()
    }

    fn apply(&mut self, p: &Physics) -> Result<(), SimError> {
        // Build everything before changing anything: a rejected set changes nothing.
        let (mut field2, mut field3) = (None, None);
        if p.advection != self.physics.advection {
            match &self.solver {
                AnySolver::D2(_) => field2 = Some(p.advection.to_solver::<2>()?),
                AnySolver::D3(_) => field3 = Some(p.advection.to_solver::<3>()?),
            }
        }
        let settings = if p.solver != *self.solver.settings() {
            p.solver.validate()?;
            Some(p.solver.clone())
        } else {
            None
        };
        if p.decay_rate != self.solver.decay_rate() {
            // Checked before anything changes: a refused rate changes nothing.
            crate::solver::check_decay_rate(p.decay_rate)?;
        }
        if p.kappa != self.solver.kappa() {
            self.solver.set_kappa(p.kappa)?;
        }
        if p.decay_rate != self.solver.decay_rate() {
            self.solver.set_decay_rate(p.decay_rate)?;
        }
        match (&mut self.solver, field2, field3) {
            (AnySolver::D2(s), Some(f), _) => s.set_advection(f)?,
            (AnySolver::D3(s), _, Some(f)) => s.set_advection(f)?,
            _ => {}
        }
        if let Some(s) = settings {
            self.solver.set_settings(s)?;
        }
        self.physics = p.clone();
        Ok(())
    }

    fn reset(&mut self) {
        self.solver.reset();
        self.pacer = Pacer::new(self.solver.time());
    }

    fn set_interrupt(&mut self, flag: std::sync::Arc<std::sync::atomic::AtomicBool>) {
        self.solver.set_interrupt_handle(flag);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::Snapshot;

    fn bucket() -> SolverSim {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenes/bucket.yaml");
        SolverSim::from_scene(&path).expect("bucket scene").0
    }

    /// The node's ticks take the solver's own steps (the bucket: diffusion, rotation, walls),
    /// at 30 Hz, at 20 Hz and with a deadline, exactly as a headless run's `step()`: every state
    /// seen after a tick is, bit for bit, the plain run's state at the same step. Before, every
    /// tick cut its last step to land on the tick, so the node took ~1.3x the steps of the
    /// headless run and its results depended on `rate_hz`.
    #[test]
    fn the_nodes_ticks_take_the_solvers_own_steps_at_any_rate() {
        let mut plain = bucket();
        let mut states: Vec<Snapshot> = vec![plain.snapshot()];
        for _ in 0..30 {
            plain.solver.step().expect("step");
            states.push(plain.snapshot());
        }
        let far = std::time::Instant::now() + std::time::Duration::from_secs(3600);
        for (rate, deadline) in [(30.0, None), (20.0, None), (30.0, Some(far))] {
            let mut node = bucket();
            let mut ticks = 0;
            loop {
                let (steps, advanced) = match deadline {
                    None => (node.advance(1.0 / rate).expect("tick"), 1.0 / rate),
                    Some(d) => node.advance_within(1.0 / rate, d).expect("tick"),
                };
                assert!(steps >= 1 && advanced == 1.0 / rate);
                ticks += 1;
                let step = node.summary().step as usize;
                if step >= states.len() {
                    break;
                }
                let s = node.snapshot();
                assert!(
                    s == states[step],
                    "{rate} Hz: state after step {step} differs"
                );
                let clock = node.pacer.clock();
                assert!(s.time >= clock && s.time < clock + node.summary().dt + 1e-12);
            }
            assert!(ticks >= 5, "{ticks} ticks");
        }
    }

    /// A run-time `decay_rate` through the node's [`Simulation::apply`]: -1, NaN and inf are
    /// refused with the parameter's name and limit and change nothing (the rate in force and
    /// the next step's masses stay); a valid one is in force at the next step, exactly one
    /// factor exp(-lambda dt) on every mass.
    #[test]
    fn a_run_time_decay_rate_is_checked_and_in_force_at_the_next_step() {
        let (mut sim, physics) = {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenes/bucket.yaml");
            SolverSim::from_scene(&path).expect("bucket scene")
        };
        assert_eq!(physics.decay_rate, 0.0);
        sim.solver.step().expect("step");
        let before = sim.snapshot().masses;
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let e = sim
                .apply(&Physics {
                    decay_rate: bad,
                    kappa: physics.kappa * 2.0,
                    ..physics.clone()
                })
                .expect_err("refused")
                .to_string();
            assert!(e.contains("decay_rate") && e.contains(">= 0"), "{bad}: {e}");
            assert_eq!(sim.solver.decay_rate(), 0.0);
            assert_eq!(sim.solver.kappa(), physics.kappa, "{bad}: kappa changed");
        }
        sim.solver.step().expect("step");
        assert_eq!(
            sim.snapshot().masses,
            before,
            "no decay after a refused set"
        );
        sim.apply(&Physics {
            decay_rate: 3.0,
            ..physics.clone()
        })
        .expect("valid");
        assert_eq!(sim.solver.decay_rate(), 3.0);
        let t0 = sim.solver.time();
        sim.solver.step().expect("step");
        let dt = sim.solver.time() - t0;
        let factor = (-3.0 * dt).exp();
        let after = sim.snapshot().masses;
        assert!(dt > 0.0);
        for (m1, m0) in after.iter().zip(&before) {
            assert_eq!(*m1, m0 * factor);
        }
        let r = sim.summary();
        assert!(r.mass_decayed > 0.0 && r.mass_drift <= 1e-12, "{r:?}");
        assert_eq!(r.decay_rate, 3.0);
    }
}
