//! Spacings: the nodes' tree with their nearest-node distances computed only where a step
//! reads them ([`Spacing`], `node_spacing`), and the median the stages share.

use rayon::prelude::*;

use crate::solver::neighbors::NodeTree;
use crate::solver::types::Vector;

/// The node spacings of a step's starting configuration ([`node_spacing`]) and the tree over its
/// nodes, each built on first use: a step whose scene reads neither (no list to rebuild, no
/// non-rigid field, no width schedule, no fallback's last resort, no `h_min` asked for) pays
/// for neither (bucket: 2.6 % of a step was the spacing, 0.5 % the tree).
pub(super) struct Spacing<const D: usize> {
    pub(super) nodes: Vec<Vector<D>>,
    /// The spacings of a step ago (the hint; speed only).
    pub(super) hint: Vec<f64>,
    pub(super) tree: std::sync::OnceLock<NodeTree<D>>,
    pub(super) values: std::sync::OnceLock<Vec<f64>>,
}

impl<const D: usize> Spacing<D> {
    pub(super) fn new(nodes: &[Vector<D>], hint: Vec<f64>) -> Self {
        Self {
            nodes: nodes.to_vec(),
            hint,
            tree: std::sync::OnceLock::new(),
            values: std::sync::OnceLock::new(),
        }
    }

    /// The tree over the nodes.
    pub(super) fn tree(&self) -> &NodeTree<D> {
        self.tree.get_or_init(|| NodeTree::new(&self.nodes))
    }

    /// Every node's spacing.
    pub(super) fn get(&self) -> &[f64] {
        self.values
            .get_or_init(|| node_spacing(self.tree(), &self.nodes, Some(&self.hint)))
    }

    /// The spacings if computed, else the old hint: the next step's hint.
    pub(super) fn into_hint(self) -> Vec<f64> {
        self.values.into_inner().unwrap_or(self.hint)
    }
}

/// Nearest distinct-node distance of every node \[m\] (infinite for an isolated node).
/// Coincident nodes (closer than 1e-12 of the spacing) are skipped (docs/numerics.md#meshes, coincident nodes):
/// eq. 46 on twins gives dt = 0.
pub(super) fn node_spacing<const D: usize>(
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
pub(super) const SPACING_HINT_MARGIN: f64 = 1.25;

pub(super) fn median(it: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = it.collect();
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}
