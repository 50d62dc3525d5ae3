//! The solver as the node's [`Simulation`]: an [`AnySolver`] built from a scene, with the node's
//! physics parameters mapped onto `set_kappa`, `set_advection` and `set_settings`.

use std::path::Path;

use super::node::SceneDefaults;
use super::sim::{AdvectionParams, PhysicsParams, Simulation, Snapshot, Summary, step_within};
use crate::config::scene::{AdvectionSpec, Scene, SceneError};
use crate::solver::advection::Advection;
use crate::solver::any::AnySolver;

use crate::solver::{Solver, Vector};

/// A scene's solver, driven by the node.
pub struct SolverSim {
    solver: AnySolver,
    advection: Option<AdvectionParams>,
}

impl SolverSim {
    /// Loads and builds a scene; also returns the parameter values it sets.
    pub fn from_scene(path: &Path) -> Result<(Self, SceneDefaults), String> {
        let scene = Scene::load(path).map_err(|e| e.to_string())?;
        Self::from_loaded(&scene).map_err(|e| e.to_string())
    }

    /// The solver of a loaded scene, and the scene's parameter values.
    pub fn from_loaded(scene: &Scene) -> Result<(Self, SceneDefaults), SceneError> {
        let solver = scene.build()?;
        let defaults = scene_defaults(scene)?;
        Ok((
            Self {
                solver,
                advection: Some(defaults.advection.clone()),
            },
            defaults,
        ))
    }

    /// The solver (for the headless runner and tests).
    pub fn solver(&self) -> &AnySolver {
        &self.solver
    }
}

/// The `kappa`, `advection.*`, `accuracy` and `solver.*` values a scene sets.
pub fn scene_defaults(scene: &Scene) -> Result<SceneDefaults, SceneError> {
    let v3 = |v: &[f64]| {
        let mut o = [0.0; 3];
        for (o, v) in o.iter_mut().zip(v) {
            *o = *v;
        }
        o
    };
    let none = AdvectionParams {
        kind: "none".into(),
        angular_velocity: [0.0; 3],
        center: [0.0; 3],
        velocity: [0.0; 3],
        period: 1.0,
        amplitude: 1.0,
        scale: 1.0,
    };
    let advection = match &scene.file.advection {
        AdvectionSpec::None => none,
        AdvectionSpec::Rigid {
            angular_velocity,
            center,
            velocity,
        } => AdvectionParams {
            kind: "rigid".into(),
            angular_velocity: v3(angular_velocity),
            center: v3(center),
            velocity: v3(velocity),
            ..none
        },
        AdvectionSpec::Swirl {
            period,
            amplitude,
            center,
            scale,
        } => AdvectionParams {
            kind: "swirl".into(),
            center: v3(center),
            period: *period,
            amplitude: *amplitude,
            scale: *scale,
            ..none
        },
    };
    Ok(SceneDefaults {
        kappa: scene.file.kappa,
        advection,
        accuracy: scene
            .file
            .accuracy
            .clone()
            .unwrap_or_else(|| "balanced".into()),
        solver: scene.settings()?,
    })
}

/// The field of the parameters in `D` dimensions; `Err` names the problem.
fn advection<const D: usize>(a: &AdvectionParams) -> Result<Advection<D>, String> {
    let vec = |name: &str, v: &[f64; 3]| -> Result<Vector<D>, String> {
        if v[D..].iter().any(|c| *c != 0.0) {
            return Err(format!(
                "advection.{name}: a {D}-D scene takes {D} components, got {v:?}"
            ));
        }
        Ok(Vector::<D>::from_fn(|i, _| v[i]))
    };
    let field = match a.kind.as_str() {
        "none" => Advection::None,
        "rigid" => Advection::Rigid {
            angular_velocity: a.angular_velocity,
            center: vec("center", &a.center)?,
            velocity: vec("velocity", &a.velocity)?,
        },
        "swirl" => Advection::swirl(a.period, a.amplitude, vec("center", &a.center)?, a.scale),
        other => {
            return Err(format!(
                "advection.type '{other}' is not none | rigid | swirl"
            ));
        }
    };
    field.validate().map_err(|e| e.to_string())?;
    Ok(field)
}

fn set_advection<const D: usize>(s: &mut Solver<D>, a: &AdvectionParams) -> Result<(), String> {
    s.set_advection(advection::<D>(a)?)
        .map_err(|e| e.to_string())
}

impl Simulation for SolverSim {
    fn advance(&mut self, duration: f64) -> Result<u32, String> {
        self.solver
            .advance(duration)
            .map(|t| t.substeps)
            .map_err(|e| e.to_string())
    }

    fn advance_within(
        &mut self,
        duration: f64,
        deadline: std::time::Instant,
    ) -> Result<(u32, f64), String> {
        if !(duration.is_finite() && duration >= 0.0) {
            return Err(format!(
                "tick duration {duration} s must be finite and >= 0"
            ));
        }
        let solver = &mut self.solver;
        step_within(solver.time(), duration, deadline, |target| {
            solver.step_until(target).map(|r| r.time)
        })
        .map_err(|e| e.to_string())
    }

    fn summary(&self) -> Summary {
        self.solver.report().clone()
    }

    fn snapshot(&self) -> Snapshot {
        self.solver.snapshot()
    }

    fn apply(&mut self, p: &PhysicsParams) -> Result<(), String> {
        // Check everything before changing anything: a rejected set changes nothing.
        if self.advection.as_ref() != Some(&p.advection) {
            match &self.solver {
                AnySolver::D2(_) => advection::<2>(&p.advection).map(|_| ())?,
                AnySolver::D3(_) => advection::<3>(&p.advection).map(|_| ())?,
            }
        }
        let settings = if p.solver != *self.solver.settings() {
            p.solver.validate().map_err(|e| e.to_string())?;
            Some(p.solver.clone())
        } else {
            None
        };
        if p.kappa != self.solver.kappa() {
            self.solver.set_kappa(p.kappa).map_err(|e| e.to_string())?;
        }
        if self.advection.as_ref() != Some(&p.advection) {
            match &mut self.solver {
                AnySolver::D2(s) => set_advection(s, &p.advection)?,
                AnySolver::D3(s) => set_advection(s, &p.advection)?,
            }
            self.advection = Some(p.advection.clone());
        }
        if let Some(s) = settings {
            self.solver.set_settings(s).map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    fn reset(&mut self) {
        self.solver.reset();
    }

    fn set_interrupt(&mut self, flag: std::sync::Arc<std::sync::atomic::AtomicBool>) {
        self.solver.set_interrupt_handle(flag);
    }
}
