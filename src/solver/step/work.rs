//! The diffusive stage's caches kept from step to step ([`Work`]): the adjacency, the shape
//! functions of the last accepted step and the arrays reused by the next one, the warm-start
//! spacings and the first-dt estimates.

use crate::solver::neighbors::Adjacency;
use crate::solver::simd::NodeSums;
use crate::solver::types::Vector;

/// Caches of the diffusive stage, rebuilt as needed.
#[derive(Default)]
pub(in crate::solver) struct Work<const D: usize> {
    pub(super) adjacency: Adjacency,
    pub(super) valid: bool,
    pub(super) shape_n: Vec<f64>,
    pub(super) shape_grad: Vec<Vector<D>>,
    /// The arrays of the step before, reused by the next shape stage.
    pub(super) spare_n: Vec<f64>,
    pub(super) spare_grad: Vec<Vector<D>>,
    /// The flux stage's per-block, per-node partial sums (`FLUX_BLOCKS` rows), reused.
    pub(super) flux_partials: Vec<NodeSums>,
    /// The arrays a relayout of the shape functions (`apply_fixes`) writes into, reused.
    pub(super) relayout_n: Vec<f64>,
    pub(super) relayout_grad: Vec<Vector<D>>,
    pub(in crate::solver) nodal_mass: Vec<f64>,
    pub(in crate::solver) flux: Vec<Vector<D>>,
    /// Support spacing h_p of each MP at the last accepted step, to rescale the warm start.
    pub(super) h: Option<Vec<f64>>,
    /// Nearest-node distance of each node where a step last computed it (`node_spacing`'s
    /// hint; speed only).
    pub(super) node_spacing: Vec<f64>,
    /// Whether the report carries `h_min` (`Solver::set_report_node_spacing`): the node
    /// spacings are computed only where a step reads them.
    pub(in crate::solver) report_spacing: bool,
    /// Estimates from the last accepted step, for the next step's first dt.
    pub(super) dt_diffusive: Option<f64>,
    pub(super) dt_displacement: Option<f64>,
    /// `K = int kappa dt` since the initial state \[m^2\] (`BetaSchedule::Diffusion`): half the
    /// variance of the heat kernel the material has been smoothed by. Kept by `invalidate`
    /// (a settings change does not make the state any less smooth).
    pub(in crate::solver) diffused: f64,
    /// Whether every MP's width was back at `gamma / h_p^2` at the last step (the schedule's
    /// step limit is then off).
    pub(super) beta_settled: bool,
}

impl<const D: usize> Work<D> {
    pub(in crate::solver) fn invalidate(&mut self) {
        self.valid = false;
        self.h = None;
        self.dt_diffusive = None;
        self.dt_displacement = None;
    }

    pub(in crate::solver) fn shape_functions(&self, p: usize) -> (&[u32], &[f64], &[Vector<D>]) {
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
