//! The parameter model of both runners (the node and the headless runner): every parameter
//! declared once ([`table`]), checked against its declaration ([`spec`]) and, for a set, against
//! the physics of the scene ([`physics`]), held in one store ([`store`]). `-p`, `--params-file`,
//! a scene's values, `~/set_parameters`, `~/load_scene` and the mapping to the solver all go
//! through it; see docs/architecture.md for the path of one parameter.

pub mod physics;
pub mod spec;
pub mod store;
pub mod table;

#[cfg(test)]
mod tests;

pub use physics::{Field, Physics, SceneContext};
pub use spec::{ParamSpec, ParamType, Range, Runners};
pub use store::{Change, ParamStore};
pub use table::{
    declarations, set_solver_initial, solver_settings, solver_settings_with, solver_values,
};

use crate::config::params_file::ParamOverride;
use crate::config::scene::{Scene, SceneError};
use crate::solver::SolverError;

/// Why a run (or a change to it) was refused, above the solver: the solver's own error, a scene
/// file's, or a parameter value's. Each names what was wrong and the limit.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The solver refused a value or a step.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// A scene file could not be used.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// A parameter value was refused; the text names the parameter and the limit.
    #[error("{0}")]
    Parameter(String),
    /// The simulation cannot do what was asked (a test double, a stopped thread).
    #[error("{0}")]
    Unavailable(String),
}

/// The start-up parameters of a run on `scene`.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// The values, checked against the declarations and the scene.
    pub params: ParamStore,
    /// Undeclared names among the overrides (the node logs and ignores them, as rclcpp).
    pub unknown: Vec<String>,
}

/// A check's `parameter 'advection.center': ...` text as an error of the scene file: `FILE:
/// advection.center: ...` (the scene file holds the key; no parameter was given).
fn scene_error(scene: &Scene, text: &str) -> SimError {
    let (key, problem) = text
        .strip_prefix("parameter '")
        .and_then(|rest| rest.split_once("': "))
        .unwrap_or(("", text));
    SimError::Scene(SceneError::Invalid {
        path: scene.path.clone(),
        key: if key.is_empty() {
            "scene".to_owned()
        } else {
            key.to_owned()
        },
        problem: problem.to_owned(),
    })
}

/// The start-up parameters of both runners, in order (later wins): declared defaults, the
/// scene's physics (`kappa`, `advection.*`, `accuracy`, its preset's `solver.*` and its
/// `solver:` overrides), then `overrides` (parameter files, then `-p`) in order; an explicit
/// `solver.*` value wins over an `accuracy` given after it. The result is checked against the
/// scene as a run-time set is. `Err` names the parameter and the limit.
pub fn resolve(scene: &Scene, overrides: &[ParamOverride]) -> Result<Resolved, SimError> {
    let mut params = ParamStore::new(declarations());
    let physics = scene.physics()?;
    physics
        .write_initial(&mut params)
        .map_err(|e| scene_error(scene, &e))?;
    // The scene's own values first, under the scene file's name and key (a `-p` override is
    // checked below, as a parameter).
    physics
        .check(&SceneContext {
            dimension: scene.file.dimension as usize,
            node_count: None,
        })
        .map_err(|e| match e {
            SimError::Parameter(text) => scene_error(scene, &text),
            other => other,
        })?;
    let unknown = params
        .apply_overrides(overrides)
        .map_err(SimError::Parameter)?;
    // An explicit `solver.*` value wins over the preset whatever the order they were given in
    // (an `accuracy` override resets every `solver.*` value).
    for o in overrides.iter().filter(|o| o.name.starts_with("solver.")) {
        params
            .set_initial(&o.name, o.value.clone())
            .map_err(SimError::Parameter)?;
    }
    params.set_context(SceneContext {
        dimension: scene.file.dimension as usize,
        node_count: None,
    });
    params.check_model().map_err(SimError::Parameter)?;
    Ok(Resolved { params, unknown })
}
