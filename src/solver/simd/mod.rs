//! The one wing for SIMD code: the instruction sets the kernels may use, chosen once per solver,
//! and a safe dispatch to the kernels. The intrinsics live one file per instruction set
//! (`avx2.rs`), each kernel beside the scalar twin it must equal bit for bit, with the test that
//! says so.
//!
//! ```text
//!   Isa::detect()       once, in Solver::new (and in Scratch::default for direct max_ent users)
//!     -> Isa            carried by the solver and its max-ent scratches
//!     -> avx2::Avx2 / avx2::Avx2Fma tokens: only detection makes them, so a kernel taking one
//!        runs only where its instructions exist (the safety argument of every `unsafe` call)
//! ```
//!
//! Kernels (AVX2 in `avx2.rs`, the scalar twin here or where named):
//!
//! | kernel | scalar twin | test |
//! |---|---|---|
//! | `accumulate`: the flux stage's per-node sums | `accumulate_scalar` | `the_avx2_flux_sums_are_the_scalar_ones` |
//! | `gathered_gradient`: the update pass's sums | `gathered_gradient_scalar` | `the_avx2_update_sums_are_the_scalar_ones` |
//! | `avx2::log_z_passes` under `with_avx2_fma`: the max-ent kernel | the portable loops of `max_ent::eval_log_z` | `max_ent::tests::avx2_and_portable_kernels_agree_bitwise` |
//!
//! Imports nothing of the core but `solver/types.rs`.

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2;

use super::types::{Matrix, Vector};

/// Lanes of the max-ent kernel's loops (4 doubles: one AVX2 register).
pub(crate) const LANES: usize = 4;

/// The constants of `max_ent::exp_nonpositive` (shared with its AVX2 form, `avx2.rs` `weights`).
pub(crate) mod exp {
    pub(crate) const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52
    pub(crate) const LOG2E: f64 = std::f64::consts::LOG2_E;
    // fdlibm's split of ln 2: LN2_HI has its low 32 bits zero, LN2_HI + LN2_LO = ln 2 to ~1e-26.
    pub(crate) const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000); // 6.93147180369123816490e-01
    pub(crate) const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76); // 1.90821492927058770002e-10
    /// 1/k!, k = 13 down to 2.
    pub(crate) const C: [f64; 12] = [
        1.0 / 6_227_020_800.0,
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
    ];
}

/// The instruction sets the solver's kernels use on this machine. Built only by
/// [`Isa::detect`] (or [`Isa::portable`]): holding one that says AVX2 means the CPU has it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Isa {
    avx2: Option<Avx2>,
    avx2_fma: Option<Avx2Fma>,
}

/// Proof that the CPU has AVX2 (made only by [`Isa::detect`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Avx2(());

/// Proof that the CPU has AVX2 and FMA (made only by [`Isa::detect`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Avx2Fma(());

impl Isa {
    /// What this CPU supports (the one feature detection of a solver).
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 = std::arch::is_x86_feature_detected!("avx2");
            let fma = std::arch::is_x86_feature_detected!("fma");
            Self {
                avx2: avx2.then_some(Avx2(())),
                avx2_fma: (avx2 && fma).then_some(Avx2Fma(())),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        Self::portable()
    }

    /// The scalar kernels only (the same results: every kernel is bitwise its scalar twin).
    pub const fn portable() -> Self {
        Self {
            avx2: None,
            avx2_fma: None,
        }
    }

    /// Whether the AVX2 kernels run.
    pub fn has_avx2(self) -> bool {
        self.avx2.is_some()
    }

    /// The AVX2 token, where the CPU has it.
    pub(crate) fn avx2(self) -> Option<Avx2> {
        self.avx2
    }

    /// The AVX2 + FMA token, where the CPU has both.
    pub(crate) fn avx2_fma(self) -> Option<Avx2Fma> {
        self.avx2_fma
    }
}

impl Default for Isa {
    /// [`Isa::detect`].
    fn default() -> Self {
        Self::detect()
    }
}

/// Runs `f` in a function compiled for AVX2 and FMA: `f64::mul_add` there is one FMA
/// instruction (elsewhere a call of the correctly rounded `fma`: the same bits), and AVX2+FMA
/// kernels inline into it. `f` should be `#[inline(always)]`.
#[inline(always)]
pub(crate) fn with_avx2_fma<R>(isa: Avx2Fma, f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        avx2::with_avx2_fma(isa, f)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = isa;
        f()
    }
}

/// The passes of `max_ent::eval_log_z` in AVX2 + FMA (`avx2::log_z_passes`): returns the
/// exponents' maximum, writes the weights into `q` and the partial sums into `z_l`, `r_l`, `j_l`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn avx2_log_z_passes<const D: usize>(
    avx: Avx2Fma,
    d: &[f64],
    w: &[f64],
    mu: &Vector<D>,
    q: &mut [f64],
    z_l: &mut [f64; LANES],
    r_l: &mut [[f64; LANES]; D],
    j_l: &mut [[[f64; LANES]; D]; D],
) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        avx2::log_z_passes(avx, d, w, mu, q, z_l, r_l, j_l)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (avx, d, w, mu, q, z_l, r_l, j_l);
        unreachable!("an Avx2Fma token exists only on x86_64")
    }
}

/// Per node: `sum m_p N_a` in lane 0 of `mf` and `sum m_p kappa grad N_a` in lanes 1..=D (one
/// AVX2 register: [`accumulate`]), `min h_p` over the MPs that see it (D <= 3).
#[derive(Clone, Copy, Debug)]
pub(crate) struct NodeSums {
    pub(crate) mf: [f64; 4],
    pub(crate) h: f64,
}

/// Adds one MP's slots to its block's row (the flux stage's sums, `step/diffusion.rs`
/// `FluxBlocks`).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn accumulate<const D: usize>(
    isa: Isa,
    row: &mut [NodeSums],
    nbrs: &[u32],
    n: &[f64],
    grad: &[Vector<D>],
    mass: f64,
    mass_kappa: f64,
    h: f64,
) {
    const {
        assert!(
            D <= 3,
            "NodeSums holds the mass and up to 3 flux components"
        )
    };
    #[cfg(target_arch = "x86_64")]
    if let Some(avx2) = isa.avx2() {
        avx2::accumulate(avx2, row, nbrs, n, grad, mass, mass_kappa, h);
        return;
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = isa;
    accumulate_scalar(row, nbrs, n, grad, mass, mass_kappa, h);
}

/// [`accumulate`] without AVX2 (the same values).
pub(crate) fn accumulate_scalar<const D: usize>(
    row: &mut [NodeSums],
    nbrs: &[u32],
    n: &[f64],
    grad: &[Vector<D>],
    mass: f64,
    mass_kappa: f64,
    h: f64,
) {
    for ((&a, &na), ga) in nbrs.iter().zip(n).zip(grad) {
        let e = &mut row[a as usize];
        e.mf[0] += mass * na;
        for c in 0..D {
            e.mf[1 + c] += ga[c] * mass_kappa;
        }
        e.h = e.h.min(h);
    }
}

/// The nodal displacements of one update pass, padded to 4 lanes for the AVX2 sums
/// ([`gathered_gradient`]) where the CPU has AVX2 and D fits a register.
pub(crate) struct Displacements<'a, const D: usize> {
    dx: &'a [Vector<D>],
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    padded: Option<(Avx2, Vec<[f64; 4]>)>,
}

impl<'a, const D: usize> Displacements<'a, D> {
    /// `dx`, padded where `isa` has AVX2.
    pub(crate) fn new(isa: Isa, dx: &'a [Vector<D>]) -> Self {
        let padded = isa.avx2().filter(|_| D <= 4).map(|avx2| {
            (
                avx2,
                dx.iter()
                    .map(|d| std::array::from_fn(|c| if c < D { d[c] } else { 0.0 }))
                    .collect(),
            )
        });
        Self { dx, padded }
    }
}

/// `sum_a N_a dx_a` and `sum_a dx_a grad N_a^T` over an MP's slots (`nodes`, `n`, `grad` its
/// slot arrays): AVX2 where `dx` was padded for it and `xi` is None, else
/// [`gathered_gradient_scalar`] (the same bits).
#[inline(always)]
pub(crate) fn gathered_gradient<const D: usize>(
    nodes: &[u32],
    n: &[f64],
    grad: &[Vector<D>],
    xi: Option<&[Vector<D>]>,
    dx: &Displacements<'_, D>,
) -> (Vector<D>, Matrix<D>) {
    match (xi, &dx.padded) {
        #[cfg(target_arch = "x86_64")]
        (None, Some((avx2, dx4))) => avx2::gathered_gradient(*avx2, nodes, n, grad, dx4),
        _ => gathered_gradient_scalar(nodes, n, grad, xi, dx.dx),
    }
}

/// `sum_a N_a dx_a` and `sum_a dx_a grad N_a^T` over an MP's slots (`nodes`, `n`, `grad` its
/// slot arrays), with the consistent gradient `grad N_a + N_a xi_a` where `xi` is given
/// (`step/diffusion.rs` `consistent_correction`): the update pass without AVX2 (or with `xi`).
pub(crate) fn gathered_gradient_scalar<const D: usize>(
    nodes: &[u32],
    n: &[f64],
    grad: &[Vector<D>],
    xi: Option<&[Vector<D>]>,
    dx: &[Vector<D>],
) -> (Vector<D>, Matrix<D>) {
    let mut disp = Vector::<D>::zeros();
    let mut g = Matrix::<D>::zeros();
    for ((&a, &na), ga) in nodes.iter().zip(n).zip(grad) {
        let a = a as usize;
        let d = dx[a];
        disp += d * na;
        match xi {
            Some(xi) => g += d * (ga + xi[a] * na).transpose(),
            None => g += d * ga.transpose(),
        }
    }
    (disp, g)
}

#[cfg(test)]
mod tests;
