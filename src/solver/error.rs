//! The solver's error: what [`super::Solver::new`], [`super::Solver::step`] and the settings
//! checks return. Each variant carries the numbers needed to understand it.

use super::{advection, container};

/// Errors of the solver. Each carries the numbers needed to understand it.
#[derive(Debug, thiserror::Error)]
pub enum SolverError {
    /// A setting out of range.
    #[error("invalid setting {name} = {value}: {limit}")]
    InvalidSetting {
        /// Setting name.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// The limit it violates.
        limit: &'static str,
    },
    /// The discretisation cannot be used.
    #[error("invalid discretisation: {0}")]
    InvalidDiscretisation(String),
    /// The container is invalid.
    #[error(transparent)]
    Container(#[from] container::ContainerError),
    /// The advection field is invalid.
    #[error(transparent)]
    Advection(#[from] advection::AdvectionError),
    /// A step could not be made valid by reducing dt.
    #[error(
        "step {step} at t = {time:e} s failed after {attempts} attempts down to dt = {dt:e} s: {reason}"
    )]
    StepFailed {
        /// Step index.
        step: u64,
        /// Simulation time \[s\].
        time: f64,
        /// Attempts made.
        attempts: u32,
        /// Last dt tried \[s\].
        dt: f64,
        /// What went wrong on the last attempt.
        reason: String,
    },
    /// The step was abandoned because [`super::Solver::interrupt_handle`] was set.
    #[error(
        "step {step} at t = {time:e} s interrupted; the state is that of the last completed step"
    )]
    Interrupted {
        /// Step index.
        step: u64,
        /// Simulation time \[s\].
        time: f64,
    },
    /// The rayon pool could not be built.
    #[error("could not start the solver's thread pool: {0}")]
    ThreadPool(String),
}
