//! The solver as the node's [`Simulation`]: an [`AnySolver`] built from a scene, with the
//! parameter model's [`Physics`] mapped onto `set_kappa`, `set_advection` and `set_settings`
//! (the mapping itself is [`crate::config::model::Field::to_solver`]).

use std::path::Path;

use super::sim::{Physics, SimError, Simulation, Snapshot, Summary, step_within};
use crate::config::scene::Scene;
use crate::solver::any::AnySolver;

/// A scene's solver, driven by the node.
pub struct SolverSim {
    solver: AnySolver,
    /// The physics in force (the advection field is compared here: the solver's own is in `D`
    /// dimensions).
    physics: Physics,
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
        Self { solver, physics }
    }

    /// The solver (for the headless runner and tests).
    pub fn solver(&self) -> &AnySolver {
        &self.solver
    }
}

impl Simulation for SolverSim {
    fn advance(&mut self, duration: f64) -> Result<u32, SimError> {
        Ok(self.solver.advance(duration).map(|t| t.substeps)?)
    }

    fn advance_within(
        &mut self,
        duration: f64,
        deadline: std::time::Instant,
    ) -> Result<(u32, f64), SimError> {
        if !(duration.is_finite() && duration >= 0.0) {
            return Err(SimError::Parameter(format!(
                "tick duration {duration} s must be finite and >= 0"
            )));
        }
        let solver = &mut self.solver;
        Ok(step_within(solver.time(), duration, deadline, |target| {
            solver.step_until(target).map(|r| r.time)
        })?)
    }

    fn summary(&self) -> Summary {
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
        if p.kappa != self.solver.kappa() {
            self.solver.set_kappa(p.kappa)?;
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
    }

    fn set_interrupt(&mut self, flag: std::sync::Arc<std::sync::atomic::AtomicBool>) {
        self.solver.set_interrupt_handle(flag);
    }
}
