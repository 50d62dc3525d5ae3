//! The numerical core's shared vocabulary: the vector and matrix types of a `D`-dimensional
//! scene and the determinant every stage needs. A leaf: it imports nothing of the core. Stages
//! import these from here, not from the `Solver` facade (`super::types::...`); the facade
//! re-exports them. The solver's error is in `solver/error.rs`.

use nalgebra::{SMatrix, SVector};

/// A point or vector in `D` dimensions \[m\].
pub type Vector<const D: usize> = SVector<f64, D>;
/// A `D x D` matrix (deformation gradients, Jacobians).
pub type Matrix<const D: usize> = SMatrix<f64, D, D>;

/// det m for D = 1, 2, 3 by the explicit formulas (nalgebra's generic `determinant` needs
/// trait bounds a `const D` cannot state); NaN for other D, which
/// `Advection::validate` rejects (the solver is 2-D or 3-D).
pub fn det<const D: usize>(m: &Matrix<D>) -> f64 {
    match D {
        1 => m[(0, 0)],
        2 => m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)],
        3 => {
            m[(0, 0)] * (m[(1, 1)] * m[(2, 2)] - m[(1, 2)] * m[(2, 1)])
                - m[(0, 1)] * (m[(1, 0)] * m[(2, 2)] - m[(1, 2)] * m[(2, 0)])
                + m[(0, 2)] * (m[(1, 0)] * m[(2, 1)] - m[(1, 1)] * m[(2, 0)])
        }
        _ => f64::NAN,
    }
}

/// The core's tests' random numbers: uniform in [-1, 1) from Knuth's MMIX linear congruential
/// generator seeded with `seed` (reproducible, no dependency).
#[cfg(test)]
pub(crate) fn uniform_sequence(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}
