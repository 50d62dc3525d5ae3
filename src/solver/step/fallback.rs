//! The failed-solve fallback: more neighbours, a wider support, then the centroid
//! extrapolation (see [`fallback`]), with its cap [`MAX_FALLBACK_NEIGHBORS`].

use std::sync::atomic::Ordering;

use rayon::prelude::*;

use crate::solver::Solver;
use crate::solver::error::SolverError;
use crate::solver::max_ent::{self, Outcome, Scratch};
use crate::solver::neighbors::{self, NodeTree};
use crate::solver::types::Vector;

use super::interrupt::interruption;
use super::shape::{ShapeStage, per_mp_slices};
use super::spacing::{Spacing, median};

/// Largest neighbourhood the fallback gives one MP \[nodes\]: the nearest this many nodes of
/// the widened cutoff ball. At 2^4 times the support spacing that ball holds 16^D times the nodes
/// of a normal neighbourhood, up to the whole mesh of a 1e5-MP scene (19,238 nodes), where one
/// Newton solve costs up to 50 iterations x 40 line-search evaluations over every node, and the
/// widened list stays in the adjacency until the next rebuild. The cap bounds that work per
/// failed MP. Any node set whose hull holds the MP gives valid max-ent shape functions
/// (non-negative, a partition of unity, linearly reproducing): the cap only cuts the far tail of
/// the widened weights. The scene meshes have at most 724 nodes, so their runs never meet it.
pub(in crate::solver) const MAX_FALLBACK_NEIGHBORS: usize = 1024;

/// Shape functions for the MPs whose Newton solve failed (docs/numerics.md#shape-functions: a cutoff does not put an MP inside its nodes' hull):
/// (1) grow the neighbourhood (radius x2, x4) at the same locality and retry; this fixed every
/// case met in runs before nodes clustered;
/// (2) widen the support: spacing `h' = 2^g h_p` (g = 1..4), so locality `beta / 4^g`, with the
/// neighbourhood of the widened cutoff. Why this always ends the failure for an MP inside its
/// material: `log Z` is strictly convex and bounded below whenever `x` is strictly inside the
/// hull of the neighbours (Arroyo & Ortiz 2006), and its Hessian at the start is the weighted
/// covariance of the neighbours about `x`. A too-local `beta` (a cluster of nodes nearer than
/// the rest: neighbors.rs module doc) makes that covariance that of one point, ill-conditioned
/// to 1e-10 and beyond, although `x` is inside the hull of the whole neighbourhood; dividing
/// `beta` by 4^g raises the weights of the other nodes from `exp(-gamma r^2)` to
/// `exp(-gamma r^2 / 4^g)` (r = 3.6 spacings: 1e-10 -> 3e-3 at g = 1) and the covariance becomes
/// well conditioned. The widened shape functions are still non-negative, a partition of unity and
/// linearly reproducing, so the incremental update of the MP stays consistent; they are only
/// smoother, over the few MPs that need them, for the steps that need them;
/// (3) only then evaluate at `x* = c + s (x - c)`, with c the centroid of the neighbours and the
/// largest s in [0, 1] for which Newton converges (bisection; at the MP's spacing, or where the
/// centroid itself fails there, at the first widened spacing of (2) where it converges), and use those shape functions in
/// the incremental update: an affine extrapolation of the step map that keeps consistency (an MP
/// genuinely outside its nodes' hull); where the centroid fails at every one of those spacings
/// (the list degenerate: all its nodes on one wall, coplanar, the MP off that plane: a
/// hollow-cylinder node run met an MP 0.7 mm under the top wall whose 16 nearest nodes all lay
/// on it, the nearest interior node 0.14 m away), the same bisection over wider and wider
/// neighbourhoods (radius doubling from 32 h_p to the whole node cloud), the first whose
/// centroid converges (test `a_coplanar_cluster_on_the_hull_gets_a_wider_neighbourhood`).
pub(super) fn fallback<const D: usize>(
    s: &mut Solver<D>,
    nodes: &[Vector<D>],
    points: &[Vector<D>],
    spacing: &Spacing<D>,
    shape: ShapeStage<D>,
    failed: &[usize],
) -> Result<ShapeStage<D>, SolverError> {
    let tree = NodeTree::new(nodes);
    let factor = neighbors::cutoff_factor(s.settings.gamma, s.settings.neighbor_tolerance);
    let gamma = s.settings.gamma;
    let newton = s.settings.newton;
    let isa = s.isa;
    // (1) and (2), one task per failed MP: the list, the spacing and the converged shape
    // functions when a larger neighbourhood or a wider support converges.
    let fixes: Vec<Option<Fix<D>>> = {
        let adjacency = &s.work.adjacency;
        let interrupt = &*s.interrupt;
        let h_mp = &shape.h;
        failed
            .par_iter()
            .map_init(
                || Scratch::<D>::with_isa(isa),
                |scratch, &p| {
                    if interrupt.load(Ordering::Relaxed) {
                        return None;
                    }
                    let x = &points[p];
                    let h = h_mp[p];
                    let current = adjacency.of(p).len();
                    // (1) more neighbours at the same h, then (2) a wider support with its neighbours.
                    // Last, the spacing of the neighbourhood itself (its median distance from the
                    // MP), for a support that a cluster of nodes made thousands of times too local
                    // (annulus_2d at kappa 0.05, t = 13 s: h_p = 1e-4 m from four nodes within 1e-4
                    // of the MP, the other 73 at 0.15-0.4 m).
                    let spread =
                        median_distance(x, nodes, adjacency.of(p)).filter(|&r| r > 16.0 * h);
                    let tries = (1..=2)
                        .map(|g| (h, h * factor * f64::from(1u32 << g)))
                        .chain((1..=4).map(|g| {
                            let hw = h * f64::from(1u32 << g);
                            (hw, hw * factor)
                        }))
                        .chain(spread.map(|hw| (hw, hw * factor)));
                    for (hw, radius) in tries {
                        let list = tree.within_capped(x, radius, MAX_FALLBACK_NEIGHBORS);
                        if hw == h && list.len() <= current {
                            continue;
                        }
                        let mut n = vec![0.0; list.len()];
                        let mut grad = vec![Vector::<D>::zeros(); list.len()];
                        let mut mu = Vector::<D>::zeros();
                        let outcome = max_ent::evaluate(
                            x, nodes, &list, hw, gamma, &newton, &mut mu, &mut n, &mut grad,
                            scratch,
                        );
                        if outcome.converged {
                            return Some(Fix {
                                list,
                                h: hw,
                                n,
                                grad,
                                mu,
                                outcome,
                            });
                        }
                    }
                    None
                },
            )
            .collect()
    };
    interruption(s)?;
    let mut still_failed = Vec::new();
    let mut fixed: Vec<Option<Fix<D>>> = Vec::new();
    for (&p, fix) in failed.iter().zip(fixes) {
        match fix {
            Some(f) => {
                if fixed.is_empty() {
                    fixed.resize_with(points.len(), || None);
                }
                fixed[p] = Some(f);
                s.report.neighborhood_growths += 1;
            }
            None => still_failed.push(p),
        }
    }
    let mut shape = apply_fixes(s, nodes.len(), shape, fixed);
    interruption(s)?;
    // (3) The centroid bisection, one task per MP still failing; where even the centroid of its
    // list fails (the list degenerate: nodes on a wall, coplanar, were all an MP saw), the
    // centroid of wider and wider neighbourhoods, until one holds nodes off that plane (a
    // replaced list, as in (1)).
    still_failed.retain(|&p| !shape.outcomes[p].converged);
    if still_failed.is_empty() {
        return Ok(shape);
    }
    // The node cloud's extent: the widening below stops once its neighbourhood is all of it.
    let extent = {
        let lo = nodes
            .iter()
            .fold(Vector::<D>::repeat(f64::INFINITY), |m, x| m.inf(x));
        let hi = nodes
            .iter()
            .fold(Vector::<D>::repeat(f64::NEG_INFINITY), |m, x| m.sup(x));
        (hi - lo).norm()
    };
    let typical = median(
        spacing
            .get()
            .iter()
            .copied()
            .filter(|h| h.is_finite() && *h > 0.0),
    );
    let centred: Vec<Option<Centred<D>>> = {
        let adjacency = &s.work.adjacency;
        let h_mp = &shape.h;
        still_failed
            .par_iter()
            .map_init(
                || Scratch::<D>::with_isa(isa),
                |scratch, &p| {
                    let x = &points[p];
                    let own = adjacency.of(p);
                    if let Some(found) =
                        centroid_shape(x, nodes, own, h_mp[p], gamma, &newton, scratch)
                    {
                        return Some(Centred::Own(found));
                    }
                    // Wider and wider, from past the supports (2) tried to the whole cloud: the
                    // first neighbourhood whose centroid converges (an MP under a wall's layer of
                    // nodes needs the interior nodes below it, which can be many spacings away).
                    let mut hw = if h_mp[p] > 0.0 && h_mp[p].is_finite() {
                        32.0 * h_mp[p]
                    } else {
                        typical
                    };
                    let mut seen = own.len();
                    for _ in 0..64 {
                        if !(hw > 0.0 && hw.is_finite()) {
                            break;
                        }
                        let list = tree.within_capped(x, hw * factor, MAX_FALLBACK_NEIGHBORS);
                        let whole = list.len() >= nodes.len().min(MAX_FALLBACK_NEIGHBORS)
                            || hw * factor > 2.0 * extent;
                        if list.len() > seen {
                            seen = list.len();
                            if let Some(((n, grad, mu), h)) =
                                centroid_shape(x, nodes, &list, hw, gamma, &newton, scratch)
                            {
                                return Some(Centred::Widened(Fix {
                                    list,
                                    h,
                                    n,
                                    grad,
                                    mu,
                                    // Set from the failed solve's below.
                                    outcome: Outcome {
                                        iterations: 0,
                                        converged: true,
                                        residual: 0.0,
                                    },
                                }));
                            }
                        }
                        if whole {
                            break;
                        }
                        hw *= 2.0;
                    }
                    None
                },
            )
            .collect()
    };
    let mut widened: Vec<Option<Fix<D>>> = Vec::new();
    for (&p, found) in still_failed.iter().zip(centred) {
        match found {
            Some(Centred::Own(((n, gr, mu), h))) => {
                let off = s.work.adjacency.offsets[p];
                let k = n.len();
                shape.n[off..off + k].copy_from_slice(&n);
                shape.grad[off..off + k].copy_from_slice(&gr);
                shape.mu[p] = mu;
                shape.h[p] = h;
                shape.outcomes[p].converged = true;
            }
            Some(Centred::Widened(mut f)) => {
                f.outcome = Outcome {
                    converged: true,
                    ..shape.outcomes[p]
                };
                if widened.is_empty() {
                    widened.resize_with(points.len(), || None);
                }
                widened[p] = Some(f);
                s.report.neighborhood_growths += 1;
            }
            None => {
                return Err(SolverError::StepFailed {
                    step: s.report.step,
                    time: s.time,
                    attempts: 1,
                    dt: 0.0,
                    reason: format!(
                        "shape functions of material point {p} failed even at the centroid of \
                         its {} neighbours and of every wider neighbourhood (degenerate \
                         neighbourhood; residual {:e} after {} iterations)",
                        s.work.adjacency.of(p).len(),
                        shape.outcomes[p].residual,
                        shape.outcomes[p].iterations
                    ),
                });
            }
        }
        s.report.newton_fallbacks += 1;
    }
    Ok(apply_fixes(s, nodes.len(), shape, widened))
}

/// What the centroid bisection of (3) in [`fallback`] found for an MP: shape functions on its
/// own list, or on a wider one.
pub(super) enum Centred<const D: usize> {
    Own((PointShape<D>, f64)),
    Widened(Fix<D>),
}

/// The adjacency with the fixed MPs' lists replaced and the shape functions moved into its
/// slots: those of the fixed MPs from their fix, every other MP's as they were (nothing is
/// evaluated again). `fixed` is empty or holds one entry per MP.
pub(super) fn apply_fixes<const D: usize>(
    s: &mut Solver<D>,
    node_count: usize,
    shape: ShapeStage<D>,
    fixed: Vec<Option<Fix<D>>>,
) -> ShapeStage<D> {
    if fixed.is_empty() {
        return shape;
    }
    let old = &s.work.adjacency;
    let lists: Vec<(usize, Vec<u32>)> = fixed
        .iter()
        .enumerate()
        .filter_map(|(q, f)| f.as_ref().map(|f| (q, f.list.clone())))
        .collect();
    let adjacency = old.with_replaced(&lists, node_count);
    let total = adjacency.nodes.len();
    // Into reused arrays (every slot is written below), MP by MP in parallel: a copy of all
    // the shape functions (5.9 MB a hollow-cylinder step), which the node pays about once a
    // step on that scene, from cold caches (3.5 % of its solver threads' time, serial before).
    let mut n = std::mem::take(&mut s.work.relayout_n);
    let mut grad = std::mem::take(&mut s.work.relayout_grad);
    n.resize(total, 0.0);
    n.truncate(total);
    grad.resize(total, Vector::<D>::zeros());
    grad.truncate(total);
    {
        let (old_n, old_grad) = (&shape.n, &shape.grad);
        per_mp_slices(&adjacency.offsets, &mut n, &mut grad)
            .into_par_iter()
            .zip(&fixed)
            .enumerate()
            .for_each(|(q, ((dn, dg), fix))| match fix {
                Some(f) => {
                    dn.copy_from_slice(&f.n);
                    dg.copy_from_slice(&f.grad);
                }
                None => {
                    let r = old.offsets[q]..old.offsets[q + 1];
                    dn.copy_from_slice(&old_n[r.clone()]);
                    dg.copy_from_slice(&old_grad[r]);
                }
            });
    }
    let mut shape = shape;
    for (q, f) in fixed.into_iter().enumerate() {
        if let Some(f) = f {
            shape.h[q] = f.h;
            shape.mu[q] = f.mu;
            shape.outcomes[q] = f.outcome;
        }
    }
    s.work.relayout_n = std::mem::replace(&mut shape.n, n);
    s.work.relayout_grad = std::mem::replace(&mut shape.grad, grad);
    s.work.adjacency = adjacency;
    shape
}

/// A failed MP's shape functions from a larger neighbourhood or a wider support.
pub(super) struct Fix<const D: usize> {
    pub(super) list: Vec<u32>,
    /// The support spacing they were solved at \[m\].
    pub(super) h: f64,
    pub(super) n: Vec<f64>,
    pub(super) grad: Vec<Vector<D>>,
    pub(super) mu: Vector<D>,
    pub(super) outcome: Outcome,
}

/// One MP's shape functions, their gradients and its Lagrange multiplier.
pub(super) type PointShape<const D: usize> = (Vec<f64>, Vec<Vector<D>>, Vector<D>);

/// Fallback (3) for one MP: the shape functions at `x* = c + s (x - c)`, c the centroid of the
/// neighbours `nbrs`, for the largest s in [0, 1] at which Newton converges (bisection); None if
/// not even the centroid converges (a degenerate neighbourhood).
pub(super) fn centroid_shape<const D: usize>(
    x: &Vector<D>,
    nodes: &[Vector<D>],
    nbrs: &[u32],
    h: f64,
    gamma: f64,
    newton: &max_ent::NewtonSettings,
    scratch: &mut Scratch<D>,
) -> Option<(PointShape<D>, f64)> {
    let c = nbrs
        .iter()
        .fold(Vector::<D>::zeros(), |acc, &a| acc + nodes[a as usize])
        / nbrs.len().max(1) as f64;
    let k = nbrs.len();
    // At the MP's spacing first; where even the centroid fails there (a cluster of nodes makes
    // the support too local for the rest: see `fallback`), at the widened spacings of (2).
    let spread = median_distance(&c, nodes, nbrs).filter(|&r| r > 16.0 * h);
    for hw in (0..=4).map(|g| h * f64::from(1u32 << g)).chain(spread) {
        let mut best = None;
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        // s = 0 (the centroid) must work for a non-degenerate neighbourhood.
        for it in 0..32 {
            let sv = if it == 0 { 0.0 } else { 0.5 * (lo + hi) };
            let xs = c + (x - c) * sv;
            let mut n = vec![0.0; k];
            let mut gr = vec![Vector::<D>::zeros(); k];
            let mut mu = Vector::<D>::zeros();
            let out = max_ent::evaluate(
                &xs, nodes, nbrs, hw, gamma, newton, &mut mu, &mut n, &mut gr, scratch,
            );
            if out.converged {
                best = Some((n, gr, mu));
                lo = sv;
            } else if it == 0 {
                break;
            } else {
                hi = sv;
            }
        }
        if let Some(b) = best {
            return Some((b, hw));
        }
    }
    None
}

/// The median distance \[m\] from `x` to the nodes `nbrs` (None for an empty list).
pub(super) fn median_distance<const D: usize>(
    x: &Vector<D>,
    nodes: &[Vector<D>],
    nbrs: &[u32],
) -> Option<f64> {
    let mut r: Vec<f64> = nbrs
        .iter()
        .map(|&a| (nodes[a as usize] - x).norm())
        .collect();
    if r.is_empty() {
        return None;
    }
    let mid = r.len() / 2;
    let (_, m, _) = r.select_nth_unstable_by(mid, f64::total_cmp);
    Some(*m)
}
