//! One step of the scheme: Algorithm 1 of the seed paper with the lumped mass of eq. 45.
//!
//! ```text
//!  1  advect nodes and MPs by the exact flow map chi_{t -> t+dt} (eqs. 12-14)   [if a field]
//!  2  N_a(x_p), grad N_a(x_p): max-ent shape functions at the advected MPs       [max_ent.rs]
//!  3  M_a = sum_p m_p N_a(x_p) (eq. 45),  f_a = kappa sum_p m_p grad N_a(x_p) (eq. 42)
//!  4  v_a = f_a / M_a (eq. 44, lumped; or with a floor on M_a, see Scheme)
//!  5  dt = min(c h_min^2 / kappa (eq. 46), displacement limit, Courant limit, time left)
//!  6  x_a <- P(x_a + dt v_a), P the projection onto the container (Neumann condition, Sec. 3)
//!  7  incremental MP update with dx_a = (new - old) x_a (docs/numerics.md#the-update: the
//!     literal eq. 31 leaks the Newton residual into every step):
//!        x_p += sum_a N_a(x_p) dx_a
//!        F_p  = I + sum_a dx_a (x) grad N_a(x_p),   v_p *= det F_p          (Algorithm 1, 5-6)
//!  8  any det F_p <= 0 or non-finite value: reject, halve dt, redo from 1
//! ```
//!
//! For a rigid field (and without one) stages 2-5 do not depend on dt: max-ent values are
//! invariant under a rigid motion and gradients turn with it, so they are computed once, before
//! stage 1, at the state the step starts from ([`Diffusion`]), and a shorter or rejected dt
//! redoes only stages 1 and 6-8. A non-rigid field runs them at the advected state of each dt.
//!
//! Everything is computed into fresh arrays and committed only when the step is accepted, so a
//! rejected or failed step leaves the state as it was.
//!
//! Parallel loops write each output from exactly one task (MPs in stage 2 and 7, nodes in 3-6);
//! the sums of stage 3 run over each node's slots in ascending slot order (written into node
//! order by the MPs' tasks first). Reductions are sequential or order-independent (min/max).
//! Results are bitwise independent of the thread count.

use std::sync::atomic::Ordering;
use std::time::Instant;

use rayon::prelude::*;

use super::error::SolverError;
use super::max_ent::{self, Outcome, Scratch};
use super::neighbors::{self, Adjacency, NodeTree};
use super::par;
use super::simd::{self, NodeSums};
use super::types::{Matrix, Vector, det};
use super::{BetaSchedule, DtLimit, Integration, Scheme, Solver, VolumeUpdate};

/// Nodes whose lumped mass is below this fraction of the mean nodal mass `M / N` do not count as
/// carrying mass for the time-step limits: they are the massless runaway nodes of the front
/// (docs/numerics.md#the-front), which no MP sees, and whose spacing says nothing about the material.
const CARRYING_FRACTION: f64 = 1e-3;

/// A node counts as on the wall within this fraction of the container's bounding radius
/// (stage 6 puts nodes on it to round-off).
const WALL_CONTACT: f64 = 1e-9;

/// Fraction of `rebuild_tolerance` past which an MP's list is rebuilt together with one that
/// passed the tolerance (`rebuild_distorted`).
const REBUILD_ALONG: f64 = 0.5;

/// Attempts per step before giving up (each halves dt: 2^-40 of the first try).
const MAX_ATTEMPTS: u32 = 40;

/// Largest neighbourhood the fallback gives one MP \[nodes\]: the nearest this many nodes of
/// the widened cutoff ball. At 2^4 times the support spacing that ball holds 16^D times the nodes
/// of a normal neighbourhood, up to the whole mesh of a 1e5-MP scene (19,238 nodes), where one
/// Newton solve costs up to 50 iterations x 40 line-search evaluations over every node, and the
/// widened list stays in the adjacency until the next rebuild. The cap bounds that work per
/// failed MP. Any node set whose hull holds the MP gives valid max-ent shape functions
/// (non-negative, a partition of unity, linearly reproducing): the cap only cuts the far tail of
/// the widened weights. The scene meshes have at most 724 nodes, so their runs never meet it.
pub(super) const MAX_FALLBACK_NEIGHBORS: usize = 1024;

/// Blocks of consecutive MPs whose per-node partial sums the flux stage adds in block order
/// (`diffusion`): a constant, so that the sums do not depend on the thread count; 16 keeps both
/// cores busy and the partials small (16 rows of one entry per node).
const FLUX_BLOCKS: usize = 16;

/// Caches of the diffusive stage, rebuilt as needed.
#[derive(Default)]
pub(super) struct Work<const D: usize> {
    adjacency: Adjacency,
    valid: bool,
    shape_n: Vec<f64>,
    shape_grad: Vec<Vector<D>>,
    /// The arrays of the step before, reused by the next shape stage.
    spare_n: Vec<f64>,
    spare_grad: Vec<Vector<D>>,
    /// The flux stage's per-block, per-node partial sums (`FLUX_BLOCKS` rows), reused.
    flux_partials: Vec<NodeSums>,
    /// The arrays a relayout of the shape functions (`apply_fixes`) writes into, reused.
    relayout_n: Vec<f64>,
    relayout_grad: Vec<Vector<D>>,
    pub(super) nodal_mass: Vec<f64>,
    pub(super) flux: Vec<Vector<D>>,
    /// Support spacing h_p of each MP at the last accepted step, to rescale the warm start.
    h: Option<Vec<f64>>,
    /// Nearest-node distance of each node where a step last computed it (`node_spacing`'s
    /// hint; speed only).
    node_spacing: Vec<f64>,
    /// Whether the report carries `h_min` (`Solver::set_report_node_spacing`): the node
    /// spacings are computed only where a step reads them.
    pub(super) report_spacing: bool,
    /// Estimates from the last accepted step, for the next step's first dt.
    dt_diffusive: Option<f64>,
    dt_displacement: Option<f64>,
    /// `K = int kappa dt` since the initial state \[m^2\] (`BetaSchedule::Diffusion`): half the
    /// variance of the heat kernel the material has been smoothed by. Kept by `invalidate`
    /// (a settings change does not make the state any less smooth).
    pub(super) diffused: f64,
    /// Whether every MP's width was back at `gamma / h_p^2` at the last step (the schedule's
    /// step limit is then off).
    beta_settled: bool,
}

impl<const D: usize> Work<D> {
    pub(super) fn invalidate(&mut self) {
        self.valid = false;
        self.h = None;
        self.dt_diffusive = None;
        self.dt_displacement = None;
    }

    pub(super) fn shape_functions(&self, p: usize) -> (&[u32], &[f64], &[Vector<D>]) {
        if !self.valid || p >= self.adjacency.point_count() || self.shape_n.is_empty() {
            return (&[], &[], &[]);
        }
        let r = self.adjacency.offsets[p]..self.adjacency.offsets[p + 1];
        (
            &self.adjacency.nodes[r.clone()],
            &self.shape_n[r.clone()],
            &self.shape_grad[r],
        )
    }
}

pub(super) fn step<const D: usize>(s: &mut Solver<D>, t_max: f64) -> Result<(), SolverError> {
    let remaining = t_max - s.time;
    if remaining <= 0.0 {
        return Ok(());
    }
    if s.kappa > 0.0 {
        diffusive_step(s, t_max)
    } else if !s.advection.is_none() {
        advective_step(s, t_max)
    } else if remaining.is_finite() {
        // Nothing moves: time passes.
        s.time = t_max;
        s.report.step += 1;
        s.report.dt = remaining;
        Ok(())
    } else {
        Err(SolverError::InvalidSetting {
            name: "kappa",
            value: 0.0,
            limit: "nothing to step without diffusion or advection: give an end time (advance)",
        })
    }
}

/// kappa = 0: the exact flow map alone, in one step to `t_max` (no shape functions at all).
fn advective_step<const D: usize>(s: &mut Solver<D>, t_max: f64) -> Result<(), SolverError> {
    let t0 = s.time;
    let dt = if t_max.is_finite() {
        t_max - t0
    } else {
        // An open-ended step: a Courant step on the mean spacing keeps snapshots meaningful.
        let tree = NodeTree::new(&s.nodes);
        let spacing = node_spacing(&tree, &s.nodes, None);
        let h = median(spacing.iter().copied().filter(|h| h.is_finite()));
        let speed = s.advection.max_speed(
            &s.container.center(),
            s.report.max_node_radius.max(s.report.max_point_radius),
            t0,
        );
        if speed > 0.0 && h > 0.0 {
            s.settings.courant * h / speed
        } else {
            return Err(SolverError::InvalidSetting {
                name: "advection",
                value: speed,
                limit: "field has no speed and kappa = 0: give an end time (advance)",
            });
        }
    };
    let t1 = t0 + dt;
    let started = Instant::now();
    let rigid = s.advection.is_rigid();
    let (nodes, _) = advect(&s.advection, &s.nodes, t0, t1, false);
    let (points, jac) = advect(&s.advection, &s.points, t0, t1, !rigid);
    check_finite(&nodes, &points).map_err(|reason| SolverError::StepFailed {
        step: s.report.step,
        time: t0,
        attempts: 1,
        dt,
        reason,
    })?;
    s.nodes = nodes;
    s.points = points;
    if let Some(j) = jac {
        // A non-rigid incompressible field: volumes follow det of the integrated Jacobian.
        for (v, (det, _)) in s.volumes.iter_mut().zip(j) {
            *v *= det;
        }
    }
    s.time = if t_max.is_finite() { t_max } else { t1 };
    let r = &mut s.report;
    r.step += 1;
    r.dt = dt;
    r.min_det_f = 1.0;
    r.dt_limit_diffusive = f64::INFINITY;
    r.dt_limit_displacement = f64::INFINITY;
    r.dt_limit_advective = f64::INFINITY;
    r.dt_limit_wall = f64::INFINITY;
    r.dt_limited_by = DtLimit::Interval;
    r.spill_ratio = 0.0;
    r.under_resolved = false;
    r.stage_seconds = super::StageTimes {
        advection: started.elapsed().as_secs_f64(),
        ..Default::default()
    };
    // walls.rs: rounding of the map can leave a wall point an ulp outside; put it back.
    super::walls::after_step(s, None);
    Ok(())
}

/// Advects `xs` by the flow map; with `jacobians`, also returns det of each point's Jacobian and
/// the Jacobian itself.
#[allow(clippy::type_complexity)]
fn advect<const D: usize>(
    field: &super::advection::Advection<D>,
    xs: &[Vector<D>],
    t0: f64,
    t1: f64,
    jacobians: bool,
) -> (Vec<Vector<D>>, Option<Vec<(f64, Matrix<D>)>>) {
    let mapped: Vec<(Vector<D>, Matrix<D>)> =
        xs.par_iter().map(|x| field.flow_map(x, t0, t1)).collect();
    let jac = jacobians.then(|| mapped.iter().map(|(_, j)| (det(j), *j)).collect());
    (mapped.into_iter().map(|(x, _)| x).collect(), jac)
}

fn check_finite<const D: usize>(nodes: &[Vector<D>], points: &[Vector<D>]) -> Result<(), String> {
    if let Some(i) = nodes.iter().position(|x| x.iter().any(|c| !c.is_finite())) {
        return Err(format!("node {i} has a non-finite position"));
    }
    if let Some(p) = points.iter().position(|x| x.iter().any(|c| !c.is_finite())) {
        return Err(format!("material point {p} has a non-finite position"));
    }
    Ok(())
}

/// Nearest distinct-node distance of every node \[m\] (infinite for an isolated node).
/// Coincident nodes (closer than 1e-12 of the spacing) are skipped (docs/numerics.md#meshes, coincident nodes):
/// eq. 46 on twins gives dt = 0.
fn node_spacing<const D: usize>(
    tree: &NodeTree<D>,
    nodes: &[Vector<D>],
    hint: Option<&[f64]>,
) -> Vec<f64> {
    let hint = hint.filter(|h| h.len() == nodes.len());
    (0..nodes.len())
        .into_par_iter()
        .map(|a| {
            let x = &nodes[a];
            // The node's spacing a step ago as a hint: when two nodes (itself and its nearest)
            // lie within SPACING_HINT_MARGIN of it, those are the two nearest, and the rule
            // below decides on them alone; otherwise the k-nearest search (speed only: the
            // same values either way).
            if let Some(h) = hint.map(|h| h[a]).filter(|h| h.is_finite() && *h > 0.0)
                && let Some((d0, d1)) = tree.two_nearest_within(x, SPACING_HINT_MARGIN * h)
            {
                let floor = 1e-24 * d1.max(f64::MIN_POSITIVE);
                if d0 > floor {
                    return d0.sqrt();
                }
                if d1 > floor {
                    return d1.sqrt();
                }
            }
            let mut n = 2;
            loop {
                let d2 = tree.nearest_sq(x, n.min(nodes.len()));
                let far = d2.last().copied().unwrap_or(0.0);
                if let Some(d) = d2.iter().find(|&&d| d > 1e-24 * far.max(f64::MIN_POSITIVE)) {
                    return d.sqrt();
                }
                if n >= nodes.len() {
                    return f64::INFINITY;
                }
                n *= 2;
            }
        })
        .collect()
}

/// [`node_spacing`]'s hint: the search ball's radius over the node's spacing a step ago.
const SPACING_HINT_MARGIN: f64 = 1.25;

fn median(it: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = it.collect();
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

/// Max-ent evaluation of every MP into per-slot arrays.
struct ShapeStage<const D: usize> {
    n: Vec<f64>,
    grad: Vec<Vector<D>>,
    mu: Vec<Vector<D>>,
    h: Vec<f64>,
    /// Each MP's locality `gamma_p = beta_p h_p^2` under `BetaSchedule::Diffusion` (empty when
    /// fixed: every MP has `settings.gamma`).
    gamma_p: Vec<f64>,
    outcomes: Vec<Outcome>,
    /// The flux stage's per-block partial sums ([`FluxBlocks`]), accumulated MP by MP right
    /// after each MP's solve while its shape functions are in cache.
    partials: Vec<NodeSums>,
}

/// The flux stage's blocks: the MPs cut into `count` blocks of `per_block` consecutive MPs (a
/// fixed count, whatever the thread count); each block sums into its own dense row of per-node
/// partials, MP by MP in ascending order, and each node adds its rows in block order. The order
/// of every sum is fixed by the MP order alone: bitwise independent of the thread count.
#[derive(Clone, Copy)]
struct FluxBlocks {
    count: usize,
    per_block: usize,
}

impl FluxBlocks {
    fn new(points: usize) -> Self {
        let count = FLUX_BLOCKS.min(points).max(1);
        Self {
            count,
            per_block: points.div_ceil(count).max(1),
        }
    }

    /// The MPs of block `b`.
    fn range(&self, b: usize, points: usize) -> std::ops::Range<usize> {
        (b * self.per_block).min(points)..((b + 1) * self.per_block).min(points)
    }

    /// What a row starts as.
    fn empty() -> NodeSums {
        NodeSums {
            mf: [0.0; 4],
            h: f64::INFINITY,
        }
    }
}

/// The width schedule of one step (`BetaSchedule::Diffusion`): the unclipped `beta` of the
/// step's planned midpoint and the clip range.
#[derive(Clone, Copy)]
struct BetaPlan {
    /// `1 / (2 c^2 (K + kappa dt_plan / 2))` \[1/m^2\].
    beta: f64,
    gamma_max: f64,
    /// `max(0.25 K / kappa, dt_0)` while some MP is sharper than `gamma` (else infinite) \[s\].
    dt_cap: f64,
}

/// The schedule's plan for the coming step, or None for `BetaSchedule::Fixed`. The midpoint is
/// that of the planned step `min(remaining, dt_cap)`; a step that the other limits cut shorter
/// uses a width a little wider than its own midpoint's (never outside the clip range).
fn beta_plan<const D: usize>(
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
fn shape_stage<const D: usize>(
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

/// Rebuilds the neighbour lists of the MPs whose neighbourhood has distorted past
/// `rebuild_tolerance` since their own last rebuild (the seed paper, Sec. 2.3: "neighbor-list
/// updates only when the distortion of a local neighborhood reaches a certain prespecified
/// tolerance"); the others keep theirs. Every list is what a full rebuild would give that MP at
/// the time it was built.
fn rebuild_distorted<const D: usize>(s: &mut Solver<D>, spacing: &Spacing<D>) {
    let tolerance = s.settings.rebuild_tolerance;
    let distortions: Vec<f64> = s.stretch.par_iter().map(distortion).collect();
    if !distortions.iter().any(|&d| d > tolerance) {
        return;
    }
    // Once some list is rebuilt, those past half the tolerance go along: they would pass it in
    // a step or two, and one rebuild of many lists costs less than many rebuilds of a few (each
    // rebuild also rewrites the whole adjacency and its transpose).
    let stale: Vec<usize> = distortions
        .iter()
        .enumerate()
        .filter(|(_, d)| **d > REBUILD_ALONG * tolerance)
        .map(|(p, _)| p)
        .collect();
    let tree = spacing.tree();
    if stale.len() * 2 > s.points.len() {
        return rebuild(s, tree);
    }
    let k = s.settings.spacing_neighbor.unwrap_or(D + 1);
    let factor = neighbors::cutoff_factor(s.settings.gamma, s.settings.neighbor_tolerance);
    let lists = neighbors::lists_of(tree, &s.points, &stale, k, factor);
    s.work.adjacency = s.work.adjacency.with_replaced(&lists, s.nodes.len());
    for &p in &stale {
        s.stretch[p] = Matrix::<D>::identity();
    }
    s.report.rebuilds += 1;
}

/// `|F^T F - I|` (Frobenius): the distortion of a neighbourhood, blind to rigid rotations.
fn distortion<const D: usize>(f: &Matrix<D>) -> f64 {
    (f.transpose() * f - Matrix::<D>::identity()).norm()
}

/// Rebuilds the neighbour lists from a tree over `nodes`.
fn rebuild<const D: usize>(s: &mut Solver<D>, tree: &NodeTree<D>) {
    let k = s.settings.spacing_neighbor.unwrap_or(D + 1);
    let factor = neighbors::cutoff_factor(s.settings.gamma, s.settings.neighbor_tolerance);
    s.work.adjacency = neighbors::build_adjacency(tree, &s.points, k, factor, s.nodes.len());
    s.work.valid = true;
    for f in &mut s.stretch {
        *f = Matrix::<D>::identity();
    }
    s.report.rebuilds += 1;
}

/// Stages 2-5 of a step at one configuration: shape functions (with the fallback), lumped mass,
/// flux, nodal velocities and the time-step limits that follow from them.
///
/// For a rigid motion chi(x) = Q x + c these are computed once, before the step's advection, at
/// the configuration the step starts from: `N_a(x_p)` and `h_p` depend only on the distances
/// between the MP and its nodes, which chi keeps, while gradients, fluxes and velocities turn
/// with the frame (`grad N_a(chi(x_p)) = Q grad N_a(x_p)`, `f_a -> Q f_a`, `v_a -> Q v_a`) and every
/// limit is a norm. So the step's dt is known before anything is advected, and a shorter dt (or
/// a rejected step) redoes only the advection and the update, never the shape functions.
struct Diffusion<const D: usize> {
    shape: ShapeStage<D>,
    failed_solves: usize,
    nodal_mass: Vec<f64>,
    flux: Vec<Vector<D>>,
    /// The consistent-integration correction of each node's gradients (`Integration`), if on.
    xi: Option<Vec<Vector<D>>>,
    velocity: Vec<Vector<D>>,
    h_min: f64,
    h_lme: f64,
    dt_diff: f64,
    dt_disp: f64,
    /// `BetaSchedule::Diffusion`'s limits, `min(dt_cap, 0.5 / (kappa max_p beta_p))` (infinite
    /// when fixed); reported as part of the diffusive limit.
    dt_beta: f64,
}

fn diffusion<const D: usize>(
    s: &mut Solver<D>,
    nodes: &[Vector<D>],
    points: &[Vector<D>],
    spacing: &Spacing<D>,
    plan: Option<BetaPlan>,
    times: &mut super::StageTimes,
) -> Result<Diffusion<D>, SolverError> {
    // 2. Shape functions.
    let started = Instant::now();
    let spare = (
        std::mem::take(&mut s.work.spare_n),
        std::mem::take(&mut s.work.spare_grad),
    );
    let partials = std::mem::take(&mut s.work.flux_partials);
    let mut shape = shape_stage(
        s,
        &s.work.adjacency,
        nodes,
        points,
        &s.mu,
        &s.mu_prev,
        s.work.h.as_deref(),
        spare,
        partials,
        plan,
    );
    let failed: Vec<usize> = (0..points.len())
        .filter(|&p| !shape.outcomes[p].converged)
        .collect();
    interruption(s)?;
    let failed_solves = failed.len();
    if !failed.is_empty() {
        shape = fallback(s, nodes, points, spacing, shape, &failed)?;
    }
    times.shape_functions += started.elapsed().as_secs_f64();

    // 3-4. Lumped mass, flux, velocities.
    let started = Instant::now();
    let adj = &s.work.adjacency;
    let kappa = s.kappa;
    let masses = &s.masses;
    let isa = s.isa;
    // Per node: M_a = sum_p m_p N_a(x_p), f_a = kappa sum_p m_p grad N_a(x_p) and the smallest
    // h_p of the MPs that see it, by blocks of MPs (`FluxBlocks`): the rows were summed by the
    // shape stage; the blocks that hold an MP the fallback changed (its list, shape functions
    // or spacing) are summed again from the final slots, in the same order. (Before the block
    // sums: each slot written into node order through the transpose and summed there, a random
    // scatter over K x 40 bytes per MP, 9 % of a bucket step and 200 MB a step at 1e5 MPs.)
    let node_count = nodes.len();
    let blocks = FluxBlocks::new(points.len());
    let mut major = std::mem::take(&mut shape.partials);
    let mut redo = vec![false; blocks.count];
    for &p in &failed {
        redo[p / blocks.per_block] = true;
    }
    if redo.iter().any(|&r| r) {
        let (n, grad, hs) = (&shape.n, &shape.grad, &shape.h);
        major
            .par_chunks_mut(node_count.max(1))
            .enumerate()
            .filter(|(b, _)| redo[*b])
            .for_each(|(b, row)| {
                row.fill(FluxBlocks::empty());
                for p in blocks.range(b, points.len()) {
                    let r = adj.offsets[p]..adj.offsets[p + 1];
                    let mp = masses[p];
                    simd::accumulate(
                        isa,
                        row,
                        &adj.nodes[r.clone()],
                        &n[r.clone()],
                        &grad[r],
                        mp,
                        mp * kappa,
                        hs[p],
                    );
                }
            });
    }
    let blocks = blocks.count;
    let gathered: Vec<(f64, Vector<D>, f64)> = (0..node_count)
        .into_par_iter()
        .map(|a| {
            let mut m = 0.0;
            let mut f = Vector::<D>::zeros();
            let mut h = f64::INFINITY;
            for b in 0..blocks {
                let e = &major[b * node_count + a];
                m += e.mf[0];
                for c in 0..D {
                    f[c] += e.mf[1 + c];
                }
                h = h.min(e.h);
            }
            (m, f, h)
        })
        .collect();
    s.work.flux_partials = major;
    let nodal_mass: Vec<f64> = gathered.iter().map(|g| g.0).collect();
    let mut flux: Vec<Vector<D>> = gathered.iter().map(|g| g.1).collect();
    // The length each node's motion is measured against: the smallest support spacing h_p
    // of the MPs that see it (what a fold would have to cross).
    let h_node: Vec<f64> = gathered.iter().map(|g| g.2).collect();
    let consistent = match s.settings.integration {
        Integration::Point => false,
        Integration::Consistent => true,
        Integration::Walls => touches_wall(&s.container, nodes, &nodal_mass, s.report.total_mass),
    };
    let xi = (consistent && !s.initial.boundary.is_empty()).then(|| {
        let xi = consistent_correction(
            adj,
            &shape,
            &s.volumes,
            nodes,
            &s.container,
            &s.initial.boundary,
        );
        correct_flux(&mut flux, &nodal_mass, &xi, kappa);
        xi
    });
    let mut velocity = velocities(&s.settings.scheme, &nodal_mass, &flux);
    if xi.is_some() {
        remove_mean_velocity(&mut velocity, &nodal_mass, nodes, &s.container);
    }
    times.fluxes += started.elapsed().as_secs_f64();

    // 5. Time-step limits from the nodes that carry mass.
    let mean_mass = s.report.total_mass / nodes.len() as f64;
    let carrying = |a: usize| nodal_mass[a] > CARRYING_FRACTION * mean_mass;
    // A diagnostic (eq. 46's literal Delta x, not what the limit below takes): computed when
    // asked for (`Solver::set_report_node_spacing`), NaN otherwise.
    let h_min = if s.work.report_spacing {
        let spacing = spacing.get();
        (0..nodes.len())
            .filter(|&a| carrying(a))
            .map(|a| spacing[a])
            .fold(f64::INFINITY, f64::min)
    } else {
        f64::NAN
    };
    // eq. 46 with Delta x the smallest LME support spacing h_p (distance from an MP to its
    // (D+1)-th nearest node): the shape-function gradients, hence the stiffness of the
    // discrete diffusion, scale as 1/h_p. The smallest node-node distance (the paper's
    // literal Delta x) is not that scale: on the paper's surface-dense meshes pairs of front
    // nodes slide together tangentially (fine mesh: 0.13 -> 0.03 by t = 0.15) while every
    // MP keeps its support, and a dt bound on their distance collapsed 13x for nothing.
    let h_lme = shape.h.iter().copied().fold(f64::INFINITY, f64::min);
    let dt_diff = s.settings.dt_factor * h_lme * h_lme / kappa;
    let dt_beta = match plan {
        Some(b) => {
            let beta_max = shape
                .gamma_p
                .iter()
                .zip(&shape.h)
                .map(|(g, h)| g / (h * h))
                .filter(|b| b.is_finite())
                .fold(0.0, f64::max);
            b.dt_cap.min(0.5 / (kappa * beta_max))
        }
        None => f64::INFINITY,
    };
    // A node on the wall moves only along it: stage 6 projects the outward normal part of its
    // velocity away, so that part displaces nothing and must not shorten the step (it is large
    // there: a wall node has all its MPs on one side, so its flux points outward for as long as
    // the wall holds it, FINDINGS trap 9).
    let contact = WALL_CONTACT * s.container.bounding_radius();
    let dt_disp = (0..nodes.len())
        .filter(|&a| carrying(a))
        .map(|a| {
            let v = sliding_velocity(&s.container, &nodes[a], &velocity[a], contact).norm();
            if v > 0.0 {
                s.settings.max_displacement * h_node[a] / v
            } else {
                f64::INFINITY
            }
        })
        .fold(f64::INFINITY, f64::min);
    Ok(Diffusion {
        shape,
        failed_solves,
        nodal_mass,
        flux,
        xi,
        velocity,
        h_min,
        h_lme,
        dt_diff,
        dt_disp,
        dt_beta,
    })
}

/// Whether a node that carries mass (`CARRYING_FRACTION`) lies on the container's wall
/// (`Integration::Walls`). Order-independent: the same for any thread count.
fn touches_wall<const D: usize>(
    container: &super::container::Container<D>,
    nodes: &[Vector<D>],
    nodal_mass: &[f64],
    total_mass: f64,
) -> bool {
    let radius = container.bounding_radius();
    if !radius.is_finite() {
        return false;
    }
    let contact = WALL_CONTACT * radius;
    let carrying = CARRYING_FRACTION * total_mass / nodes.len() as f64;
    nodes.par_iter().zip(nodal_mass).any(|(x, &m)| {
        m > carrying && {
            let d = container.signed_distance(x);
            d.is_finite() && d.abs() <= contact
        }
    })
}

/// The part of a node's velocity that moves it: `v` without its outward normal component when
/// the node lies on the wall (within `contact` of it), where stage 6's projection removes that
/// component; `v` itself anywhere else. At an edge or corner only the nearest wall's component
/// is removed (a bound on the displacement, not the displacement).
fn sliding_velocity<const D: usize>(
    container: &super::container::Container<D>,
    x: &Vector<D>,
    v: &Vector<D>,
    contact: f64,
) -> Vector<D> {
    let (distance, normal) = container.distance_and_normal(x);
    if !(distance.is_finite() && distance.abs() <= contact) {
        return *v;
    }
    let outward = v.dot(&normal);
    if outward > 0.0 {
        v - normal * outward
    } else {
        *v
    }
}

/// `M^-T` of a 2x2 or 3x3 matrix (cofactors over the determinant): how a covector such as the
/// max-ent multiplier transforms under the linear map `M`.
fn inverse_transpose<const D: usize>(m: &Matrix<D>) -> Matrix<D> {
    let det = det(m);
    let mut c = Matrix::<D>::zeros();
    match D {
        2 => {
            c[(0, 0)] = m[(1, 1)];
            c[(0, 1)] = -m[(1, 0)];
            c[(1, 0)] = -m[(0, 1)];
            c[(1, 1)] = m[(0, 0)];
        }
        3 => {
            for i in 0..3 {
                for j in 0..3 {
                    let (i1, i2) = ((i + 1) % 3, (i + 2) % 3);
                    let (j1, j2) = ((j + 1) % 3, (j + 2) % 3);
                    c[(i, j)] = m[(i1, j1)] * m[(i2, j2)] - m[(i1, j2)] * m[(i2, j1)];
                }
            }
        }
        _ => unreachable!("the solver is 2-D or 3-D"),
    }
    c / det
}

/// One diffusive step (kappa > 0), stage by stage as in the module doc: neighbour lists and the
/// time-step limits, then attempts (advect, shape functions and fluxes, move the nodes, update
/// the MPs, accept or halve dt), then the commit of an accepted attempt and its report.
fn diffusive_step<const D: usize>(s: &mut Solver<D>, t_max: f64) -> Result<(), SolverError> {
    let mut times = super::StageTimes::default();
    let t0 = s.time;
    let remaining = t_max - t0;
    let advecting = !s.advection.is_none();
    // Rigid motions (and no motion) leave the diffusive stages unchanged: `Diffusion` doc.
    let invariant = !advecting || s.advection.is_rigid();

    let spacing = neighbor_stage(s, &mut times);
    let dt_adv = advective_limit(s, &spacing);
    let mut dt = remaining.min(dt_adv);
    if let Some(d) = s.work.dt_diffusive {
        dt = dt.min(d);
    }
    if let Some(d) = s.work.dt_displacement {
        // Velocities change little from step to step: allow 25 % growth of the last limit.
        dt = dt.min(1.25 * d);
    }
    // walls.rs: eq. 48 at a concave wall (infinite without one).
    let dt_wall = super::walls::dt_limit(&s.container, s.kappa);

    // The diffusive stages of a frame-invariant step, once, at the state the step starts from.
    let start_nodes = s.nodes.clone();
    let start_points = s.points.clone();
    let plan = beta_plan(s, remaining, &spacing);
    let once = if invariant {
        let d = diffusion(s, &start_nodes, &start_points, &spacing, plan, &mut times)?;
        dt = dt.min(d.dt_diff).min(d.dt_disp).min(dt_wall).min(d.dt_beta);
        Some(d)
    } else {
        None
    };

    if advecting && !dt.is_finite() {
        // (scenes) An open-ended first step (`step()`) with a non-rigid field: the advected
        // state needs a finite dt before the limits exist; eq. 46 on the node spacing as a first
        // guess (the limits below then shorten it). Without this, chi_{t -> inf} is NaN and
        // halving inf stays inf.
        let h = spacing.get().iter().copied().fold(f64::INFINITY, f64::min);
        dt = s.settings.dt_factor * h * h / s.kappa;
    }
    let mut tries = Attempts {
        dt,
        count: 0,
        last_reason: String::new(),
        rejected: false,
    };
    let mut per_attempt: Option<Diffusion<D>> = None;
    loop {
        interruption(s)?;
        tries.count += 1;
        let dt = tries.dt;
        if tries.count > MAX_ATTEMPTS || dt.is_nan() || dt <= 0.0 {
            return Err(SolverError::StepFailed {
                step: s.report.step,
                time: t0,
                attempts: tries.count - 1,
                dt,
                reason: tries.last_reason,
            });
        }
        // 1. Advection (a rigid map in closed form: its rotation turns the diffusive stages).
        let started = Instant::now();
        let adv = advect_state(s, &start_nodes, &start_points, t0, dt);
        if let Err(reason) = check_finite(&adv.nodes, &adv.points) {
            tries.reject(s, reason);
            continue;
        }
        times.advection += started.elapsed().as_secs_f64();

        // 2-5 at the advected state of a non-rigid field (they depend on dt through it).
        let d: &Diffusion<D> = match &once {
            Some(d) => d,
            None => {
                per_attempt = Some(diffusion(
                    s,
                    &adv.nodes,
                    &adv.points,
                    &spacing,
                    plan,
                    &mut times,
                )?);
                let d = per_attempt.as_ref().expect("just set");
                let allowed = d.dt_diff.min(d.dt_disp).min(dt_wall).min(d.dt_beta);
                if dt > allowed * (1.0 + 1e-12) {
                    // The advected state was for the longer dt: redo it.
                    tries.dt = allowed;
                    s.report.shortened_steps += 1;
                    continue;
                }
                d
            }
        };

        // 6-7. Nodes moved and projected, MPs updated.
        let started = Instant::now();
        let moved = move_nodes(&s.container, &adv, &d.velocity, dt);
        let (updated, spill) = update_points(
            s.isa,
            &s.container,
            &s.work.adjacency,
            &d.shape,
            d.xi.as_deref(),
            &moved.dx,
            &adv,
        );
        times.update += started.elapsed().as_secs_f64();

        // 8. Accept or reject.
        if let Err(reason) = check_points(&updated, dt) {
            tries.reject(s, reason);
            continue;
        }
        let volume_factor = volume_factors(s, &d.shape, &updated);
        if let Err(reason) = check_volumes(&s.volumes, &volume_factor, dt) {
            tries.reject(s, reason);
            continue;
        }

        let d = match (once, per_attempt) {
            (Some(d), _) | (None, Some(d)) => d,
            (None, None) => unreachable!("a diffusion stage ran"),
        };
        let limits = StepLimits {
            dt,
            t_max,
            remaining,
            dt_adv,
            dt_wall,
            rejected: tries.rejected,
        };
        commit(
            s,
            d,
            adv,
            moved,
            updated,
            spill,
            &volume_factor,
            limits,
            times,
        );
        s.work.node_spacing = spacing.into_hint();
        return Ok(());
    }
}

/// The attempts of one step: the dt of the next, why the last was rejected.
struct Attempts {
    dt: f64,
    count: u32,
    last_reason: String,
    rejected: bool,
}

impl Attempts {
    /// Rejects the attempt for `reason` and halves dt (Algorithm 1's step back).
    fn reject<const D: usize>(&mut self, s: &mut Solver<D>, reason: String) {
        self.last_reason = reason;
        self.dt *= 0.5;
        s.report.rejected_steps += 1;
        self.rejected = true;
    }
}

/// The time-step limits of an accepted step, for its report.
struct StepLimits {
    dt: f64,
    t_max: f64,
    remaining: f64,
    dt_adv: f64,
    dt_wall: f64,
    rejected: bool,
}

/// Neighbour lists: rebuilt when invalid or too distorted. The tree of the current nodes also
/// gives the node spacings of the time-step limits, which are returned.
fn neighbor_stage<const D: usize>(s: &mut Solver<D>, times: &mut super::StageTimes) -> Spacing<D> {
    let started = Instant::now();
    let spacing = Spacing::new(&s.nodes, std::mem::take(&mut s.work.node_spacing));
    if !s.work.valid || s.work.adjacency.point_count() != s.points.len() {
        rebuild(s, spacing.tree());
    } else {
        rebuild_distorted(s, &spacing);
    }
    times.neighbors = started.elapsed().as_secs_f64();
    spacing
}

/// The node spacings of a step's starting configuration ([`node_spacing`]) and the tree over its
/// nodes, each built on first use: a step whose scene reads neither (no list to rebuild, no
/// non-rigid field, no width schedule, no fallback's last resort, no `h_min` asked for) pays
/// for neither (bucket: 2.6 % of a step was the spacing, 0.5 % the tree).
struct Spacing<const D: usize> {
    nodes: Vec<Vector<D>>,
    /// The spacings of a step ago (the hint; speed only).
    hint: Vec<f64>,
    tree: std::sync::OnceLock<NodeTree<D>>,
    values: std::sync::OnceLock<Vec<f64>>,
}

impl<const D: usize> Spacing<D> {
    fn new(nodes: &[Vector<D>], hint: Vec<f64>) -> Self {
        Self {
            nodes: nodes.to_vec(),
            hint,
            tree: std::sync::OnceLock::new(),
            values: std::sync::OnceLock::new(),
        }
    }

    /// The tree over the nodes.
    fn tree(&self) -> &NodeTree<D> {
        self.tree.get_or_init(|| NodeTree::new(&self.nodes))
    }

    /// Every node's spacing.
    fn get(&self) -> &[f64] {
        self.values
            .get_or_init(|| node_spacing(self.tree(), &self.nodes, Some(&self.hint)))
    }

    /// The spacings if computed, else the old hint: the next step's hint.
    fn into_hint(self) -> Vec<f64> {
        self.values.into_inner().unwrap_or(self.hint)
    }
}

/// Courant limit of a non-rigid field (rigid motions commute with the diffusive step up to the
/// wall and are exact for any dt: rotation + diffusion = diffusion alone to round-off).
fn advective_limit<const D: usize>(s: &Solver<D>, spacing: &Spacing<D>) -> f64 {
    if s.advection.is_none() || s.advection.is_rigid() {
        return f64::INFINITY;
    }
    let h_med = median(spacing.get().iter().copied().filter(|h| h.is_finite()));
    let speed = s.advection.max_speed(
        &s.container.center(),
        s.report.max_node_radius.max(s.report.max_point_radius),
        s.time,
    );
    if speed > 0.0 {
        s.settings.courant * h_med / speed
    } else {
        f64::INFINITY
    }
}

/// The state after the exact flow map over `[t0, t0 + dt]`.
struct Advected<const D: usize> {
    nodes: Vec<Vector<D>>,
    points: Vec<Vector<D>>,
    /// det and Jacobian of the map at each MP (a non-rigid field).
    jac: Option<Vec<(f64, Matrix<D>)>>,
    /// The rotation of a rigid map (the diffusive stages were computed before it).
    rotation: Option<Matrix<D>>,
}

/// Stage 1: advects nodes and MPs exactly (a rigid map in closed form).
fn advect_state<const D: usize>(
    s: &Solver<D>,
    nodes: &[Vector<D>],
    points: &[Vector<D>],
    t0: f64,
    dt: f64,
) -> Advected<D> {
    if s.advection.is_none() {
        Advected {
            nodes: nodes.to_vec(),
            points: points.to_vec(),
            jac: None,
            rotation: None,
        }
    } else if let Some(step) = s.advection.rigid_step(t0, t0 + dt) {
        Advected {
            nodes: nodes.par_iter().map(|x| step.apply(x)).collect(),
            points: points.par_iter().map(|x| step.apply(x)).collect(),
            jac: None,
            rotation: Some(step.rotation),
        }
    } else {
        let (n, _) = advect(&s.advection, nodes, t0, t0 + dt, false);
        let (p, j) = advect(&s.advection, points, t0, t0 + dt, true);
        Advected {
            nodes: n,
            points: p,
            jac: j,
            rotation: None,
        }
    }
}

/// The nodes after stage 6.
struct Moved<const D: usize> {
    nodes: Vec<Vector<D>>,
    /// Displacement from the advected to the new position.
    dx: Vec<Vector<D>>,
    /// How many were put back onto the wall.
    projected: u64,
}

/// Stage 6: `x_a <- P(chi(x_a) + dt Q v_a)`, P the projection onto the container.
fn move_nodes<const D: usize>(
    container: &super::container::Container<D>,
    adv: &Advected<D>,
    velocity: &[Vector<D>],
    dt: f64,
) -> Moved<D> {
    let moved: Vec<(Vector<D>, bool)> = adv
        .nodes
        .par_iter()
        .zip(velocity)
        .map(|(x, v)| {
            let v = match &adv.rotation {
                Some(q) => q * v,
                None => *v,
            };
            let trial = x + v * dt;
            let p = container.project(&trial);
            let projected = p != trial;
            (p, projected)
        })
        .collect();
    let projected = moved.iter().filter(|m| m.1).count() as u64;
    let nodes: Vec<Vector<D>> = moved.into_iter().map(|m| m.0).collect();
    let dx = nodes.iter().zip(&adv.nodes).map(|(n, o)| n - o).collect();
    Moved {
        nodes,
        dx,
        projected,
    }
}

/// Stage 7: the incremental MP update `x_p += sum_a N_a dx_a` and the step map's gradient
/// `F = I + sum_a dx_a (x) Q grad N_a`, with det F. One entry per MP.
fn update_points<const D: usize>(
    isa: simd::Isa,
    container: &super::container::Container<D>,
    adj: &Adjacency,
    shape: &ShapeStage<D>,
    xi: Option<&[Vector<D>]>,
    dx: &[Vector<D>],
    adv: &Advected<D>,
) -> (Vec<(Vector<D>, Matrix<D>, f64)>, f64) {
    // The spill of eq. 47 (`walls::spill_ratio`) rides along: the MPs near a concave wall also
    // sum `N_a curved_part(x_a - x_p)` over their slots, in slot order as that function does.
    let concave = container.min_concave_radius().is_some();
    // The nodal displacements padded to 4 lanes for the AVX2 sums (`simd::gathered_gradient`),
    // where the CPU has AVX2 and D fits a register.
    let dx = simd::Displacements::new(isa, dx);
    let (updated, spill): (Vec<_>, Vec<f64>) = (0..adv.points.len())
        .into_par_iter()
        .map(|p| {
            let x = &adv.points[p];
            let probe = if concave {
                super::walls::spill_probe(container, x, shape.h[p])
            } else {
                None
            };
            let r = adj.offsets[p]..adj.offsets[p + 1];
            let (disp, g) = simd::gathered_gradient(
                &adj.nodes[r.clone()],
                &shape.n[r.clone()],
                &shape.grad[r.clone()],
                xi,
                &dx,
            );
            let s2 = if probe.is_some() {
                super::walls::curved_sum(
                    container,
                    &adv.nodes,
                    x,
                    &adj.nodes[r.clone()],
                    &shape.n[r],
                )
            } else {
                0.0
            };
            let f = match &adv.rotation {
                Some(q) => Matrix::<D>::identity() + g * q.transpose(),
                None => Matrix::<D>::identity() + g,
            };
            let spill = probe.map_or(0.0, |r| super::walls::spill_depth(r, s2, shape.h[p]));
            ((x + disp, f, det(&f)), spill)
        })
        .unzip();
    // The largest, as `spill_ratio`'s reduce: max is order-independent.
    (updated, spill.into_iter().fold(0.0, f64::max))
}

/// Stage 8, positions: an MP that would invert or leave the reals rejects the attempt.
fn check_points<const D: usize>(
    updated: &[(Vector<D>, Matrix<D>, f64)],
    dt: f64,
) -> Result<(), String> {
    let bad = updated
        .iter()
        .position(|(x, _, det)| det.is_nan() || *det <= 0.0 || x.iter().any(|c| !c.is_finite()));
    match bad {
        Some(p) => Err(format!(
            "material point {p} would invert (det F = {:e}) at dt = {dt:e} s",
            updated[p].2
        )),
        None => Ok(()),
    }
}

/// Volume factors: det F_p at the point (Algorithm 1, step 6) or its nodal average.
fn volume_factors<const D: usize>(
    s: &Solver<D>,
    shape: &ShapeStage<D>,
    updated: &[(Vector<D>, Matrix<D>, f64)],
) -> Vec<f64> {
    match s.settings.volume_update {
        VolumeUpdate::PointJacobian => updated.iter().map(|u| u.2).collect(),
        VolumeUpdate::NodalAverage => {
            nodal_average_jacobian(&s.work.adjacency, &shape.n, &s.volumes, updated)
        }
    }
}

/// Stage 8, volumes: a volume that would not be a positive normal number rejects the attempt.
fn check_volumes(volumes: &[f64], factor: &[f64], dt: f64) -> Result<(), String> {
    match (0..factor.len()).find(|&p| !(volumes[p] * factor[p]).is_normal() || factor[p] <= 0.0) {
        Some(p) => Err(format!(
            "material point {p} would reach volume {:e} (factor {:e}) at dt = {dt:e} s",
            volumes[p] * factor[p],
            factor[p]
        )),
        None => Ok(()),
    }
}

/// Commits an accepted attempt: the new state, the warm starts and stretches, the per-step
/// caches, the report; then the wall handling of the MPs.
#[allow(clippy::too_many_arguments)]
fn commit<const D: usize>(
    s: &mut Solver<D>,
    d: Diffusion<D>,
    adv: Advected<D>,
    moved: Moved<D>,
    updated: Vec<(Vector<D>, Matrix<D>, f64)>,
    spill: f64,
    volume_factor: &[f64],
    limits: StepLimits,
    times: super::StageTimes,
) {
    let Diffusion {
        shape,
        nodal_mass,
        flux,
        dt_diff,
        dt_disp,
        dt_beta,
        h_min,
        h_lme,
        failed_solves,
        ..
    } = d;
    let mut mu = shape.mu;
    // The multipliers solved a step ago (at the spacing of then) become the history, at this
    // step's spacing; an MP without a usable one gets none (zeros).
    let mut mu_prev = std::mem::take(&mut s.mu);
    let h_then = s.work.h.as_deref();
    let h_now = &shape.h;
    let (jac, rotation) = (adv.jac.as_deref(), adv.rotation.as_ref());
    // One independent task per MP (in parallel; the smallest det is order-independent). The
    // zip below would stop at the shortest array: they are all one entry per MP.
    let m_points = updated.len();
    assert!(
        [
            s.points.len(),
            s.volumes.len(),
            s.stretch.len(),
            mu.len(),
            mu_prev.len()
        ]
        .iter()
        .all(|&n| n == m_points),
        "per-MP arrays of unequal length at commit"
    );
    let min_det = (
        s.points.par_iter_mut(),
        s.volumes.par_iter_mut(),
        s.stretch.par_iter_mut(),
        mu.par_iter_mut(),
        mu_prev.par_iter_mut(),
        updated.into_par_iter(),
    )
        .into_par_iter()
        .enumerate()
        .map(
            |(p, (point, volume, stretch_p, mu_p, prev_p, (x, f, det)))| {
                *point = x;
                let mut v = *volume * volume_factor[p];
                // The stretch since the MP's last rebuild composes the gradients of the whole
                // step maps (advection included), so its F^T F is that of the material and
                // blind to any rotation: a rotated run rebuilds the same lists at the same steps
                // as the unrotated one. A non-rigid field also changes the volume (rigid: det
                // 1). `whole` is the map from where the shape functions were solved to the new
                // state (a non-rigid field's were solved at the advected state, a rigid one's
                // before it).
                let (stretch, whole) = match (jac, rotation) {
                    (Some(j), _) => {
                        v *= j[p].0;
                        (f * j[p].1 * *stretch_p, f)
                    }
                    (None, Some(q)) => (f * q * *stretch_p, f * q),
                    (None, None) => (f * *stretch_p, f),
                };
                // Warm start of the next Newton solve: the multiplier is a covector of the
                // neighbourhood, so it follows the map as lambda -> F^-T lambda (exact for an
                // affine map of MP and nodes, a rotation in particular; the next solve rescales
                // it by the ratio of the new to the old support spacing, as mu = lambda h).
                let m = inverse_transpose(&whole);
                let scale = match h_then.map(|h| h[p]) {
                    Some(h_old) if h_old > 0.0 && h_old.is_finite() && h_now[p].is_finite() => {
                        h_now[p] / h_old
                    }
                    _ => 0.0,
                };
                if m.iter().all(|c| c.is_finite()) {
                    *mu_p = m * *mu_p;
                    *prev_p = m * (*prev_p * scale);
                } else {
                    *prev_p = Vector::<D>::zeros();
                }
                *volume = v;
                *stretch_p = stretch;
                det
            },
        )
        .reduce(|| f64::INFINITY, f64::min);
    s.nodes = moved.nodes;
    s.mu = mu;
    s.mu_prev = mu_prev;
    let StepLimits {
        dt,
        t_max,
        remaining,
        dt_adv,
        dt_wall,
        rejected,
    } = limits;
    s.time = if dt >= remaining { t_max } else { s.time + dt };
    s.work.diffused += s.kappa * dt;
    if !shape.gamma_p.is_empty() {
        let gamma = s.settings.gamma;
        s.work.beta_settled = shape.gamma_p.iter().all(|&g| g <= gamma);
    }

    let iters: u64 = shape.outcomes.iter().map(|o| o.iterations as u64).sum();
    let r = &mut s.report;
    r.step += 1;
    r.dt = dt;
    r.dt_limit_diffusive = dt_diff.min(dt_beta);
    r.dt_limit_displacement = dt_disp;
    r.dt_limit_advective = dt_adv;
    r.h_min = h_min;
    r.h_support_min = h_lme;
    r.min_det_f = min_det;
    r.nodes_projected += moved.projected;
    r.newton_iterations_max = shape
        .outcomes
        .iter()
        .map(|o| o.iterations)
        .max()
        .unwrap_or(0);
    r.newton_iterations_mean = iters as f64 / shape.outcomes.len().max(1) as f64;
    r.neighbors_mean = s.work.adjacency.nodes.len() as f64 / s.points.len() as f64;
    r.neighbors_max = s.work.adjacency.max_size();
    r.failed_solves = failed_solves;
    // walls.rs: eq. 47 (predicted spill depth, summed in `update_points`). Eq. 48 is a dt limit
    // like the others.
    r.spill_ratio = spill;
    r.under_resolved = super::walls::under_resolved(r.spill_ratio);
    r.dt_limit_wall = dt_wall;
    r.dt_limited_by = if rejected {
        DtLimit::Rejection
    } else {
        [
            (DtLimit::Interval, remaining),
            (DtLimit::Diffusive, dt_diff.min(dt_beta)),
            (DtLimit::Displacement, dt_disp),
            (DtLimit::Advective, dt_adv),
            (DtLimit::Wall, dt_wall),
        ]
        .into_iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(DtLimit::None, |l| l.0)
    };
    r.stage_seconds = times;
    let h = shape.h;
    s.work.spare_n = std::mem::replace(&mut s.work.shape_n, shape.n);
    s.work.spare_grad = std::mem::replace(&mut s.work.shape_grad, shape.grad);
    s.work.nodal_mass = nodal_mass;
    s.work.flux = match &adv.rotation {
        Some(q) => flux.iter().map(|f| q * f).collect(),
        None => flux,
    };
    s.work.dt_diffusive = Some(dt_diff);
    s.work.dt_displacement = Some(dt_disp);
    // walls.rs: MPs that a concave wall let through go back onto it.
    super::walls::after_step(s, Some(&h));
    s.work.h = Some(h);
}

/// Variationally consistent integration (`Integration::Consistent`): per node a constant
/// `xi_a = (B_a - S_a) / V_a`, with `S_a = sum_p v_p grad N_a(x_p)` and
/// `V_a = sum_p v_p N_a(x_p)`, so that the corrected gradients
/// `grad~N_a(x_p) = grad N_a(x_p) + N_a(x_p) xi_a` integrate to `B_a` over the MPs:
/// `sum_p v_p grad~N_a(x_p) = B_a`, the boundary integral `int N_a n dA` that the one-point
/// quadrature `S_a` only approximates. `B_a` is known where it matters:
/// * interior nodes (not on the initial mesh's boundary and not on a wall): `B_a = 0`;
/// * nodes on a wall: `B_a` is normal to the wall, so only the tangential part of `S_a` is
///   removed (the normal part is what the wall takes, by the projection of stage 6);
/// * nodes of the free surface (the initial boundary, off the walls): no correction, the
///   paper's expansion into empty space.
///
/// Why (docs/numerics.md#volumes): with plain gradients a uniform density rho gives node `a`
/// the flux `kappa rho S_a`, the quadrature error itself, and the volume of the MPs then grows
/// at the rate `sum_a kappa rho |S_a|^2 / M_a >= 0` over the interior and the tangential parts
/// at the walls: a filled container keeps inflating its MPs and never reaches a uniform
/// density. With the correction the interior flux of a uniform density is zero, and the first
/// order volume change of a step, `sum_p v_p tr(sum_a dx_a (x) grad~N_a) = sum_a dx_a . B_a`,
/// comes from the free surface alone. Nodes no MP sees get no correction. Sums in a fixed order:
/// bitwise independent of the thread count.
fn consistent_correction<const D: usize>(
    adj: &Adjacency,
    shape: &ShapeStage<D>,
    volumes: &[f64],
    nodes: &[Vector<D>],
    container: &super::container::Container<D>,
    boundary: &[usize],
) -> Vec<Vector<D>> {
    let t = adj.transpose();
    let mut slots: Vec<(f64, Vector<D>)> = vec![(0.0, Vector::<D>::zeros()); adj.nodes.len()];
    // `t_position` is a permutation of the slots (`Transpose::of`): every slot's pair lands
    // in node order, written by the task of its MP.
    par::scatter(&mut slots, &t.t_position, &adj.offsets, |p, slot| {
        let vp = volumes[p];
        (vp * shape.n[slot], shape.grad[slot] * vp)
    });
    let mut free_surface = vec![false; nodes.len()];
    for &a in boundary {
        free_surface[a] = true;
    }
    let contact = WALL_CONTACT * container.bounding_radius();
    let sums: Vec<(f64, Vector<D>)> = (0..nodes.len())
        .into_par_iter()
        .map(|a| {
            let mut va = 0.0;
            let mut sa = Vector::<D>::zeros();
            for &(vn, vg) in &slots[t.t_offsets[a]..t.t_offsets[a + 1]] {
                va += vn;
                sa += vg;
            }
            (va, sa)
        })
        .collect();
    // A node that MPs barely see (V_a -> 0 at a diffusion front) would get an unbounded
    // correction and velocity; below a tenth of the median V_a the correction is that of a
    // node with that support (the same floor as `Scheme::LumpedFloor`'s).
    let floor = CONSISTENT_FLOOR * median(sums.iter().map(|s| s.0).filter(|v| *v > 0.0));
    (0..nodes.len())
        .into_par_iter()
        .map(|a| {
            let (va, sa) = sums[a];
            if va <= 0.0 {
                return Vector::<D>::zeros();
            }
            let (distance, normal) = container.distance_and_normal(&nodes[a]);
            let target = if distance.is_finite() && distance.abs() <= contact {
                normal * sa.dot(&normal)
            } else if free_surface[a] {
                sa
            } else {
                Vector::<D>::zeros()
            };
            (target - sa) / va.max(floor)
        })
        .collect()
}

/// The floor of `consistent_correction`'s nodal volumes, as a fraction of their median.
const CONSISTENT_FLOOR: f64 = 0.1;

/// The flux of the corrected gradients: `f_a += kappa M_a xi_a` (= `kappa sum_p m_p N_a xi_a`).
///
/// The paper's flux sums to zero over the nodes (partition of unity); the correction does not
/// where it replaces the quadrature by the boundary it stands for: at a uniform density its sum
/// is the walls' normal parts and the free surface's push, as in the continuum, where a wall
/// exerts the force that keeps the material in. Off the walls the sum is the quadrature error of
/// the free surface (interior nodes get `B_a = 0`, free-surface nodes keep `S_a`, and the two do
/// not cancel), and the MP centre of mass drifts by it: `remove_mean_velocity` takes it out.
fn correct_flux<const D: usize>(
    flux: &mut [Vector<D>],
    nodal_mass: &[f64],
    xi: &[Vector<D>],
    kappa: f64,
) {
    for ((f, m), x) in flux.iter_mut().zip(nodal_mass).zip(xi) {
        *f += x * (kappa * m);
    }
}

/// Makes the nodal momentum off the walls zero, `sum_a M_a v_a = 0` over the nodes not in wall
/// contact, by a uniform velocity shift of those nodes (`Integration::Consistent`).
///
/// Why: the incremental update moves the MP centre of mass by exactly the nodal momentum,
/// `sum_p m_p dx_p = sum_a (sum_p m_p N_a(x_p)) dx_a = dt sum_a M_a v_a`. In free space diffusion
/// does not move the centre of mass (`d/dt int x rho = -kappa int_boundary rho n dA = 0`), and
/// the paper's lumped scheme keeps it exactly (`M_a v_a = f_a`, `sum_a f_a = 0` by the partition of
/// unity); the consistent correction's free-surface quadrature error breaks that (measured: the
/// expanding sphere, coarse, floor 0.1: 1.7e-3 R by kappa t = 0.2; docs/accuracy.md). A uniform shift is a
/// rigid translation: it changes no gradient, no F and no volume, only the drift. Wall nodes are
/// left out and their momentum kept: a wall legitimately pushes the material (the boundary
/// integral above is not zero there), so a filled container at uniform density (zero interior
/// flux) gets no shift. Sums in node order: bitwise independent of the thread count.
fn remove_mean_velocity<const D: usize>(
    velocity: &mut [Vector<D>],
    nodal_mass: &[f64],
    nodes: &[Vector<D>],
    container: &super::container::Container<D>,
) {
    let contact = WALL_CONTACT * container.bounding_radius();
    let free: Vec<bool> = nodes
        .par_iter()
        .zip(nodal_mass)
        .map(|(x, m)| {
            let (distance, _) = container.distance_and_normal(x);
            *m > 0.0 && !(distance.is_finite() && distance.abs() <= contact)
        })
        .collect();
    let mut momentum = Vector::<D>::zeros();
    let mut mass = 0.0;
    for a in 0..nodes.len() {
        if free[a] {
            momentum += velocity[a] * nodal_mass[a];
            mass += nodal_mass[a];
        }
    }
    if mass > 0.0 {
        let shift = momentum / mass;
        for (v, f) in velocity.iter_mut().zip(&free) {
            if *f {
                *v -= shift;
            }
        }
    }
}

/// Nodal velocities from the lumped mass and the flux (eqs. 44-45).
fn velocities<const D: usize>(
    scheme: &Scheme,
    nodal_mass: &[f64],
    flux: &[Vector<D>],
) -> Vec<Vector<D>> {
    let floor = match *scheme {
        Scheme::Lumped => 0.0,
        Scheme::LumpedFloor { floor } => {
            floor * median(nodal_mass.iter().copied().filter(|m| *m > 0.0))
        }
    };
    nodal_mass
        .par_iter()
        .zip(flux)
        .map(|(m, f)| {
            // A node that no MP sees has M_a = 0 and f_a = 0: it stays (not 0/0).
            if *m > 0.0 {
                f / m.max(floor)
            } else {
                Vector::<D>::zeros()
            }
        })
        .collect()
}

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
fn fallback<const D: usize>(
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
enum Centred<const D: usize> {
    Own((PointShape<D>, f64)),
    Widened(Fix<D>),
}

/// The per-MP disjoint slices of the per-slot arrays `n` and `grad` (`offsets` as in
/// [`Adjacency::offsets`]; the arrays hold exactly its slots).
fn per_mp_slices<'a, const D: usize>(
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

/// The adjacency with the fixed MPs' lists replaced and the shape functions moved into its
/// slots: those of the fixed MPs from their fix, every other MP's as they were (nothing is
/// evaluated again). `fixed` is empty or holds one entry per MP.
fn apply_fixes<const D: usize>(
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
struct Fix<const D: usize> {
    list: Vec<u32>,
    /// The support spacing they were solved at \[m\].
    h: f64,
    n: Vec<f64>,
    grad: Vec<Vector<D>>,
    mu: Vector<D>,
    outcome: Outcome,
}

/// One MP's shape functions, their gradients and its Lagrange multiplier.
type PointShape<const D: usize> = (Vec<f64>, Vec<Vector<D>>, Vector<D>);

/// Fallback (3) for one MP: the shape functions at `x* = c + s (x - c)`, c the centroid of the
/// neighbours `nbrs`, for the largest s in [0, 1] at which Newton converges (bisection); None if
/// not even the centroid converges (a degenerate neighbourhood).
fn centroid_shape<const D: usize>(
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
fn median_distance<const D: usize>(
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

/// `Err(Interrupted)` once [`Solver::interrupt_handle`] has been set: the step in progress is
/// abandoned before its commit, so the state stays that of the last completed step.
fn interruption<const D: usize>(s: &Solver<D>) -> Result<(), SolverError> {
    if s.interrupt.load(Ordering::Relaxed) {
        Err(SolverError::Interrupted {
            step: s.report.step,
            time: s.time,
        })
    } else {
        Ok(())
    }
}

/// Nodally averaged volume change (an F-bar-type update of `v_p`):
///
/// ```text
///   J_a = sum_q v_q N_a(x_q) det F_q / sum_q v_q N_a(x_q)     (volume-weighted nodal average)
///   v_p *= sum_a N_a(x_p) J_a
/// ```
///
/// Why: `det F_p` at one point per MP is a one-point quadrature of the Jacobian over the MP's
/// cell (docs/numerics.md#volumes), so the MP densities carry a point-to-point noise that never decays
/// (std/mean 0.2-0.3 in the uniform limit). Averaging through the nodes removes that noise and
/// keeps the total exactly: `sum_p v_p sum_a N_a J_a = sum_a J_a sum_p v_p N_a = sum_p v_p det F_p`
/// by the partition of unity, so the occupied volume of a step is that of the paper's update.
/// Affine maps (constant det F) are unchanged, and J_a > 0 as an average of positive values.
fn nodal_average_jacobian<const D: usize>(
    adj: &Adjacency,
    n: &[f64],
    volumes: &[f64],
    updated: &[(Vector<D>, Matrix<D>, f64)],
) -> Vec<f64> {
    let t = adj.transpose();
    let node_count = t.t_offsets.len() - 1;
    let j_node: Vec<f64> = (0..node_count)
        .into_par_iter()
        .map(|a| {
            let (mut num, mut den) = (0.0, 0.0);
            for &slot in &t.t_slots[t.t_offsets[a]..t.t_offsets[a + 1]] {
                let slot = slot as usize;
                let p = t.slot_point[slot] as usize;
                let w = volumes[p] * n[slot];
                num += w * updated[p].2;
                den += w;
            }
            if den > 0.0 { num / den } else { 1.0 }
        })
        .collect();
    (0..updated.len())
        .into_par_iter()
        .map(|p| {
            (adj.offsets[p]..adj.offsets[p + 1])
                .map(|slot| n[slot] * j_node[adj.nodes[slot] as usize])
                .sum()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::container::Container;
    use super::*;

    /// The displacement limit's velocity (`sliding_velocity`): a wall node keeps only what moves
    /// it along or off the wall; a node off the wall keeps everything.
    #[test]
    fn a_wall_node_slides_and_an_interior_node_moves_freely() {
        let c = Container::Ball {
            center: Vector::<3>::zeros(),
            radius: 2.0,
        };
        let contact = WALL_CONTACT * c.bounding_radius();
        let on_wall = Vector::<3>::new(2.0, 0.0, 0.0);
        let v = Vector::<3>::new(3.0, 0.5, -0.25);
        // Outward normal part removed, tangential part kept, exactly.
        assert_eq!(
            sliding_velocity(&c, &on_wall, &v, contact),
            Vector::<3>::new(0.0, 0.5, -0.25)
        );
        // Inward: the node leaves the wall, nothing removed.
        let inward = Vector::<3>::new(-3.0, 0.5, 0.0);
        assert_eq!(sliding_velocity(&c, &on_wall, &inward, contact), inward);
        // Off the wall by more than the contact: nothing removed.
        let inside = Vector::<3>::new(1.9, 0.0, 0.0);
        assert_eq!(sliding_velocity(&c, &inside, &v, contact), v);
        // Without walls: nothing removed.
        let free = Container::<3>::Unbounded;
        assert_eq!(sliding_velocity(&free, &on_wall, &v, 0.0), v);
    }

    /// A solver on `nodes` and `points` (unit volumes, kappa 0.01, no walls, no advection) with
    /// its neighbour lists built.
    fn free_solver(nodes: &[Vector<3>], points: &[Vector<3>]) -> Solver<3> {
        use crate::solver::{Advection, Discretisation, Settings, Setup};
        let mut s = Solver::new(Setup {
            discretisation: Discretisation {
                nodes: nodes.to_vec(),
                points: points.to_vec(),
                volumes: vec![1.0; points.len()],
                boundary: Vec::new(),
            },
            density: 1.0,
            kappa: 0.01,
            container: Container::Unbounded,
            advection: Advection::None,
            settings: Settings::default(),
        })
        .unwrap();
        rebuild(&mut s, &NodeTree::new(nodes));
        s
    }

    /// The paper's ball (radius 0.125, the scenes' graded mesh of 625 surface points, seed 1)
    /// at `center` in `container`, diffusing at `kappa`, no advection, default settings: the
    /// bucket and the hollow cylinder of config/scenes without their rotation.
    fn paper_scene(container: Container<3>, center: Vector<3>, kappa: f64) -> Solver<3> {
        use crate::solver::{Advection, Settings, Setup};
        let kind = crate::mesh::BallMesh::Graded {
            surface_points: 625,
            interior_spacing: 0.03875,
            margin: 0.6,
        };
        let mut discretisation = crate::mesh::ball::<3>(center, 0.125, &kind, 1).unwrap();
        super::super::walls::fit_initial_nodes(&container, &mut discretisation.nodes, 0.0025)
            .unwrap();
        Solver::new(Setup {
            discretisation,
            density: 1.0,
            kappa,
            container,
            advection: Advection::None,
            settings: Settings::default(),
        })
        .unwrap()
    }

    /// An MP whose whole list is a tight cluster of coplanar nodes on the mesh's bottom face,
    /// the MP a hair below that face (outside every node's hull): every solve fails, and so
    /// does the centroid of its own list (coplanar: J singular); the last resort, the centroid
    /// bisection over a wider neighbourhood, gives it shape functions on a replaced list, and
    /// the step goes on (before it, the step failed).
    #[test]
    fn a_coplanar_cluster_on_the_hull_gets_a_wider_neighbourhood() {
        let mut nodes = Vec::new();
        for i in 0..5 {
            for j in 0..5 {
                for k in 0..3 {
                    nodes.push(Vector::<3>::new(f64::from(i), f64::from(j), f64::from(k)));
                }
            }
        }
        let c = Vector::<3>::new(2.3, 2.4, 0.0);
        let e = 1e-6;
        let cluster = [(0.0, 0.0), (e, 0.0), (0.0, e), (e, e * 1.3)];
        for (dx, dy) in cluster {
            nodes.push(c + Vector::<3>::new(dx, dy, 0.0));
        }
        let stuck = c + Vector::<3>::new(0.4 * e, 0.5 * e, -1e-9);
        let points = vec![
            Vector::<3>::new(1.5, 1.5, 1.0),
            stuck,
            Vector::<3>::new(2.5, 2.5, 1.5),
        ];
        let mut s = free_solver(&nodes, &points);
        let own: Vec<u32> = s.work.adjacency.of(1).to_vec();
        assert_eq!(own.len(), 4, "the stuck MP sees the cluster alone: {own:?}");
        let mut scratch = Scratch::default();
        let newton = s.settings.newton;
        assert!(
            centroid_shape(&stuck, &nodes, &own, 1e-6, 1.8, &newton, &mut scratch).is_none(),
            "the cluster's own centroid must fail (coplanar)"
        );
        let spacing = Spacing::new(&nodes, Vec::new());
        let mut times = crate::solver::StageTimes::default();
        let d = diffusion(&mut s, &nodes, &points, &spacing, None, &mut times)
            .expect("the widened centroid repairs the step");
        assert!(d.shape.outcomes.iter().all(|o| o.converged));
        let list = s.work.adjacency.of(1);
        assert!(list.len() > 4, "replaced list: {list:?}");
        let r = s.work.adjacency.offsets[1]..s.work.adjacency.offsets[2];
        let sum: f64 = d.shape.n[r].iter().sum();
        assert!((sum - 1.0).abs() < 1e-12, "partition of unity: {sum}");
        assert!(s.report.newton_fallbacks >= 1 && s.report.neighborhood_growths >= 1);
    }

    /// The case a hollow-cylinder node run met at t = 40 s: an MP 0.7 mm under a wall whose
    /// dense layer of nodes is all it sees, the nearest interior nodes 100 layer spacings away.
    /// No support the fallback's first stages try reaches them, nor does the mesh's median
    /// node spacing (that of the layer); the widening to the whole cloud does.
    #[test]
    fn an_mp_under_a_wall_layer_of_nodes_reaches_the_interior_nodes() {
        let mut nodes = Vec::new();
        for i in 0..=20 {
            for j in 0..=20 {
                nodes.push(Vector::<3>::new(
                    0.45 + 0.005 * f64::from(i),
                    0.45 + 0.005 * f64::from(j),
                    0.0,
                ));
            }
        }
        for i in 0..=4 {
            for j in 0..=4 {
                for k in 1..=2 {
                    nodes.push(Vector::<3>::new(
                        0.25 * f64::from(i),
                        0.25 * f64::from(j),
                        -0.5 * f64::from(k),
                    ));
                }
            }
        }
        let stuck = Vector::<3>::new(0.5012, 0.4987, -2e-4);
        let points = vec![stuck, Vector::<3>::new(0.5, 0.5, -0.6)];
        let mut s = free_solver(&nodes, &points);
        assert!(
            s.work
                .adjacency
                .of(0)
                .iter()
                .all(|&a| nodes[a as usize][2] == 0.0),
            "the stuck MP sees the layer alone"
        );
        let spacing = Spacing::new(&nodes, Vec::new());
        let mut times = crate::solver::StageTimes::default();
        let d = diffusion(&mut s, &nodes, &points, &spacing, None, &mut times)
            .expect("the widening reaches the interior nodes");
        let list = s.work.adjacency.of(0);
        assert!(list.iter().any(|&a| nodes[a as usize][2] < 0.0), "{list:?}");
        let r = s.work.adjacency.offsets[0]..s.work.adjacency.offsets[1];
        let sum: f64 = d.shape.n[r].iter().sum();
        assert!((sum - 1.0).abs() < 1e-12, "partition of unity: {sum}");
    }

    /// The spill ratio of eq. 47 summed inside the update pass is `walls::spill_ratio` over the
    /// step's shape functions, bit for bit: on the paper's hollow cylinder (its concave inner
    /// wall; no advection, so that the shape functions stand where the step began), over steps
    /// long enough for the MPs to come near that wall.
    #[test]
    fn the_update_pass_reports_the_spill_ratio_of_the_walls_module() {
        let mut s = paper_scene(
            Container::SquareRing {
                inner_radius: 0.25,
                outer_radius: 0.5,
                z_min: -0.125,
                z_max: 0.125,
            },
            Vector::<3>::new(0.375, 0.0, 0.0),
            0.01,
        );
        let mut seen = 0;
        while s.time() < 1.0 {
            let (points, nodes) = (s.points().to_vec(), s.nodes().to_vec());
            s.step().unwrap();
            let adj = &s.work.adjacency;
            let n: Vec<f64> = (0..points.len())
                .flat_map(|p| s.shape_functions(p).1.to_vec())
                .collect();
            let h = s.work.h.as_deref().unwrap();
            let reference = crate::solver::walls::spill_ratio(
                s.container(),
                &points,
                &nodes,
                &adj.offsets,
                &adj.nodes,
                &n,
                h,
            );
            assert_eq!(
                s.report().spill_ratio.to_bits(),
                reference.to_bits(),
                "t = {}",
                s.time()
            );
            seen += usize::from(reference > 0.0);
        }
        assert!(seen > 0, "no MP came near the inner wall");
    }

    /// `node_spacing` with a hint (the spacings of a step ago) gives the values it gives without
    /// one, bit for bit, whatever the hint: on a scattered cloud with coincident twins and close
    /// pairs, after the nodes moved, with hints that are right, stale, far too small, far too
    /// large and NaN.
    #[test]
    fn node_spacing_is_the_same_with_any_hint() {
        let mut rnd = super::super::types::uniform_sequence(7);
        let mut nodes: Vec<Vector<3>> = (0..600)
            .map(|_| Vector::<3>::new(rnd(), rnd(), rnd()))
            .collect();
        for i in 0..20 {
            // Coincident twins (the rule looks past them), pairs 1e-13 and 1e-3 apart.
            nodes.push(nodes[i]);
            nodes.push(nodes[20 + i] + Vector::<3>::new(1e-13, 0.0, 0.0));
            nodes.push(nodes[40 + i] + Vector::<3>::new(0.0, 1e-3, 0.0));
        }
        let tree = NodeTree::new(&nodes);
        let before = node_spacing(&tree, &nodes, None);
        // A smooth displacement: the twins stay twins.
        let moved: Vec<Vector<3>> = nodes
            .iter()
            .map(|x| {
                x + Vector::<3>::new((3.0 * x[1]).sin(), (2.0 * x[2]).cos(), x[0].sin()) * 0.01
            })
            .collect();
        let moved_tree = NodeTree::new(&moved);
        let exact = node_spacing(&moved_tree, &moved, None);
        let hints = [
            before.clone(),
            exact.clone(),
            before.iter().map(|h| h * 1e-6).collect(),
            before.iter().map(|h| h * 1e3).collect(),
            vec![f64::NAN; moved.len()],
        ];
        for hint in &hints {
            let hinted = node_spacing(&moved_tree, &moved, Some(hint));
            assert!(
                hinted
                    .iter()
                    .zip(&exact)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "a hint changed the spacing"
            );
        }
        // The twins were looked past (their spacing is that of a third node), the close pairs not.
        for h in [&before, &exact] {
            assert!(h[..20].iter().all(|&h| h > 1e-3));
            assert!(
                h[600..]
                    .chunks(3)
                    .all(|c| c[0] > 1e-3 && c[1] < 1e-12 && c[2] < 1.1e-3)
            );
        }
    }

    /// The node spacings are computed only where read: asking for the report's `h_min` changes
    /// nothing in the state, step for step (the bucket without its rotation, 30 steps with
    /// rebuilds), and `h_min` is NaN unless asked for, the smallest nearest-node distance of the
    /// mass-carrying nodes when asked for.
    #[test]
    fn the_node_spacing_diagnostic_changes_nothing_else() {
        let build = || {
            paper_scene(
                Container::Cylinder {
                    radius: 0.5,
                    z_min: -0.125,
                    z_max: 0.125,
                },
                Vector::<3>::new(0.25, 0.0, 0.0),
                0.0075,
            )
        };
        let (mut off, mut on) = (build(), build());
        on.set_report_node_spacing(true);
        for _ in 0..30 {
            let start = on.nodes().to_vec();
            off.step().unwrap();
            on.step().unwrap();
            assert_eq!(off.points(), on.points());
            assert_eq!(off.nodes(), on.nodes());
            assert!(
                off.volumes()
                    .iter()
                    .zip(on.volumes())
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
            assert!(off.report().h_min.is_nan());
            // The mass-carrying nodes of this step, and their nearest other node at its start.
            let (mass, _) = on.nodal_mass_and_flux();
            let mean = on.report().total_mass / start.len() as f64;
            let expected = (0..start.len())
                .filter(|&a| mass[a] > CARRYING_FRACTION * mean)
                .map(|a| {
                    (0..start.len())
                        .filter(|&b| b != a)
                        .map(|b| (start[a] - start[b]).norm())
                        .fold(f64::INFINITY, f64::min)
                })
                .fold(f64::INFINITY, f64::min);
            let h_min = on.report().h_min;
            assert!(
                (h_min - expected).abs() <= 1e-12 * expected,
                "{h_min} vs {expected}"
            );
        }
        assert!(on.report().rebuilds > 0);
    }
}
