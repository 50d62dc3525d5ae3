//! Stages 7-8: the incremental MP update (`x_p += sum_a N_a dx_a`, `F_p`, det F_p, with the
//! SIMD sums of `simd/`) and the checks that reject an attempt; the volume factors (point
//! Jacobian or nodal average).

use rayon::prelude::*;

use crate::solver::neighbors::Adjacency;
use crate::solver::simd;
use crate::solver::types::{Matrix, Vector, det};
use crate::solver::{Solver, VolumeUpdate};

use super::integration::Advected;
use super::shape::ShapeStage;

/// Stage 7: the incremental MP update `x_p += sum_a N_a dx_a` and the step map's gradient
/// `F = I + sum_a dx_a (x) Q grad N_a`, with det F. One entry per MP.
pub(super) fn update_points<const D: usize>(
    isa: simd::Isa,
    container: &crate::solver::container::Container<D>,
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
                crate::solver::walls::spill_probe(container, x, shape.h[p])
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
                crate::solver::walls::curved_sum(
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
            let spill = probe.map_or(0.0, |r| {
                crate::solver::walls::spill_depth(r, s2, shape.h[p])
            });
            ((x + disp, f, det(&f)), spill)
        })
        .unzip();
    // The largest, as `spill_ratio`'s reduce: max is order-independent.
    (updated, spill.into_iter().fold(0.0, f64::max))
}

/// Stage 8, positions: an MP that would invert or leave the reals rejects the attempt.
pub(super) fn check_points<const D: usize>(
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
pub(super) fn volume_factors<const D: usize>(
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
pub(super) fn check_volumes(volumes: &[f64], factor: &[f64], dt: f64) -> Result<(), String> {
    match (0..factor.len()).find(|&p| !(volumes[p] * factor[p]).is_normal() || factor[p] <= 0.0) {
        Some(p) => Err(format!(
            "material point {p} would reach volume {:e} (factor {:e}) at dt = {dt:e} s",
            volumes[p] * factor[p],
            factor[p]
        )),
        None => Ok(()),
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
pub(super) fn nodal_average_jacobian<const D: usize>(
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
