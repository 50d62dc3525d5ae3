//! Stage 2, the shape functions: max-ent at every MP (`max_ent.rs`) from the warm starts, with
//! `BetaSchedule::Diffusion`'s width plan; each MP's slots added to its flux block's row right
//! after its solve (`diffusion.rs`, [`FluxBlocks`](super::diffusion::FluxBlocks)).

use rayon::prelude::*;

use crate::solver::max_ent::{self, Outcome, Scratch};
use crate::solver::neighbors::{self, Adjacency};
use crate::solver::simd::{self, NodeSums};
use crate::solver::types::Vector;
use crate::solver::{BetaSchedule, Solver};

use super::blocks::FluxBlocks;
use super::spacing::Spacing;

/// Max-ent evaluation of every MP into per-slot arrays.
pub(super) struct ShapeStage<const D: usize> {
    pub(super) n: Vec<f64>,
    pub(super) grad: Vec<Vector<D>>,
    pub(super) mu: Vec<Vector<D>>,
    pub(super) h: Vec<f64>,
    /// Each MP's locality `gamma_p = beta_p h_p^2` under `BetaSchedule::Diffusion` (empty when
    /// fixed: every MP has `settings.gamma`).
    pub(super) gamma_p: Vec<f64>,
    pub(super) outcomes: Vec<Outcome>,
    /// The flux stage's per-block partial sums ([`FluxBlocks`]), accumulated MP by MP right
    /// after each MP's solve while its shape functions are in cache.
    pub(super) partials: Vec<NodeSums>,
}

/// The width schedule of one step (`BetaSchedule::Diffusion`): the unclipped `beta` of the
/// step's planned midpoint and the clip range.
#[derive(Clone, Copy)]
pub(super) struct BetaPlan {
    /// `1 / (2 c^2 (K + kappa dt_plan / 2))` \[1/m^2\].
    pub(super) beta: f64,
    pub(super) gamma_max: f64,
    /// `max(0.25 K / kappa, dt_0)` while some MP is sharper than `gamma` (else infinite) \[s\].
    pub(super) dt_cap: f64,
}

/// The schedule's plan for the coming step, or None for `BetaSchedule::Fixed`. The midpoint is
/// that of the planned step `min(remaining, dt_cap)`; a step that the other limits cut shorter
/// uses a width a little wider than its own midpoint's (never outside the clip range).
pub(super) fn beta_plan<const D: usize>(
    s: &Solver<D>,
    remaining: f64,
    spacing: &Spacing<D>,
) -> Option<BetaPlan> {
    let BetaSchedule::Diffusion {
        width,
        gamma_max,
        first_dt,
    } = s.settings.beta_schedule
    else {
        return None;
    };
    let kappa = s.kappa;
    let k = s.work.diffused;
    let h0 = spacing
        .get()
        .iter()
        .copied()
        .filter(|h| h.is_finite() && *h > 0.0)
        .fold(f64::INFINITY, f64::min);
    let dt0 = if h0.is_finite() {
        first_dt * h0 * h0 / kappa
    } else {
        f64::INFINITY
    };
    let dt_cap = if s.work.beta_settled {
        f64::INFINITY
    } else {
        (0.25 * k / kappa).max(dt0)
    };
    let dt_plan = remaining.min(dt_cap);
    let beta = 1.0 / (2.0 * width * width * (k + 0.5 * kappa * dt_plan));
    Some(BetaPlan {
        beta,
        gamma_max,
        dt_cap,
    })
}

#[allow(clippy::too_many_arguments)]
pub(super) fn shape_stage<const D: usize>(
    s: &Solver<D>,
    adj: &Adjacency,
    nodes: &[Vector<D>],
    points: &[Vector<D>],
    mu0: &[Vector<D>],
    mu_prev: &[Vector<D>],
    h0: Option<&[f64]>,
    spare: (Vec<f64>, Vec<Vector<D>>),
    partials: Vec<NodeSums>,
    plan: Option<BetaPlan>,
) -> ShapeStage<D> {
    let k = s.settings.spacing_neighbor.unwrap_or(D + 1);
    let total = adj.nodes.len();
    // The last step's arrays, reused: no fresh pages (and page faults) for them every step,
    // and no serial pass zeroing them: every MP's task below writes all of its slots (the shape
    // functions, or zeros where the solve failed, as a zeroed array would hold).
    let (mut n, mut grad) = spare;
    n.resize(total, 0.0);
    n.truncate(total);
    grad.resize(total, Vector::<D>::zeros());
    grad.truncate(total);
    let slices = per_mp_slices(&adj.offsets, &mut n, &mut grad);
    let gamma = s.settings.gamma;
    let newton = s.settings.newton;
    let solve = |scratch: &mut Scratch<D>, p: usize, n_out: &mut [f64], g_out: &mut [Vector<D>]| {
        let nbrs = adj.of(p);
        let x = &points[p];
        // The MP's differences to its nodes, gathered once for the spacing and for
        // every solve below.
        scratch.load(x, nodes, nbrs);
        // The spacing of a step ago as the hint (speed only; the result is the same).
        let hint = h0.map_or(f64::NAN, |h0| h0[p]);
        let h = neighbors::kth_distance_of(nodes, nbrs, scratch.squared_distances(), k, hint);
        // BetaSchedule::Diffusion: beta_p = clip(beta, gamma / h^2, gamma_max / h^2).
        let gamma = match plan {
            Some(b) => (b.beta * h * h).clamp(gamma, b.gamma_max),
            None => gamma,
        };
        // mu = lambda h: the warm start's lambda at the new spacing.
        let scale = match h0.map(|h0| h0[p]) {
            Some(h_old) if h_old > 0.0 && h > 0.0 && h.is_finite() && h_old.is_finite() => {
                h / h_old
            }
            _ => 1.0,
        };
        // The warm start extrapolated linearly from the last two steps' multipliers
        // (both in this frame and spacing): the multiplier drifts smoothly with the
        // nodes' motion relative to the MP, and the extrapolation starts Newton nearer
        // to the solution than the last one alone (bucket to t = 3: 2.98 -> 2.32 Newton
        // iterations per solve). Where it does not converge, the last multiplier, then the
        // cold start.
        let last = mu0[p] * scale;
        let first = if mu_prev[p] == Vector::<D>::zeros() {
            last
        } else {
            (mu0[p] * 2.0 - mu_prev[p]) * scale
        };
        // A warm start from a far-off multiplier (that of a widened support, or of an MP
        // that was outside its nodes' hull) can leave Newton where the weights sit on one
        // node; the cold start is the one the solve is sure of.
        let cold = (mu0[p] != Vector::<D>::zeros()).then(Vector::<D>::zeros);
        let mut mu = first;
        let mut out = max_ent::evaluate_loaded(h, gamma, &newton, &mut mu, n_out, g_out, scratch);
        for start in [(first != last).then_some(last), cold]
            .into_iter()
            .flatten()
        {
            if out.converged {
                break;
            }
            let iterations = out.iterations;
            mu = start;
            out = max_ent::evaluate_loaded(h, gamma, &newton, &mut mu, n_out, g_out, scratch);
            out.iterations += iterations;
        }
        if !out.converged {
            // A failed solve writes no outputs; its slots read as zeros.
            n_out.fill(0.0);
            g_out.fill(Vector::<D>::zeros());
        }
        (mu, h, gamma, out)
    };
    // One task per flux block (`FluxBlocks`): its MPs solved in order, each added to the
    // block's row right after its solve, while its shape functions are in cache (before, a
    // separate pass read them all back: 5.9 MB a hollow-cylinder step).
    let blocks = FluxBlocks::new(points.len());
    let node_count = nodes.len().max(1);
    let mut partials = partials;
    partials.resize(blocks.count * node_count, FluxBlocks::empty());
    partials.truncate(blocks.count * node_count);
    let mut per_block: Vec<Vec<(&mut [f64], &mut [Vector<D>])>> = Vec::with_capacity(blocks.count);
    {
        let mut it = slices.into_iter();
        for b in 0..blocks.count {
            per_block.push(
                it.by_ref()
                    .take(blocks.range(b, points.len()).len())
                    .collect(),
            );
        }
    }
    let (masses, kappa, isa) = (&s.masses, s.kappa, s.isa);
    let results: Vec<Vec<(Vector<D>, f64, f64, Outcome)>> = per_block
        .into_par_iter()
        .zip(partials.par_chunks_mut(node_count))
        .enumerate()
        .map(|(b, (mps, row))| {
            let mut scratch = Scratch::<D>::with_isa(isa);
            row.fill(FluxBlocks::empty());
            blocks
                .range(b, points.len())
                .zip(mps)
                .map(|(p, (n_out, g_out))| {
                    let r = solve(&mut scratch, p, n_out, g_out);
                    let mp = masses[p];
                    simd::accumulate(isa, row, adj.of(p), n_out, g_out, mp, mp * kappa, r.1);
                    r
                })
                .collect()
        })
        .collect();
    let results = results.into_iter().flatten();
    let mut mu = Vec::with_capacity(points.len());
    let mut h = Vec::with_capacity(points.len());
    let mut gamma_p = Vec::with_capacity(if plan.is_some() { points.len() } else { 0 });
    let mut outcomes = Vec::with_capacity(points.len());
    for (m, hh, g, o) in results {
        mu.push(m);
        h.push(hh);
        if plan.is_some() {
            gamma_p.push(g);
        }
        outcomes.push(o);
    }
    ShapeStage {
        n,
        grad,
        mu,
        h,
        gamma_p,
        outcomes,
        partials,
    }
}

/// The per-MP disjoint slices of the per-slot arrays `n` and `grad` (`offsets` as in
/// [`Adjacency::offsets`]; the arrays hold exactly its slots).
pub(super) fn per_mp_slices<'a, const D: usize>(
    offsets: &[usize],
    n: &'a mut [f64],
    grad: &'a mut [Vector<D>],
) -> Vec<(&'a mut [f64], &'a mut [Vector<D>])> {
    let mut slices = Vec::with_capacity(offsets.len().saturating_sub(1));
    let (mut rn, mut rg) = (n, grad);
    for w in offsets.windows(2) {
        let (a, b) = rn.split_at_mut(w[1] - w[0]);
        let (c, d) = rg.split_at_mut(w[1] - w[0]);
        slices.push((a, c));
        rn = b;
        rg = d;
    }
    slices
}
