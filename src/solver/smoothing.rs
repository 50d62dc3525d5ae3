//! A smoothed density at the material points, for output only (the cloud's `density_smoothed`
//! field and the accuracy study): nothing here feeds back into the scheme.
//!
//! At each evaluation point `x_p` (an MP), a weighted least-squares fit of a quadratic
//! polynomial in `x` (10 coefficients in 3-D, 6 in 2-D) to the MP densities `rho_q = m_q / v_q`
//! of the `K` nearest MPs (`p` itself included), evaluated at `x_p`:
//!
//! ```text
//! minimise  sum_q w_q (c . P((x_q - x_p) / h) - rho_q)^2,   density_smoothed_p = max(c_0, 0)
//! w_q = v_q exp(-(|x_q - x_p| / h)^2),   h = distance from x_p to its (K/2 + 1)-th nearest MP
//! ```
//!
//! `P` is the monomial basis `1, u_i, u_i u_j (i <= j)` of the scaled offset `u`. The kernel is
//! a Gaussian of the distance whose width follows the local MP spacing (`h`: half the
//! neighbourhood by count, so the farthest neighbour weighs about `exp(-2^(2/D))` of the
//! nearest in a uniform lattice); the factor `v_q` makes the sum a quadrature of the L2 misfit
//! over the volume the MPs fill, so a cluster of small MPs does not outvote a large one.
//! Because the fit reproduces every polynomial of its degree, a density field that is exactly
//! quadratic (or linear) in `x` comes back to round-off, a constant one exactly. On the
//! expanding sphere it is 8-17 % (kappa t = 0.05) and 21-33 % (0.2) closer to the exact density
//! than `m_p / v_p` on the paper meshes (docs/accuracy.md, "Smoothed density"); it costs about
//! two solver steps of the same scene (docs/ros_performance.md, "Smoothed density"), most of it
//! in the k-d tree queries.
//!
//! Degenerate neighbourhoods fall back in order: quadratic, then linear (`1 + D`
//! coefficients), then the MP's own `m_p / v_p`. A fit is refused when it has fewer than
//! [`MIN_POINTS_PER_COEFFICIENT`] neighbours per coefficient, or when the Cholesky
//! factorisation of its Jacobi-scaled normal matrix meets a pivot below [`MIN_PIVOT`] (coplanar
//! or collinear MPs, coincident MPs, a normal matrix too ill-conditioned to trust). The result
//! is never NaN: a non-finite fit falls back too, and an MP whose own `m_p / v_p` is not finite
//! gives 0. A negative fit (a quadratic overshooting at a steep front) is clipped to 0, a
//! density.
//!
//! Each evaluation is a pure function of the positions, masses and volumes (one k-d tree query,
//! sums in the order of the query's result): results are bitwise independent of the number of
//! rayon threads.

use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

/// The default number of nearest MPs of a fit (`publish.density_smoothed_neighbors`).
pub const DEFAULT_NEIGHBORS: usize = 40;

/// Neighbours per coefficient a fit needs (a quadratic in 3-D: 20 of the `K`, 12 in 2-D; a
/// linear one 8 or 6). Fewer, and the fit interpolates noise rather than smoothing it.
pub const MIN_POINTS_PER_COEFFICIENT: usize = 2;

/// The smallest Cholesky pivot accepted, relative to the diagonal (the normal matrix is scaled
/// to a unit diagonal first). Below it the basis is (nearly) linearly dependent on the
/// neighbourhood, e.g. MPs on a plane in 3-D, and the fit's coefficients would carry round-off
/// amplified by more than 1e8.
pub const MIN_PIVOT: f64 = 1e-8;

/// Most coefficients of a fit (a quadratic in 3-D).
const MAX_COEFFS: usize = 10;

/// The degree of the fit that produced a value (see [`smoothed_density_with_kind`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fit {
    /// The quadratic fit.
    Quadratic,
    /// The linear fallback.
    Linear,
    /// The MP's own `m_p / v_p` (or 0 if that is not finite).
    Raw,
}

/// The smoothed density (module doc) at the MPs `at` (indices into `points`), from all MPs:
/// `points`, `masses` and `volumes` of equal length, `k` the neighbours of a fit (at least 1;
/// all MPs if fewer). Non-finite coordinates anywhere give every MP its raw `m_p / v_p`.
pub fn smoothed_density<const D: usize>(
    points: &[[f64; D]],
    masses: &[f64],
    volumes: &[f64],
    k: usize,
    at: &[usize],
) -> Vec<f64> {
    smoothed_density_with_kind(points, masses, volumes, k, at)
        .into_iter()
        .map(|(v, _)| v)
        .collect()
}

/// [`smoothed_density`] for every MP, in MP order.
pub fn smoothed_density_all<const D: usize>(
    points: &[[f64; D]],
    masses: &[f64],
    volumes: &[f64],
    k: usize,
) -> Vec<f64> {
    let at: Vec<usize> = (0..points.len()).collect();
    smoothed_density(points, masses, volumes, k, &at)
}

/// [`smoothed_density`] with the fit each value came from.
///
/// # Panics
/// If the three columns differ in length or an index of `at` is out of range.
pub fn smoothed_density_with_kind<const D: usize>(
    points: &[[f64; D]],
    masses: &[f64],
    volumes: &[f64],
    k: usize,
    at: &[usize],
) -> Vec<(f64, Fit)> {
    assert!(
        masses.len() == points.len() && volumes.len() == points.len(),
        "smoothed_density: {} points, {} masses, {} volumes",
        points.len(),
        masses.len(),
        volumes.len()
    );
    let raw = |p: usize| {
        let r = masses[p] / volumes[p];
        (if r.is_finite() { r } else { 0.0 }, Fit::Raw)
    };
    let finite = points.iter().all(|x| x.iter().all(|c| c.is_finite()));
    let tree = if finite && !points.is_empty() {
        ImmutableKdTree::<f64, D>::new_from_slice(points).ok()
    } else {
        None
    };
    let Some(tree) = tree else {
        return at.iter().map(|&p| raw(p)).collect();
    };
    let k = NonZeroUsize::new(k.clamp(1, points.len())).expect("k >= 1");
    at.par_iter()
        .with_min_len(64)
        .map_init(Vec::new, |near: &mut Vec<Neighbour<D>>, &p| {
            let x = points[p];
            near.clear();
            for r in tree
                .query(&x)
                .nearest_n::<SquaredEuclidean<f64>>(k)
                .execute()
            {
                let q = r.item as usize;
                let rho = masses[q] / volumes[q];
                // A neighbour without a usable density or weight is left out of the fit.
                if rho.is_finite() && volumes[q].is_finite() && volumes[q] > 0.0 {
                    near.push(Neighbour {
                        d2: r.distance,
                        dx: std::array::from_fn(|i| points[q][i] - x[i]),
                        rho,
                        v: volumes[q],
                    });
                }
            }
            fit_at(near).unwrap_or_else(|| raw(p))
        })
        .collect()
}

/// One neighbour of a fit.
struct Neighbour<const D: usize> {
    /// Squared distance to the evaluation point.
    d2: f64,
    /// Offset from the evaluation point.
    dx: [f64; D],
    rho: f64,
    v: f64,
}

/// The quadratic fit, else the linear one, at the origin of the offsets; `None` if neither
/// can be trusted (module doc). `near` ascending in distance.
fn fit_at<const D: usize>(near: &[Neighbour<D>]) -> Option<(f64, Fit)> {
    if near.is_empty() {
        return None;
    }
    // Width: the distance to the (K/2 + 1)-th neighbour (index K/2, the point itself first),
    // else the farthest; all coincident -> no fit.
    let h = near[(near.len() / 2).min(near.len() - 1)].d2.sqrt();
    let h = if h > 0.0 {
        h
    } else {
        near[near.len() - 1].d2.sqrt()
    };
    if !(h > 0.0 && h.is_finite()) {
        return None;
    }
    // A constant neighbourhood is its own fit, exactly (a solve would return it to round-off).
    let constant = near.iter().all(|n| n.rho == near[0].rho);
    for (degree, kind) in [(2, Fit::Quadratic), (1, Fit::Linear)] {
        let nb = coefficients(D, degree);
        if near.len() < MIN_POINTS_PER_COEFFICIENT * nb {
            continue;
        }
        if constant {
            return Some((near[0].rho.max(0.0), kind));
        }
        if let Some(c0) = solve_fit::<D>(near, h, degree, nb)
            && c0.is_finite()
        {
            return Some((c0.max(0.0), kind));
        }
    }
    None
}

/// Coefficients of a polynomial of `degree` (1 or 2) in `d` variables.
fn coefficients(d: usize, degree: usize) -> usize {
    if degree == 1 {
        1 + d
    } else {
        1 + d + d * (d + 1) / 2
    }
}

/// The basis at the scaled offset `u`: `1, u_i` and, for degree 2, `u_i u_j (i <= j)`.
fn basis<const D: usize>(u: &[f64; D], degree: usize, out: &mut [f64; MAX_COEFFS]) {
    out[0] = 1.0;
    out[1..=D].copy_from_slice(u);
    if degree == 2 {
        let mut c = 1 + D;
        for i in 0..D {
            for j in i..D {
                out[c] = u[i] * u[j];
                c += 1;
            }
        }
    }
}

/// The constant coefficient of the weighted least-squares fit; `None` for a normal matrix
/// with a non-positive diagonal entry or a scaled Cholesky pivot below [`MIN_PIVOT`].
#[allow(clippy::needless_range_loop)] // Index loops: the matrix and its factor as (row, column).
fn solve_fit<const D: usize>(
    near: &[Neighbour<D>],
    h: f64,
    degree: usize,
    nb: usize,
) -> Option<f64> {
    let mut a = [[0.0; MAX_COEFFS]; MAX_COEFFS];
    let mut b = [0.0; MAX_COEFFS];
    let mut phi = [0.0; MAX_COEFFS];
    let inv_h2 = 1.0 / (h * h);
    for n in near {
        let w = n.v * (-n.d2 * inv_h2).exp();
        let u: [f64; D] = std::array::from_fn(|i| n.dx[i] / h);
        basis(&u, degree, &mut phi);
        for i in 0..nb {
            let wi = w * phi[i];
            b[i] += wi * n.rho;
            for j in 0..=i {
                a[i][j] += wi * phi[j];
            }
        }
    }
    // Jacobi scaling to a unit diagonal, then Cholesky (lower triangle, in place).
    let mut s = [0.0; MAX_COEFFS];
    for i in 0..nb {
        if !(a[i][i] > 0.0 && a[i][i].is_finite()) {
            return None;
        }
        s[i] = 1.0 / a[i][i].sqrt();
    }
    for i in 0..nb {
        for j in 0..=i {
            a[i][j] *= s[i] * s[j];
        }
        b[i] *= s[i];
    }
    for j in 0..nb {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k];
        }
        if d.is_nan() || d < MIN_PIVOT {
            return None;
        }
        let l = d.sqrt();
        a[j][j] = l;
        for i in j + 1..nb {
            let mut v = a[i][j];
            for k in 0..j {
                v -= a[i][k] * a[j][k];
            }
            a[i][j] = v / l;
        }
    }
    // L y = b, then L^T z = y; c_0 = s_0 z_0.
    let mut y = [0.0; MAX_COEFFS];
    for i in 0..nb {
        let mut v = b[i];
        for k in 0..i {
            v -= a[i][k] * y[k];
        }
        y[i] = v / a[i][i];
    }
    for i in (0..nb).rev() {
        let mut v = y[i];
        for k in i + 1..nb {
            v -= a[k][i] * y[k];
        }
        y[i] = v / a[i][i];
    }
    Some(s[0] * y[0])
}

#[cfg(test)]
#[path = "smoothing_tests.rs"]
mod tests;
