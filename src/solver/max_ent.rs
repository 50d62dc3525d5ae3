//! Local maximum-entropy (LME) shape functions (Arroyo & Ortiz 2006), the interpolation of the
//! incremental transport map in the seed paper (Sec. 2.2.2, eq. 31; Sec. 2.3).
//!
//! For a point `x` with neighbour nodes `x_a` (a in S) and locality `beta = gamma / h^2`:
//!
//! ```text
//!   N_a(x) = exp(-beta |x - x_a|^2 + lambda . (x - x_a)) / Z(x, lambda)
//!   lambda* = argmin_lambda log Z(x, lambda)
//! ```
//!
//! `log Z` is smooth and strictly convex in `lambda` when `x` lies inside the convex hull of its
//! neighbours. Its gradient is `r = sum_a N_a (x - x_a)` (zero at the minimiser: that is the
//! linear reproduction `sum_a N_a x_a = x`, eq. 32b; eq. 32a holds by construction) and its
//! Hessian is `J = sum_a N_a (x - x_a)(x - x_a)^T - r r^T`. With beta held constant at the point,
//! differentiating `r(x, lambda*(x)) = 0` gives
//!
//! ```text
//!   grad N_a = -N_a J^-1 (x - x_a).
//! ```
//!
//! Everything is computed in variables scaled by the local spacing `h`: `d_a = (x - x_a) / h`,
//! `mu = lambda h`, so that `beta |x - x_a|^2 = gamma |d_a|^2` and the Newton problem is O(1)
//! whatever the size of the scene (scale invariance is tested).
//!
//! Newton's method on `log Z` with a backtracking line search (FINDINGS trap 5: undamped Newton
//! diverges for ordinary points of the initial mesh), warm-started from the previous step's `mu`.
//! The decrease test carries a round-off slack `1e-13 (1 + |log Z|)`: without it the search stalls
//! points at the round-off floor or keeps them iterating to the cap.

use super::{Matrix, Vector};

/// Settings of the Newton solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NewtonSettings {
    /// Convergence: `|r| / h <= tolerance` (dimensionless). Default 1e-12.
    pub tolerance: f64,
    /// Iteration cap. Default 50.
    pub max_iterations: u32,
}

impl Default for NewtonSettings {
    fn default() -> Self {
        Self {
            tolerance: 1e-12,
            max_iterations: 50,
        }
    }
}

/// How one evaluation went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// Newton iterations taken.
    pub iterations: u32,
    /// Whether `|r| / h` reached the tolerance (or the round-off floor, see [`evaluate`]).
    pub converged: bool,
    /// Final `|r| / h`.
    pub residual: f64,
}

/// Reusable per-thread buffers.
#[derive(Default)]
pub struct Scratch<const D: usize> {
    d: Vec<Vector<D>>,
    w: Vec<f64>,
    p: Vec<f64>,
}

/// Residual below which a point whose line search can make no more progress is accepted as
/// converged: the round-off floor of `sum_a N_a d_a` for O(100) terms of size O(1) is ~1e-14;
/// 1e-9 is far above it and far below anything that matters for the step (the incremental update
/// never uses `sum N_a x_a = x` itself; FINDINGS trap 6).
const ROUND_OFF_FLOOR: f64 = 1e-9;

/// Evaluates the LME shape functions of the nodes `nbrs` at `x`.
///
/// * `h` - the local spacing that scales beta (`beta = gamma / h^2`).
/// * `mu` - in: the warm start (scaled Lagrange multiplier `lambda h`); out: the solution.
/// * `n_out[k]`, `grad_out[k]` - `N_a` and `grad N_a` [1/m] of node `nbrs[k]`.
///
/// On failure (`converged == false`) the outputs hold the last iterate and must not be used.
#[allow(clippy::too_many_arguments)]
pub fn evaluate<const D: usize>(
    x: &Vector<D>,
    nodes: &[Vector<D>],
    nbrs: &[u32],
    h: f64,
    gamma: f64,
    settings: &NewtonSettings,
    mu: &mut Vector<D>,
    n_out: &mut [f64],
    grad_out: &mut [Vector<D>],
    scratch: &mut Scratch<D>,
) -> Outcome {
    let k = nbrs.len();
    debug_assert_eq!(n_out.len(), k);
    debug_assert_eq!(grad_out.len(), k);
    let inv_h = 1.0 / h;
    scratch.d.clear();
    scratch.w.clear();
    for &a in nbrs {
        let d = (x - nodes[a as usize]) * inv_h;
        scratch.w.push(-gamma * d.norm_squared());
        scratch.d.push(d);
    }
    scratch.p.resize(k, 0.0);

    let mut state = eval_log_z(&scratch.d, &scratch.w, mu, &mut scratch.p);
    let mut iterations = 0;
    let mut converged = false;
    loop {
        let res = state.r.norm();
        if res <= settings.tolerance {
            converged = true;
            break;
        }
        if iterations >= settings.max_iterations {
            break;
        }
        let Some(chol) = state.j.cholesky() else {
            break;
        };
        let step = -chol.solve(&state.r);
        let slope = state.r.dot(&step); // < 0 for a descent direction
        let slack = 1e-13 * (1.0 + state.log_z.abs());
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..40 {
            let trial = *mu + step * t;
            let s = eval_log_z(&scratch.d, &scratch.w, &trial, &mut scratch.p);
            if s.log_z.is_finite() && s.log_z <= state.log_z + 1e-4 * t * slope + slack {
                accepted = Some((trial, s));
                break;
            }
            t *= 0.5;
        }
        iterations += 1;
        match accepted {
            Some((trial, s)) => {
                *mu = trial;
                state = s;
            }
            None => {
                // No progress possible: at the round-off floor, or a genuine failure.
                state = eval_log_z(&scratch.d, &scratch.w, mu, &mut scratch.p);
                converged = state.r.norm() <= ROUND_OFF_FLOOR;
                break;
            }
        }
    }
    let residual = state.r.norm();
    // Final shape functions and gradients at the accepted mu (scratch.p holds them).
    eval_log_z(&scratch.d, &scratch.w, mu, &mut scratch.p);
    if converged {
        match state.j.cholesky() {
            Some(chol) => {
                let j_inv = chol.inverse();
                for i in 0..k {
                    let p = scratch.p[i];
                    n_out[i] = p;
                    // grad N_a = -N_a J_x^-1 (x - x_a) with J_x = h^2 J and x - x_a = h d_a.
                    grad_out[i] = -(j_inv * scratch.d[i]) * (p * inv_h);
                }
            }
            None => converged = false,
        }
    }
    Outcome {
        iterations,
        converged,
        residual,
    }
}

struct LogZ<const D: usize> {
    log_z: f64,
    r: Vector<D>,
    j: Matrix<D>,
}

/// log Z, its gradient r and Hessian J at `mu`; writes the shape functions into `p`.
fn eval_log_z<const D: usize>(
    d: &[Vector<D>],
    w: &[f64],
    mu: &Vector<D>,
    p: &mut [f64],
) -> LogZ<D> {
    let mut emax = f64::NEG_INFINITY;
    for (i, di) in d.iter().enumerate() {
        let e = w[i] + mu.dot(di);
        p[i] = e;
        if e > emax {
            emax = e;
        }
    }
    let mut z = 0.0;
    for pi in p.iter_mut() {
        *pi = (*pi - emax).exp();
        z += *pi;
    }
    let inv_z = 1.0 / z;
    let mut r = Vector::<D>::zeros();
    let mut j = Matrix::<D>::zeros();
    for (i, di) in d.iter().enumerate() {
        let pi = p[i] * inv_z;
        p[i] = pi;
        r += di * pi;
        // Symmetric rank-one update; the full matrix is cheap at D <= 3.
        j += (di * pi) * di.transpose();
    }
    j -= r * r.transpose();
    LogZ {
        log_z: emax + z.ln(),
        r,
        j,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn lattice_nodes() -> Vec<Vector<3>> {
        let mut v = Vec::new();
        for i in -3..=3 {
            for j in -3..=3 {
                for k in -3..=3 {
                    v.push(Vector::<3>::new(i as f64, j as f64, k as f64) * 0.5);
                }
            }
        }
        v
    }

    /// Evaluates at x with all nodes as neighbours.
    fn eval_all(
        nodes: &[Vector<3>],
        x: Vector<3>,
        gamma: f64,
    ) -> (Outcome, Vec<f64>, Vec<Vector<3>>) {
        let nbrs: Vec<u32> = (0..nodes.len() as u32).collect();
        let mut n = vec![0.0; nodes.len()];
        let mut g = vec![Vector::<3>::zeros(); nodes.len()];
        let mut mu = Vector::<3>::zeros();
        let out = evaluate(
            &x,
            nodes,
            &nbrs,
            0.5,
            gamma,
            &NewtonSettings::default(),
            &mut mu,
            &mut n,
            &mut g,
            &mut Scratch::default(),
        );
        (out, n, g)
    }

    #[test]
    fn gradient_matches_central_differences() {
        let nodes = lattice_nodes();
        let x = Vector::<3>::new(0.13, -0.21, 0.07);
        let (out, _, g) = eval_all(&nodes, x, 1.8);
        assert!(out.converged);
        let eps = 1e-6;
        for axis in 0..3 {
            let mut e = Vector::<3>::zeros();
            e[axis] = eps;
            let (_, np, _) = eval_all(&nodes, x + e, 1.8);
            let (_, nm, _) = eval_all(&nodes, x - e, 1.8);
            for a in 0..nodes.len() {
                let fd = (np[a] - nm[a]) / (2.0 * eps);
                // Central differences are accurate to O(eps^2) ~ 1e-12 plus round-off
                // 1e-16 / eps ~ 1e-10 on values of O(1).
                assert!(
                    (fd - g[a][axis]).abs() <= 1e-8,
                    "node {a} axis {axis}: fd {fd} vs {}",
                    g[a][axis]
                );
            }
        }
    }

    fn random_cloud() -> impl Strategy<Value = (Vec<Vector<3>>, Vector<3>, f64)> {
        (
            proptest::collection::vec(
                (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)
                    .prop_map(|(a, b, c)| Vector::<3>::new(a, b, c)),
                30..80,
            ),
            (-0.3f64..0.3, -0.3f64..0.3, -0.3f64..0.3)
                .prop_map(|(a, b, c)| Vector::<3>::new(a, b, c)),
            0.5f64..4.0,
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        /// Consistency of the shape functions on random point sets (x well inside the hull):
        /// partition of unity, linear reproduction, sum grad N = 0, sum x_a (x) grad N_a = I.
        #[test]
        fn consistency_on_random_sets((mut nodes, x, gamma) in random_cloud()) {
            // Surround the cloud with the cube corners so that x is strictly inside the hull.
            for c in 0..8 {
                nodes.push(Vector::<3>::new(
                    if c & 1 == 0 { -1.2 } else { 1.2 },
                    if c & 2 == 0 { -1.2 } else { 1.2 },
                    if c & 4 == 0 { -1.2 } else { 1.2 },
                ));
            }
            let (out, n, g) = eval_all(&nodes, x, gamma);
            prop_assert!(out.converged, "{out:?}");
            let sum_n: f64 = n.iter().sum();
            let mut lin = Vector::<3>::zeros();
            let mut sum_g = Vector::<3>::zeros();
            let mut xg = Matrix::<3>::zeros();
            for a in 0..nodes.len() {
                prop_assert!(n[a] >= 0.0);
                lin += nodes[a] * n[a];
                sum_g += g[a];
                xg += nodes[a] * g[a].transpose();
            }
            // Tolerances 1e-10: Newton stops at |r|/h <= 1e-12; sums of O(100) terms of O(1)
            // add round-off ~1e-14; gradients carry cond(J) ~ 1e2 on top.
            prop_assert!((sum_n - 1.0).abs() <= 1e-12);
            prop_assert!((lin - x).norm() <= 1e-10, "linear reproduction {}", (lin - x).norm());
            prop_assert!(sum_g.norm() <= 1e-10, "sum grad N {}", sum_g.norm());
            prop_assert!((xg - Matrix::<3>::identity()).norm() <= 1e-10, "sum x (x) grad N {}", (xg - Matrix::<3>::identity()).norm());
        }
    }

    #[test]
    fn outside_hull_is_reported_not_hidden() {
        let nodes = lattice_nodes();
        let (out, _, _) = eval_all(&nodes, Vector::<3>::new(2.0, 0.0, 0.0), 1.8);
        assert!(!out.converged, "{out:?}");
    }

    #[test]
    fn warm_start_needs_no_iteration() {
        let nodes = lattice_nodes();
        let nbrs: Vec<u32> = (0..nodes.len() as u32).collect();
        let x = Vector::<3>::new(0.1, 0.2, -0.3);
        let mut n = vec![0.0; nodes.len()];
        let mut g = vec![Vector::<3>::zeros(); nodes.len()];
        let mut mu = Vector::<3>::zeros();
        let mut s = Scratch::default();
        let st = NewtonSettings::default();
        let first = evaluate(
            &x, &nodes, &nbrs, 0.5, 1.8, &st, &mut mu, &mut n, &mut g, &mut s,
        );
        let second = evaluate(
            &x, &nodes, &nbrs, 0.5, 1.8, &st, &mut mu, &mut n, &mut g, &mut s,
        );
        assert!(first.converged && first.iterations > 0);
        assert!(second.converged);
        assert_eq!(second.iterations, 0);
    }
}
