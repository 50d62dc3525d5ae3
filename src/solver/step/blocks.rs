//! The flux stage's fixed blocks of consecutive MPs ([`FluxBlocks`]): the shape stage sums
//! into their rows, the diffusion stage adds the rows per node in block order.

use crate::solver::simd::NodeSums;

/// Blocks of consecutive MPs whose per-node partial sums the flux stage adds in block order
/// (`diffusion`): a constant, so that the sums do not depend on the thread count; 16 keeps both
/// cores busy and the partials small (16 rows of one entry per node).
pub(super) const FLUX_BLOCKS: usize = 16;

/// The flux stage's blocks: the MPs cut into `count` blocks of `per_block` consecutive MPs (a
/// fixed count, whatever the thread count); each block sums into its own dense row of per-node
/// partials, MP by MP in ascending order, and each node adds its rows in block order. The order
/// of every sum is fixed by the MP order alone: bitwise independent of the thread count.
#[derive(Clone, Copy)]
pub(super) struct FluxBlocks {
    pub(super) count: usize,
    pub(super) per_block: usize,
}

impl FluxBlocks {
    pub(super) fn new(points: usize) -> Self {
        let count = FLUX_BLOCKS.min(points).max(1);
        Self {
            count,
            per_block: points.div_ceil(count).max(1),
        }
    }

    /// The MPs of block `b`.
    pub(super) fn range(&self, b: usize, points: usize) -> std::ops::Range<usize> {
        (b * self.per_block).min(points)..((b + 1) * self.per_block).min(points)
    }

    /// What a row starts as.
    pub(super) fn empty() -> NodeSums {
        NodeSums {
            mf: [0.0; 4],
            h: f64::INFINITY,
        }
    }
}
