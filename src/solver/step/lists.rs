//! Stage 1, the neighbour lists (`neighbors.rs`): built when invalid, rebuilt per MP when its
//! neighbourhood has distorted past `rebuild_tolerance` (seed paper, Sec. 2.3).

use std::time::Instant;

use rayon::prelude::*;

use crate::solver::neighbors::{self, NodeTree};
use crate::solver::types::Matrix;
use crate::solver::{Solver, StageTimes};

use super::spacing::Spacing;

/// Neighbour lists: rebuilt when invalid or too distorted. The tree of the current nodes also
/// gives the node spacings of the time-step limits, which are returned.
pub(super) fn neighbor_stage<const D: usize>(
    s: &mut Solver<D>,
    times: &mut StageTimes,
) -> Spacing<D> {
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

/// Rebuilds the neighbour lists of the MPs whose neighbourhood has distorted past
/// `rebuild_tolerance` since their own last rebuild (the seed paper, Sec. 2.3: "neighbor-list
/// updates only when the distortion of a local neighborhood reaches a certain prespecified
/// tolerance"); the others keep theirs. Every list is what a full rebuild would give that MP at
/// the time it was built.
pub(super) fn rebuild_distorted<const D: usize>(s: &mut Solver<D>, spacing: &Spacing<D>) {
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

/// Fraction of `rebuild_tolerance` past which an MP's list is rebuilt together with one that
/// passed the tolerance (`rebuild_distorted`).
pub(super) const REBUILD_ALONG: f64 = 0.5;

/// `|F^T F - I|` (Frobenius): the distortion of a neighbourhood, blind to rigid rotations.
pub(super) fn distortion<const D: usize>(f: &Matrix<D>) -> f64 {
    (f.transpose() * f - Matrix::<D>::identity()).norm()
}

/// Rebuilds the neighbour lists from a tree over `nodes`.
pub(super) fn rebuild<const D: usize>(s: &mut Solver<D>, tree: &NodeTree<D>) {
    let k = s.settings.spacing_neighbor.unwrap_or(D + 1);
    let factor = neighbors::cutoff_factor(s.settings.gamma, s.settings.neighbor_tolerance);
    s.work.adjacency = neighbors::build_adjacency(tree, &s.points, k, factor, s.nodes.len());
    s.work.valid = true;
    for f in &mut s.stretch {
        *f = Matrix::<D>::identity();
    }
    s.report.rebuilds += 1;
}
