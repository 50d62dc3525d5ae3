//! The AVX2 (and AVX2 + FMA) kernels: each the operations of its scalar twin lane for lane, in
//! the same order, hence the same bits (the table and the tests are in `simd/mod.rs`). Every
//! entry point is safe and takes a token of [`super::Isa`]'s detection ([`Avx2`] or
//! [`Avx2Fma`]): the one argument each `unsafe` call below rests on.
#![allow(unsafe_code)]
#![allow(clippy::needless_range_loop)]

use std::arch::x86_64::*;

use super::{Avx2, Avx2Fma, LANES, Matrix, NodeSums, Vector, exp};

/// [`super::with_avx2_fma`]: `f` inside a function compiled for AVX2 and FMA.
#[inline(always)]
pub(crate) fn with_avx2_fma<R>(_: Avx2Fma, f: impl FnOnce() -> R) -> R {
    #[target_feature(enable = "avx2,fma")]
    fn run<R>(f: impl FnOnce() -> R) -> R {
        f()
    }
    // SAFETY: the token exists only where AVX2 and FMA were detected.
    unsafe { run(f) }
}

/// [`super::gathered_gradient`] on AVX2: [`gathered_gradient_kernel`].
#[inline(always)]
pub(crate) fn gathered_gradient<const D: usize>(
    _: Avx2,
    nodes: &[u32],
    n: &[f64],
    grad: &[Vector<D>],
    dx4: &[[f64; 4]],
) -> (Vector<D>, Matrix<D>) {
    // SAFETY: the token exists only where AVX2 was detected; the kernel checks its slices.
    unsafe { gathered_gradient_kernel(nodes, n, grad, dx4) }
}

/// [`super::accumulate`] on AVX2: [`accumulate_kernel`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn accumulate<const D: usize>(
    _: Avx2,
    row: &mut [NodeSums],
    nbrs: &[u32],
    n: &[f64],
    grad: &[Vector<D>],
    mass: f64,
    mass_kappa: f64,
    h: f64,
) {
    // SAFETY: the token exists only where AVX2 was detected.
    unsafe { accumulate_kernel(row, nbrs, n, grad, mass, mass_kappa, h) }
}

/// The two passes of `max_ent::eval_log_z` in AVX2 intrinsics (4 lanes, the portable loops'
/// `LANES`): the exponents `w + mu . d` into `q` and their maximum `emax` (returned), the
/// weights `q = exp(q - emax)` (0 on the padding), and the partial sums `Z`, `sum q d`,
/// `sum q d d^T` (upper triangle) into `z_l`, `r_l`, `j_l`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn log_z_passes<const D: usize>(
    _: Avx2Fma,
    d: &[f64],
    w: &[f64],
    mu: &Vector<D>,
    q: &mut [f64],
    z_l: &mut [f64; LANES],
    r_l: &mut [[f64; LANES]; D],
    j_l: &mut [[[f64; LANES]; D]; D],
) -> f64 {
    // SAFETY: the token exists only where AVX2 and FMA were detected; the kernels check their
    // slice lengths.
    let emax_l = unsafe { exponents::<D>(d, w, mu, q) };
    let emax = emax_l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    // SAFETY: as above.
    unsafe {
        weights(w, emax, q);
        sums::<D>(d, q, z_l, r_l, j_l);
    }
    emax
}

/// `sum_a N_a dx_a` and `sum_a dx_a grad N_a^T` over an MP's slots (`nodes`, `n`, `grad`
/// its slot arrays; `dx4` the nodal displacements padded to 4 lanes), each component as
/// the scalar loop of `update_points` forms it: `disp_c += dx_c N`, `g_cj += dx_c grad_j`
/// (a multiply, then an add, slot after slot). The bits of that loop, four components a
/// register (the lanes past D are zeros and unused).
#[target_feature(enable = "avx2")]
fn gathered_gradient_kernel<const D: usize>(
    nodes: &[u32],
    n: &[f64],
    grad: &[Vector<D>],
    dx4: &[[f64; 4]],
) -> (Vector<D>, Matrix<D>) {
    assert!(D <= 4 && n.len() == nodes.len() && grad.len() == nodes.len());
    let mut disp = _mm256_setzero_pd();
    let mut g = [_mm256_setzero_pd(); D];
    for ((&a, &w), gr) in nodes.iter().zip(n).zip(grad) {
        // SAFETY: dx4[a] holds 4 doubles (indexing checks a).
        let d = unsafe { _mm256_loadu_pd(dx4[a as usize].as_ptr()) };
        disp = _mm256_add_pd(disp, _mm256_mul_pd(d, _mm256_set1_pd(w)));
        for j in 0..D {
            g[j] = _mm256_add_pd(g[j], _mm256_mul_pd(d, _mm256_set1_pd(gr[j])));
        }
    }
    let mut out = [0.0; 4];
    // SAFETY: out holds 4 doubles.
    unsafe { _mm256_storeu_pd(out.as_mut_ptr(), disp) };
    let disp = Vector::<D>::from_fn(|c, _| out[c]);
    let mut cols = [[0.0; 4]; D];
    for j in 0..D {
        // SAFETY: as above.
        unsafe { _mm256_storeu_pd(cols[j].as_mut_ptr(), g[j]) };
    }
    (disp, Matrix::<D>::from_fn(|c, j| cols[j][c]))
}

/// [`accumulate`](super::accumulate_scalar) a node's sums at a time: `[N, grad N] * [m, m kappa,
/// ...]` added to the row's `mf` in one register (lane by lane the scalar loop's multiply
/// and add), then the spacing's minimum.
#[target_feature(enable = "avx2")]
fn accumulate_kernel<const D: usize>(
    row: &mut [NodeSums],
    nbrs: &[u32],
    n: &[f64],
    grad: &[Vector<D>],
    mass: f64,
    mass_kappa: f64,
    h: f64,
) {
    assert!(D <= 3);
    let scale = _mm256_set_pd(mass_kappa, mass_kappa, mass_kappa, mass);
    for ((&a, &na), ga) in nbrs.iter().zip(n).zip(grad) {
        let mut v = [0.0; 4];
        v[0] = na;
        for c in 0..D {
            v[1 + c] = ga[c];
        }
        let e = &mut row[a as usize];
        // SAFETY: v and e.mf hold 4 doubles.
        unsafe {
            let sum = _mm256_add_pd(
                _mm256_loadu_pd(e.mf.as_ptr()),
                _mm256_mul_pd(_mm256_loadu_pd(v.as_ptr()), scale),
            );
            _mm256_storeu_pd(e.mf.as_mut_ptr(), sum);
        }
        e.h = e.h.min(h);
    }
}

/// Exponents `w + mu . d` into `q` and their lane-wise maxima. `_mm256_max_pd(e, m)` is
/// `if e > m { e } else { m }`: `f64::max` for every input the kernel meets (m is never NaN;
/// a NaN e leaves m as `f64::max` does; the sign of a zero maximum changes neither the
/// weights nor log Z).
#[target_feature(enable = "avx2,fma")]
fn exponents<const D: usize>(d: &[f64], w: &[f64], mu: &Vector<D>, q: &mut [f64]) -> [f64; LANES] {
    let kp = w.len();
    assert!(kp.is_multiple_of(LANES) && d.len() >= D * kp && q.len() >= kp);
    let mut m = [_mm256_setzero_pd(); D];
    for c in 0..D {
        m[c] = _mm256_set1_pd(mu[c]);
    }
    let mut emax = _mm256_set1_pd(f64::NEG_INFINITY);
    let mut i = 0;
    while i < kp {
        // SAFETY: i + LANES <= kp, and d holds D rows of kp, q at least kp (asserted).
        unsafe {
            let mut e = _mm256_loadu_pd(w.as_ptr().add(i));
            for c in 0..D {
                e = _mm256_fmadd_pd(m[c], _mm256_loadu_pd(d.as_ptr().add(c * kp + i)), e);
            }
            _mm256_storeu_pd(q.as_mut_ptr().add(i), e);
            emax = _mm256_max_pd(e, emax);
        }
        i += LANES;
    }
    let mut out = [0.0; LANES];
    // SAFETY: out holds LANES doubles.
    unsafe { _mm256_storeu_pd(out.as_mut_ptr(), emax) };
    out
}

/// `max_ent::weights` lane by lane: `q = exp(e - emax)` by
/// `max_ent::exp_nonpositive`'s operations, 0 where `w = -inf` (a blend:
/// LLVM made masked stores of the portable loop's `if`).
#[target_feature(enable = "avx2,fma")]
fn weights(w: &[f64], emax: f64, q: &mut [f64]) {
    let kp = w.len();
    assert!(kp.is_multiple_of(LANES) && q.len() >= kp);
    let shift = _mm256_set1_pd(emax);
    let floor = _mm256_set1_pd(-708.0);
    let log2e = _mm256_set1_pd(exp::LOG2E);
    let magic = _mm256_set1_pd(exp::MAGIC);
    let ln2_hi = _mm256_set1_pd(exp::LN2_HI);
    let ln2_lo = _mm256_set1_pd(exp::LN2_LO);
    let one = _mm256_set1_pd(1.0);
    let magic_bits = _mm256_set1_epi64x(exp::MAGIC.to_bits() as i64);
    let bias = _mm256_set1_epi64x(1023);
    let neg_inf = _mm256_set1_pd(f64::NEG_INFINITY);
    let sign = _mm256_set1_pd(-0.0);
    let mut i = 0;
    while i < kp {
        // SAFETY: i + LANES <= kp <= q.len() (asserted).
        unsafe {
            // exp_nonpositive(e - emax): `max(-708, x)` is `if x < -708 { -708 } else { x }`
            // (a NaN x stays NaN: max_pd returns its second operand when unordered).
            let x = _mm256_sub_pd(_mm256_loadu_pd(q.as_ptr().add(i)), shift);
            let x = _mm256_max_pd(floor, x);
            let t = _mm256_fmadd_pd(x, log2e, magic);
            let n = _mm256_sub_pd(t, magic);
            let neg_n = _mm256_xor_pd(n, sign); // -n, exactly
            let rr = _mm256_fmadd_pd(neg_n, ln2_lo, _mm256_fmadd_pd(neg_n, ln2_hi, x));
            let mut p = _mm256_set1_pd(exp::C[0]);
            for c in &exp::C[1..] {
                p = _mm256_fmadd_pd(p, rr, _mm256_set1_pd(*c));
            }
            let p = _mm256_fmadd_pd(_mm256_fmadd_pd(p, rr, one), rr, one);
            let n_int = _mm256_sub_epi64(_mm256_castpd_si256(t), magic_bits);
            let scale = _mm256_castsi256_pd(_mm256_slli_epi64::<52>(_mm256_add_epi64(n_int, bias)));
            let e = _mm256_mul_pd(p, scale);
            let pad = _mm256_cmp_pd::<_CMP_EQ_OQ>(_mm256_loadu_pd(w.as_ptr().add(i)), neg_inf);
            _mm256_storeu_pd(q.as_mut_ptr().add(i), _mm256_andnot_pd(pad, e));
        }
        i += LANES;
    }
}

/// The partial sums `Z`, `sum q d`, `sum q d d^T` (upper triangle), lane by lane as the
/// portable loop: `qd = q d_c`, `r_c += qd`, `j_ce = fma(qd, d_e, j_ce)`, `z += q`.
#[target_feature(enable = "avx2,fma")]
fn sums<const D: usize>(
    d: &[f64],
    q: &[f64],
    z_l: &mut [f64; LANES],
    r_l: &mut [[f64; LANES]; D],
    j_l: &mut [[[f64; LANES]; D]; D],
) {
    let kp = q.len();
    assert!(kp.is_multiple_of(LANES) && d.len() >= D * kp);
    let mut z = _mm256_setzero_pd();
    let mut r = [_mm256_setzero_pd(); D];
    let mut j = [[_mm256_setzero_pd(); D]; D];
    let mut i = 0;
    while i < kp {
        // SAFETY: i + LANES <= kp, and d holds D rows of kp (asserted).
        unsafe {
            let qv = _mm256_loadu_pd(q.as_ptr().add(i));
            let mut dv = [_mm256_setzero_pd(); D];
            for c in 0..D {
                dv[c] = _mm256_loadu_pd(d.as_ptr().add(c * kp + i));
            }
            for c in 0..D {
                let qd = _mm256_mul_pd(qv, dv[c]);
                r[c] = _mm256_add_pd(r[c], qd);
                for e in c..D {
                    j[c][e] = _mm256_fmadd_pd(qd, dv[e], j[c][e]);
                }
            }
            z = _mm256_add_pd(z, qv);
        }
        i += LANES;
    }
    // SAFETY: every destination holds LANES doubles.
    unsafe {
        _mm256_storeu_pd(z_l.as_mut_ptr(), z);
        for c in 0..D {
            _mm256_storeu_pd(r_l[c].as_mut_ptr(), r[c]);
            for e in c..D {
                _mm256_storeu_pd(j_l[c][e].as_mut_ptr(), j[c][e]);
            }
        }
    }
}
