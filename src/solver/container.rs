//! Containers (the domain Omega) and the Neumann condition by node projection (seed paper, Sec. 3).
//! (Minimal version on the `core` branch; the full set comes from the `advection` branch.)

use super::Vector;

/// A container.
#[derive(Clone, Debug, PartialEq)]
pub enum Container<const D: usize> {
    /// No wall.
    Unbounded,
    /// A ball (sphere in 3-D, disc in 2-D).
    Ball {
        /// Centre [m].
        center: Vector<D>,
        /// Radius [m].
        radius: f64,
    },
}

/// An invalid container.
#[derive(Debug, thiserror::Error)]
#[error("container: {0}")]
pub struct ContainerError(pub String);

impl<const D: usize> Container<D> {
    /// Checks the geometry.
    pub fn validate(&self) -> Result<(), ContainerError> {
        match self {
            Self::Unbounded => Ok(()),
            Self::Ball { center, radius } => {
                if !(radius.is_finite() && *radius > 0.0) || center.iter().any(|c| !c.is_finite()) {
                    return Err(ContainerError(format!("ball radius must be finite and > 0, got {radius}")));
                }
                Ok(())
            }
        }
    }
    /// Closed-set membership.
    pub fn contains(&self, x: &Vector<D>) -> bool {
        match self {
            Self::Unbounded => true,
            Self::Ball { center, radius } => (x - center).norm() <= *radius,
        }
    }
    /// Closest point of the closed container (identity inside).
    pub fn project(&self, x: &Vector<D>) -> Vector<D> {
        match self {
            Self::Unbounded => *x,
            Self::Ball { center, radius } => {
                let d = x - center;
                let r = d.norm();
                if r <= *radius { *x } else { center + d * (*radius / r) }
            }
        }
    }
    /// Reference point for radii.
    pub fn center(&self) -> Vector<D> {
        match self {
            Self::Unbounded => Vector::<D>::zeros(),
            Self::Ball { center, .. } => *center,
        }
    }
    /// Smallest radius of curvature of a concave part of the wall.
    pub fn min_concave_radius(&self) -> Option<f64> {
        None
    }
}
