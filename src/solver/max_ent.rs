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
//! Newton's method on `log Z` with a backtracking line search (docs/numerics.md#shape-functions: undamped Newton
//! diverges for ordinary points of the initial mesh), warm-started from the previous step's `mu`.
//! The decrease test carries a round-off slack `1e-13 (1 + |log Z|)`: without it the search stalls
//! points at the round-off floor or keeps them iterating to the cap.

use super::simd::{self, Avx2Fma, Isa, LANES, exp};
use super::types::{Matrix, Vector};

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

/// Reusable per-thread buffers (structure of arrays: the kernel streams over neighbours), and the
/// instruction sets the kernel may use ([`Scratch::with_isa`]; `Default` detects them).
#[derive(Default)]
pub struct Scratch<const D: usize> {
    /// The kernels this scratch's evaluations use (bitwise the same results either way).
    isa: Isa,
    /// The loaded neighbourhood's `x - x_a` component by component ([`Scratch::load`]):
    /// component `c` of neighbour `i` at `c * kp + i`, `kp` the neighbour count padded to whole
    /// lanes (the padding 0).
    diff: Vec<f64>,
    /// `|x - x_a|^2` of the loaded neighbourhood.
    r2: Vec<f64>,
    /// Neighbours loaded.
    loaded: usize,
    /// `d_a` component by component: component `c` of neighbour `i` at `c * kp + i`.
    d: Vec<f64>,
    /// `-gamma |d_a|^2`.
    w: Vec<f64>,
    /// The unnormalised weights `exp(w_a + mu . d_a - e_max)` of the last evaluation.
    q: Vec<f64>,
}

impl<const D: usize> Scratch<D> {
    /// Empty buffers for evaluations with the kernels of `isa` (a solver's, detected once).
    pub fn with_isa(isa: Isa) -> Self {
        Self {
            isa,
            diff: Vec::new(),
            r2: Vec::new(),
            loaded: 0,
            d: Vec::new(),
            w: Vec::new(),
            q: Vec::new(),
        }
    }

    /// Loads the neighbourhood `nbrs` of `x`: gathers the differences `x - x_a` once, for
    /// [`Scratch::squared_distances`] (the spacing `h` is chosen from them) and for every
    /// [`evaluate_loaded`] of this neighbourhood after it.
    pub fn load(&mut self, x: &Vector<D>, nodes: &[Vector<D>], nbrs: &[u32]) {
        let k = nbrs.len();
        let kp = k.div_ceil(LANES) * LANES;
        self.diff.resize(D * kp, 0.0);
        self.r2.resize(k, 0.0);
        self.r2.truncate(k);
        for (i, &a) in nbrs.iter().enumerate() {
            let d = x - nodes[a as usize];
            for c in 0..D {
                self.diff[c * kp + i] = d[c];
            }
            self.r2[i] = d.norm_squared();
        }
        for i in k..kp {
            for c in 0..D {
                self.diff[c * kp + i] = 0.0;
            }
        }
        self.loaded = k;
    }

    /// `|x - x_a|^2` of the loaded neighbourhood, in neighbour order (bitwise
    /// `(x - x_a).norm_squared()`).
    pub fn squared_distances(&self) -> &[f64] {
        &self.r2
    }
}

/// Residual below which a point whose line search can make no more progress is accepted as
/// converged: the round-off floor of `sum_a N_a d_a` for O(100) terms of size O(1) is ~1e-14;
/// 1e-9 is far above it and far below anything that matters for the step (the incremental update
/// never uses `sum N_a x_a = x` itself; docs/numerics.md#the-update).
const ROUND_OFF_FLOOR: f64 = 1e-9;

/// Evaluates the LME shape functions of the nodes `nbrs` at `x`.
///
/// * `h` - the local spacing that scales beta (`beta = gamma / h^2`).
/// * `mu` - in: the warm start (scaled Lagrange multiplier `lambda h`); out: the solution.
/// * `n_out[k]`, `grad_out[k]` - `N_a` and `grad N_a` [1/m] of node `nbrs[k]`.
///
/// On failure (`converged == false`) the outputs hold the last iterate and must not be used.
///
/// Cost: one pass over the neighbours per evaluation of `log Z` (the initial one, one per
/// Newton iteration when the full step is accepted, more when the line search backtracks) plus
/// one for the outputs; the shape functions of the accepted iterate are those of its `log Z`
/// evaluation, never recomputed.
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
    scratch.load(x, nodes, nbrs);
    evaluate_loaded(h, gamma, settings, mu, n_out, grad_out, scratch)
}

/// [`evaluate`] for the neighbourhood last [`Scratch::load`]ed into `scratch` (the same
/// results, bit for bit): the shape stage loads an MP's neighbourhood once, takes its spacing
/// from [`Scratch::squared_distances`] and solves from one or more warm starts without
/// gathering the nodes again.
pub fn evaluate_loaded<const D: usize>(
    h: f64,
    gamma: f64,
    settings: &NewtonSettings,
    mu: &mut Vector<D>,
    n_out: &mut [f64],
    grad_out: &mut [Vector<D>],
    scratch: &mut Scratch<D>,
) -> Outcome {
    if let Some(avx) = scratch.isa.avx2_fma() {
        return simd::with_avx2_fma(
            avx,
            #[inline(always)]
            || evaluate_impl::<D>(Some(avx), h, gamma, settings, mu, n_out, grad_out, scratch),
        );
    }
    evaluate_impl::<D>(None, h, gamma, settings, mu, n_out, grad_out, scratch)
}

/// The Newton solve of [`evaluate_loaded`]. With `avx` (only under [`simd::with_avx2_fma`]) the
/// kernel's multiply-adds, written as `f64::mul_add` (one rounding), are FMA instructions (the
/// portable build calls the correctly rounded `fma`), and the passes of [`eval_log_z`] over the
/// neighbours run as AVX2 intrinsics doing the portable loops' operations lane for lane:
/// results are bitwise those of the portable build (tested), only faster.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn evaluate_impl<const D: usize>(
    avx: Option<Avx2Fma>,
    h: f64,
    gamma: f64,
    settings: &NewtonSettings,
    mu: &mut Vector<D>,
    n_out: &mut [f64],
    grad_out: &mut [Vector<D>],
    scratch: &mut Scratch<D>,
) -> Outcome {
    let k = scratch.loaded;
    assert_eq!(n_out.len(), k, "outputs of the loaded neighbourhood");
    assert_eq!(grad_out.len(), k, "outputs of the loaded neighbourhood");
    let inv_h = 1.0 / h;
    // Padded to whole lanes: the padding has d = 0 and w = -inf, hence weight 0. The buffers
    // only grow; every entry of the first `kp` (`D kp` for d) is written here or, for q, by
    // each evaluation of log Z, so nothing is zeroed per call.
    let kp = k.div_ceil(LANES) * LANES;
    if scratch.d.len() < D * kp {
        scratch.d.resize(D * kp, 0.0);
    }
    scratch.w.resize(kp, f64::NEG_INFINITY);
    scratch.w.truncate(kp);
    if scratch.q.len() < kp {
        scratch.q.resize(kp, 0.0);
    }
    // d_a = (x - x_a) / h and w_a = -gamma |d_a|^2, component rows at a time (the operations
    // of `(x - x_a) * inv_h` and nalgebra's `norm_squared`, `(d_0^2 + d_1^2) + d_2^2`).
    {
        let diff = &scratch.diff[..D * kp];
        let d = &mut scratch.d[..D * kp];
        for (dv, fv) in d.iter_mut().zip(diff) {
            *dv = *fv * inv_h;
        }
        let w = &mut scratch.w[..k];
        for (i, wi) in w.iter_mut().enumerate() {
            let mut n2 = d[i] * d[i];
            for c in 1..D {
                n2 += d[c * kp + i] * d[c * kp + i];
            }
            *wi = -gamma * n2;
        }
    }
    for i in k..kp {
        scratch.w[i] = f64::NEG_INFINITY;
    }
    let Scratch { d, w, q, .. } = scratch;
    let (d, w) = (&d[..], &w[..]);

    let mut state = eval_log_z::<D>(avx, d, w, mu, q);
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
        let Some(chol) = Cholesky::new(&state.j) else {
            break;
        };
        let step = -chol.solve(&state.r);
        let slope = state.r.dot(&step); // < 0 for a descent direction
        let slack = 1e-13 * (1.0 + state.log_z.abs());
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..40 {
            let trial = *mu + step * t;
            let s = eval_log_z::<D>(avx, d, w, &trial, q);
            if s.log_z.is_finite() && s.log_z <= state.log_z + 1e-4 * t * slope + slack {
                accepted = Some((trial, s));
                break;
            }
            t *= 0.5;
        }
        iterations += 1;
        match accepted {
            Some((trial, s)) => {
                // `q` holds the weights of this, the last, evaluation.
                *mu = trial;
                state = s;
            }
            None => {
                // No progress possible: at the round-off floor, or a genuine failure.
                state = eval_log_z::<D>(avx, d, w, mu, q);
                converged = state.r.norm() <= ROUND_OFF_FLOOR;
                break;
            }
        }
    }
    let residual = state.r.norm();
    // `q` holds the weights at the accepted mu: every exit above leaves the evaluation of
    // `state` as the last one.
    if converged {
        match Cholesky::new(&state.j) {
            Some(chol) => {
                let j_inv = chol.inverse();
                for i in 0..k {
                    let p = q[i] * state.inv_z;
                    n_out[i] = p;
                    // grad N_a = -N_a J_x^-1 (x - x_a) with J_x = h^2 J and x - x_a = h d_a.
                    let di = Vector::<D>::from_fn(|c, _| d[c * kp + i]);
                    grad_out[i] = -(j_inv * di) * (p * inv_h);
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

/// `J = L L^T` of a small symmetric positive definite matrix, unrolled for the const `D`
/// (nalgebra's general routine was ~9 % of the kernel).
struct Cholesky<const D: usize> {
    l: [[f64; D]; D],
}

// Index loops: the textbook form of the factorisation and the substitutions.
#[allow(clippy::needless_range_loop)]
impl<const D: usize> Cholesky<D> {
    /// None unless every pivot is > 0 (J not positive definite, or NaN).
    #[inline(always)]
    fn new(a: &Matrix<D>) -> Option<Self> {
        let mut l = [[0.0; D]; D];
        for i in 0..D {
            for j in 0..=i {
                let mut s = a[(i, j)];
                for k in 0..j {
                    s -= l[i][k] * l[j][k];
                }
                if i == j {
                    if s.is_nan() || s <= 0.0 {
                        return None;
                    }
                    l[i][i] = s.sqrt();
                } else {
                    l[i][j] = s / l[j][j];
                }
            }
        }
        Some(Self { l })
    }

    /// `J^-1 b`.
    #[inline(always)]
    fn solve(&self, b: &Vector<D>) -> Vector<D> {
        let l = &self.l;
        let mut y = [0.0; D];
        for i in 0..D {
            let mut s = b[i];
            for k in 0..i {
                s -= l[i][k] * y[k];
            }
            y[i] = s / l[i][i];
        }
        let mut x = [0.0; D];
        for i in (0..D).rev() {
            let mut s = y[i];
            for k in i + 1..D {
                s -= l[k][i] * x[k];
            }
            x[i] = s / l[i][i];
        }
        Vector::<D>::from_fn(|i, _| x[i])
    }

    /// `J^-1`, column by column.
    #[inline(always)]
    fn inverse(&self) -> Matrix<D> {
        let mut inv = Matrix::<D>::zeros();
        for c in 0..D {
            let col = self.solve(&Vector::<D>::from_fn(|i, _| if i == c { 1.0 } else { 0.0 }));
            inv.set_column(c, &col);
        }
        inv
    }
}

struct LogZ<const D: usize> {
    log_z: f64,
    /// `1 / Z` relative to the stored weights: `N_a = q_a * inv_z`.
    inv_z: f64,
    r: Vector<D>,
    j: Matrix<D>,
}

/// log Z, its gradient r and Hessian J at `mu`; writes the unnormalised weights into `q`.
///
/// Two passes over the neighbours: the exponents and their maximum, then the weights with the
/// sums `Z`, `sum q d`, `sum q d d^T` (upper triangle) accumulated unnormalised and scaled once.
/// With `avx` (the `simd` wing's `avx2::log_z_passes`) the two passes run as AVX2 intrinsics, one register
/// per partial sum: the same operations lane for lane (multiply, add, fused multiply-add,
/// maximum) in the same order, hence the same bits as the portable loops, which LLVM vectorised
/// only partly (2-wide, partial sums spilled to the stack).
#[inline(always)]
fn eval_log_z<const D: usize>(
    avx: Option<Avx2Fma>,
    d: &[f64],
    w: &[f64],
    mu: &Vector<D>,
    q: &mut [f64],
) -> LogZ<D> {
    // Padded length (multiple of LANES); padding has d = 0, w = -inf and gets q = 0 below.
    let kp = w.len();
    assert!(kp.is_multiple_of(LANES) && d.len() >= D * kp && q.len() >= kp);
    let q = &mut q[..kp];
    let d = &d[..D * kp];
    let mut z_l = [0.0; LANES];
    let mut r_l = [[0.0; LANES]; D];
    let mut j_l = [[[0.0; LANES]; D]; D];
    if let Some(avx) = avx {
        let emax = simd::avx2_log_z_passes::<D>(avx, d, w, mu, q, &mut z_l, &mut r_l, &mut j_l);
        return finish(emax, &z_l, &r_l, &j_l);
    }
    let dc: [&[f64]; D] = std::array::from_fn(|c| &d[c * kp..(c + 1) * kp]);
    // Exponents and their maximum, LANES partial maxima.
    let mut emax_l = [f64::NEG_INFINITY; LANES];
    for (i0, (qc, wc)) in (0..kp)
        .step_by(LANES)
        .zip(q.chunks_exact_mut(LANES).zip(w.chunks_exact(LANES)))
    {
        let dl: [&[f64; LANES]; D] = std::array::from_fn(|c| lanes(dc[c], i0));
        for l in 0..LANES {
            let mut e = wc[l];
            for c in 0..D {
                e = mu[c].mul_add(dl[c][l], e);
            }
            qc[l] = e;
            emax_l[l] = emax_l[l].max(e);
        }
    }
    let emax = emax_l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    weights(q, w, emax);
    // Unnormalised sums, LANES partial sums each, added in a fixed order at the end.
    for (i0, qc) in (0..kp).step_by(LANES).zip(q.chunks_exact(LANES)) {
        let dl: [&[f64; LANES]; D] = std::array::from_fn(|c| lanes(dc[c], i0));
        for c in 0..D {
            for l in 0..LANES {
                let qd = qc[l] * dl[c][l];
                r_l[c][l] += qd;
                for e in c..D {
                    j_l[c][e][l] = qd.mul_add(dl[e][l], j_l[c][e][l]);
                }
            }
        }
        for l in 0..LANES {
            z_l[l] += qc[l];
        }
    }
    finish(emax, &z_l, &r_l, &j_l)
}

/// `q <- exp(q - emax)`, exactly 0 on the padding.
#[inline(always)]
fn weights(q: &mut [f64], w: &[f64], emax: f64) {
    exp_shifted(q, emax);
    for (v, wi) in q.iter_mut().zip(w) {
        // The padding's -inf exponents came out as exp(-708); make them exactly 0.
        if *wi == f64::NEG_INFINITY {
            *v = 0.0;
        }
    }
}

/// log Z, r and J from the partial sums.
#[inline(always)]
fn finish<const D: usize>(
    emax: f64,
    z_l: &[f64; LANES],
    r_l: &[[f64; LANES]; D],
    j_l: &[[[f64; LANES]; D]; D],
) -> LogZ<D> {
    let lane_sum = |v: &[f64; LANES]| (v[0] + v[1]) + (v[2] + v[3]);
    let z = lane_sum(z_l);
    let inv_z = 1.0 / z;
    let r = Vector::<D>::from_fn(|c, _| lane_sum(&r_l[c]) * inv_z);
    // J = sum N d d^T - r r^T, symmetric: the upper triangle mirrored.
    let j = Matrix::<D>::from_fn(|a, b| {
        let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
        lane_sum(&j_l[lo][hi]) * inv_z - r[lo] * r[hi]
    });
    LogZ {
        log_z: emax + z.ln(),
        inv_z,
        r,
        j,
    }
}

/// The `LANES` values of `v` from `i0`.
#[inline(always)]
fn lanes(v: &[f64], i0: usize) -> &[f64; LANES] {
    v[i0..i0 + LANES].try_into().expect("whole lanes")
}

/// `v <- exp(v - shift)` for `v <= shift` (the kernel's weights); vectorises.
#[inline(always)]
fn exp_shifted(v: &mut [f64], shift: f64) {
    for x in v.iter_mut() {
        *x = exp_nonpositive(*x - shift);
    }
}

/// `exp(x)` for `x <= 0`, branch-free so that loops over it vectorise; relative error below
/// 1e-15 (tested against `f64::exp`) for `x >= -708`; inputs below -708 give `exp(-708)`
/// ~ 3e-308 instead of a smaller number or 0 (weights that small vanish against the largest
/// weight, 1, in every sum); NaN stays NaN.
///
/// `x = n ln 2 + r` with `n = round(x / ln 2)` (the 1.5 * 2^52 rounding trick, whose bit
/// pattern also carries `n` as an integer), `|r| <= ln 2 / 2` (Cody-Waite: `ln 2` split so
/// that `n ln2_hi` is exact), `exp(r)` by its Taylor polynomial of degree 13 (truncation
/// `0.347^14 / 14! ~ 4e-18`), and `2^n` built in the exponent bits.
#[inline(always)]
fn exp_nonpositive(x: f64) -> f64 {
    use exp::{C, LN2_HI, LN2_LO, LOG2E, MAGIC};
    let x = if x < -708.0 { -708.0 } else { x };
    let t = x.mul_add(LOG2E, MAGIC);
    let n = t - MAGIC;
    let r = (-n).mul_add(LN2_LO, (-n).mul_add(LN2_HI, x));
    let mut p = C[0];
    for c in &C[1..] {
        p = p.mul_add(r, *c);
    }
    let p = p.mul_add(r, 1.0).mul_add(r, 1.0);
    // t's low mantissa bits hold n (two's complement): 2^n = (n + 1023) << 52.
    let n_int = t.to_bits().wrapping_sub(MAGIC.to_bits());
    let scale = f64::from_bits(n_int.wrapping_add(1023) << 52);
    p * scale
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

    /// The kernel's exp against the standard library's: 1e-15 relative is ~5 ulp, the budget
    /// for a 13-term polynomial plus range reduction (f64::exp itself is within 1 ulp).
    #[test]
    fn exp_matches_std_to_1e_15() {
        let mut worst = 0.0f64;
        let mut s = 987654321u64;
        let mut xs: Vec<f64> = (0..200_000)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                -((s >> 11) as f64 / (1u64 << 53) as f64) * 708.0
            })
            .collect();
        // Near the range-reduction boundaries and the ends.
        for n in 0..1021 {
            let b = -(n as f64 + 0.5) * std::f64::consts::LN_2;
            xs.extend([b, b.next_up(), b.next_down()]);
        }
        xs.extend([0.0, -0.0, -1e-300, -1e-17, -708.0, -707.999]);
        for &x in &xs {
            let got = exp_nonpositive(x);
            let want = x.exp();
            worst = worst.max(((got - want) / want).abs());
        }
        assert!(worst <= 1e-15, "worst relative error {worst:e}");
        assert!(exp_nonpositive(f64::NAN).is_nan());
        assert_eq!(exp_nonpositive(-1e6), exp_nonpositive(-708.0));
    }

    /// The AVX2+FMA build of the kernel gives bitwise the portable build's results (every
    /// multiply-add is an `f64::mul_add`, same order), so results do not depend on the machine's
    /// instruction set.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn avx2_and_portable_kernels_agree_bitwise() {
        let isa = Isa::detect();
        if isa.avx2_fma().is_none() {
            return;
        }
        let nodes = lattice_nodes();
        // 343 nodes, not a multiple of the lane count: the padding is exercised.
        let nbrs: Vec<u32> = (0..nodes.len() as u32).collect();
        let st = NewtonSettings::default();
        // Points inside the lattice's hull (cold and warm solves), near its edge and outside
        // (a failing solve), and neighbourhoods of every padding length.
        // gamma = 30 puts the far nodes' exponents below exp's floor of -708.
        let mut cases: Vec<(Vector<3>, usize, f64)> = vec![
            (Vector::<3>::new(0.13, -0.21, 0.07), 339, 1.8),
            (Vector::<3>::new(-1.2, 0.9, 1.1), 339, 1.8),
            (Vector::<3>::new(0.13, -0.21, 0.07), 342, 30.0),
        ];
        for i in 0..24 {
            let t = i as f64;
            let x = Vector::<3>::new((t * 0.61).sin(), (t * 0.37).cos(), (t * 0.23).sin()) * 1.4;
            cases.push((x, 339 - i % 4, if i % 5 == 0 { 30.0 } else { 1.8 }));
        }
        let mut floored = false;
        for (x, len, gamma) in cases {
            let run = |avx: bool| {
                let mut n = vec![0.0; nodes.len()];
                let mut g = vec![Vector::<3>::zeros(); nodes.len()];
                let mut mu = Vector::<3>::zeros();
                let mut s = Scratch::with_isa(if avx { isa } else { Isa::portable() });
                s.load(&x, &nodes, &nbrs[..len]);
                let out = evaluate_loaded(
                    0.5,
                    gamma,
                    &st,
                    &mut mu,
                    &mut n[..len],
                    &mut g[..len],
                    &mut s,
                );
                (out, n, g, mu)
            };
            let (oa, na, ga, ma) = run(true);
            let (op, np, gp, mp) = run(false);
            assert!(oa.converged || x.norm() > 1.0, "{x:?}: {oa:?}");
            floored |= gamma > 2.0 && oa.converged && na.iter().any(|&v| v > 0.0 && v < 1e-300);
            assert_eq!(oa.iterations, op.iterations);
            assert_eq!(oa.converged, op.converged);
            assert_eq!(oa.residual.to_bits(), op.residual.to_bits());
            assert_eq!(ma, mp);
            assert!(na.iter().zip(&np).all(|(a, b)| a.to_bits() == b.to_bits()));
            assert!(ga.iter().zip(&gp).all(|(a, b)| a == b));
        }
        assert!(floored, "no converged case reached exp's floor");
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
