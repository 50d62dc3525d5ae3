//! The commit of an accepted step: the state, the warm starts of the next Newton solves, the
//! step report, and `walls.rs` (MPs a concave wall let through go back onto it).

use rayon::prelude::*;

use crate::solver::types::{Matrix, Vector, det};
use crate::solver::{DtLimit, Solver, StageTimes};

use super::diffusion::Diffusion;
use super::integration::{Advected, Moved};

/// The time-step limits of an accepted step, for its report.
pub(super) struct StepLimits {
    pub(super) dt: f64,
    pub(super) t_max: f64,
    pub(super) remaining: f64,
    pub(super) dt_adv: f64,
    pub(super) dt_wall: f64,
    pub(super) rejected: bool,
}

/// Commits an accepted attempt: the new state, the warm starts and stretches, the per-step
/// caches, the report; then the wall handling of the MPs.
#[allow(clippy::too_many_arguments)]
pub(super) fn commit<const D: usize>(
    s: &mut Solver<D>,
    d: Diffusion<D>,
    adv: Advected<D>,
    moved: Moved<D>,
    updated: Vec<(Vector<D>, Matrix<D>, f64)>,
    spill: f64,
    volume_factor: &[f64],
    limits: StepLimits,
    times: StageTimes,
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
    r.under_resolved = crate::solver::walls::under_resolved(r.spill_ratio);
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
    crate::solver::walls::after_step(s, Some(&h));
    s.work.h = Some(h);
}

/// `M^-T` of a 2x2 or 3x3 matrix (cofactors over the determinant): how a covector such as the
/// max-ent multiplier transforms under the linear map `M`.
pub(super) fn inverse_transpose<const D: usize>(m: &Matrix<D>) -> Matrix<D> {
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
