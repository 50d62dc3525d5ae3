//! LeVeque's time-reversing deformational flow: the unit field, its gradient, the pseudo-time
//! that makes the flow autonomous, and the integrator tolerances it accepts.

use crate::solver::types::{Matrix, Vector};
use std::f64::consts::PI;

/// Default local error tolerance of the swirl integrator (mixed absolute / relative, per
/// component of x / scale and of F, per step). 1e-10 returns points to ~1e-10 of the scale
/// after the full reversal period (measured in the tests) at a cost of a few hundred
/// right-hand-side evaluations per point and period.
pub const SWIRL_DEFAULT_TOLERANCE: f64 = 1e-10;

/// Tightest swirl tolerance accepted: below ~1e-14 the per-step error is round-off and the
/// error control cannot meet it.
pub const SWIRL_MIN_TOLERANCE: f64 = 1e-14;
/// Loosest swirl tolerance accepted.
pub const SWIRL_MAX_TOLERANCE: f64 = 1e-3;

/// LeVeque's unit field a(xi) and its gradient (row i = grad a_i), see [`Advection::Swirl`].
pub(super) fn swirl_unit<const D: usize>(xi: &Vector<D>) -> (Vector<D>, Matrix<D>) {
    let mut a = Vector::<D>::zeros();
    let mut g = Matrix::<D>::zeros();
    if D == 2 {
        let (sx, cx) = (PI * xi[0]).sin_cos();
        let (sy, cy) = (PI * xi[1]).sin_cos();
        // sin(2 pi x) = 2 sx cx, cos(2 pi x) = cx^2 - sx^2, d/dx sin^2(pi x) = pi sin(2 pi x).
        let (s2x, c2x) = (2.0 * sx * cx, cx * cx - sx * sx);
        let (s2y, c2y) = (2.0 * sy * cy, cy * cy - sy * sy);
        let (qx, qy) = (sx * sx, sy * sy);
        a[0] = qx * s2y;
        a[1] = -qy * s2x;
        g[(0, 0)] = PI * s2x * s2y;
        g[(0, 1)] = 2.0 * PI * qx * c2y;
        g[(1, 0)] = -2.0 * PI * qy * c2x;
        g[(1, 1)] = -PI * s2y * s2x;
    } else if D == 3 {
        let (sx, cx) = (PI * xi[0]).sin_cos();
        let (sy, cy) = (PI * xi[1]).sin_cos();
        let (sz, cz) = (PI * xi[2]).sin_cos();
        let (s2x, c2x) = (2.0 * sx * cx, cx * cx - sx * sx);
        let (s2y, c2y) = (2.0 * sy * cy, cy * cy - sy * sy);
        let (s2z, c2z) = (2.0 * sz * cz, cz * cz - sz * sz);
        let (qx, qy, qz) = (sx * sx, sy * sy, sz * sz);
        a[0] = 2.0 * qx * s2y * s2z;
        a[1] = -s2x * qy * s2z;
        a[2] = -s2x * s2y * qz;
        g[(0, 0)] = 2.0 * PI * s2x * s2y * s2z;
        g[(0, 1)] = 4.0 * PI * qx * c2y * s2z;
        g[(0, 2)] = 4.0 * PI * qx * s2y * c2z;
        g[(1, 0)] = -2.0 * PI * c2x * qy * s2z;
        g[(1, 1)] = -PI * s2x * s2y * s2z;
        g[(1, 2)] = -2.0 * PI * s2x * qy * c2z;
        g[(2, 0)] = -2.0 * PI * c2x * s2y * qz;
        g[(2, 1)] = -2.0 * PI * s2x * c2y * qz;
        g[(2, 2)] = -PI * s2x * s2y * s2z;
    }
    (a, g)
}

/// sigma(t1) - sigma(t0) for sigma(t) = amplitude T / pi sin(pi t / T), in the product form
/// that does not cancel for t1 - t0 << T.
pub(super) fn swirl_pseudo_time(period: f64, amplitude: f64, t0: f64, t1: f64) -> f64 {
    let w = PI / period;
    2.0 * amplitude / w * (0.5 * w * (t0 + t1)).cos() * (0.5 * w * (t1 - t0)).sin()
}
