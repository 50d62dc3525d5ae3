//! Advection fields and their exact flow maps (seed paper, eqs. 12-14).
//! (Minimal version on the `core` branch; the full set comes from the `advection` branch.)

use super::{Matrix, Vector};

/// An advection field.
#[derive(Clone, Debug, PartialEq)]
pub enum Advection<const D: usize> {
    /// No field.
    None,
}

/// An invalid field.
#[derive(Debug, thiserror::Error)]
#[error("advection: {0}")]
pub struct AdvectionError(pub String);

impl<const D: usize> Advection<D> {
    /// Checks the field.
    pub fn validate(&self) -> Result<(), AdvectionError> {
        Ok(())
    }
    /// No field at all.
    pub fn is_none(&self) -> bool {
        true
    }
    /// A rigid motion (det of the map exactly 1).
    pub fn is_rigid(&self) -> bool {
        false
    }
    /// The exact flow map from t0 to t1 and its Jacobian.
    pub fn flow_map(&self, x: &Vector<D>, _t0: f64, _t1: f64) -> (Vector<D>, Matrix<D>) {
        (*x, Matrix::<D>::identity())
    }
    /// Largest speed within `radius` of `center` at time t [m/s].
    pub fn max_speed(&self, _center: &Vector<D>, _radius: f64, _t: f64) -> f64 {
        0.0
    }
}
