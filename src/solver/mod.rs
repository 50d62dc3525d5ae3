//! The numerical core: the OTM scheme of Fedeli, Pandolfi & Ortiz for advection-diffusion
//! (seed paper, Sec. 2.2-2.3, Algorithm 1). Knows nothing of ROS, files or YAML.
//!
//! Dimension-generic: `D = 2` or `D = 3` (scenes declare their dimension; 2-D scenes are solved
//! in 2-D).

pub mod advection;
pub mod container;

use nalgebra::{SMatrix, SVector};

/// A point or vector in `D` dimensions \[m\].
pub type Vector<const D: usize> = SVector<f64, D>;
/// A `D x D` matrix (deformation gradients, Jacobians).
pub type Matrix<const D: usize> = SMatrix<f64, D, D>;

/// The initial discretisation of a scene: nodes and material points (MPs).
///
/// Produced by [`crate::mesh`]: nodes at the vertices of a simplex mesh of the initial support,
/// MPs at the simplex barycentres with the simplex volume.
#[derive(Clone, Debug, Default)]
pub struct Discretisation<const D: usize> {
    /// Node positions \[m\].
    pub nodes: Vec<Vector<D>>,
    /// Material-point positions \[m\].
    pub points: Vec<Vector<D>>,
    /// Material-point volumes [m^D] (all > 0).
    pub volumes: Vec<f64>,
}
