//! Accuracy of a run against the exact diffusing ball ([`super::exact::DiffusingBall`]): the
//! measures of the numpy prototype (docs/numerics.md), so that numbers compare with the prototype's.
//!
//! * density: `|m_p / v_p - rho(x_p, t)|` at each MP's own position, mass-weighted RMS and max,
//!   divided by the peak `rho(0, t)`;
//! * position: mass-weighted RMS distance of `x_p` from the exact Lagrangian (mass-quantile)
//!   trajectory of the same MP, divided by the diffusion length `sqrt(2 D kappa t)`;
//! * volume: `sum v_p` over the same sum for exact Jacobians (`v_p = m_p / rho(x_p*, t)` on the
//!   exact trajectory `x_p*`);
//! * second moment: relative error of the growth `I2(t) - I2(0)` against `2 D kappa M t`
//!   (for information only: exact for consistent mass, not for the lumped scheme;
//!   docs/numerics.md#the-update).

use rayon::prelude::*;

use super::exact::DiffusingBall;
use super::types::Vector;

/// Errors of a state against the diffusing ball.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BallErrors {
    /// Mass-weighted RMS density error / peak density.
    pub density_rms: f64,
    /// Largest density error / peak density.
    pub density_max: f64,
    /// Mass-weighted RMS position error / diffusion length.
    pub position_rms: f64,
    /// `sum v_p` / exact-Jacobian sum.
    pub volume_ratio: f64,
    /// Relative error of the second-moment growth.
    pub second_moment_error: f64,
}

/// Measures a state at time `t` (MPs started at `initial`).
pub fn ball_errors<const D: usize>(
    exact: &DiffusingBall<D>,
    t: f64,
    initial: &[Vector<D>],
    points: &[Vector<D>],
    masses: &[f64],
    volumes: &[f64],
) -> BallErrors {
    let c = exact.center;
    let total: f64 = masses.iter().sum();
    let peak = exact.density(0.0, t);
    let r0: Vec<f64> = initial.iter().map(|x| (x - c).norm()).collect();
    let radii = exact.lagrangian_radii(&r0, t);
    let per: Vec<(f64, f64, f64, f64)> = (0..points.len())
        .into_par_iter()
        .map(|p| {
            let x = points[p];
            let rho = masses[p] / volumes[p];
            let rho_ex = exact.density((x - c).norm(), t);
            let d0 = initial[p] - c;
            let star = if r0[p] > 0.0 {
                c + d0 * (radii[p] / r0[p])
            } else {
                initial[p]
            };
            let v_ex = masses[p] / exact.density(radii[p], t);
            (
                (rho - rho_ex).abs(),
                (x - star).norm_squared(),
                v_ex,
                (x - c).norm_squared(),
            )
        })
        .collect();
    let mut rms = 0.0;
    let mut max: f64 = 0.0;
    let mut pos = 0.0;
    let mut v_ex = 0.0;
    let mut i2 = 0.0;
    let mut i2_0 = 0.0;
    for (p, (e, d2, ve, r2)) in per.into_iter().enumerate() {
        rms += masses[p] * e * e;
        max = max.max(e);
        pos += masses[p] * d2;
        v_ex += ve;
        i2 += masses[p] * r2;
        i2_0 += masses[p] * (initial[p] - c).norm_squared();
    }
    let length = (2.0 * D as f64 * exact.kappa * t).sqrt();
    let growth = 2.0 * D as f64 * exact.kappa * total * t;
    BallErrors {
        density_rms: (rms / total).sqrt() / peak,
        density_max: max / peak,
        position_rms: (pos / total).sqrt() / length,
        volume_ratio: volumes.iter().sum::<f64>() / v_ex,
        second_moment_error: (i2 - i2_0) / growth - 1.0,
    }
}
