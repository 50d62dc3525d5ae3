//! Time integration: stage 1's exact flow map over dt (eqs. 12-14, [`Advected`]), the advective
//! step of a scene without diffusion, the Courant limit, and stage 6, the nodes moved by
//! `dt v_a` and projected onto the container ([`Moved`]).

use std::time::Instant;

use rayon::prelude::*;

use crate::solver::error::SolverError;
use crate::solver::neighbors::NodeTree;
use crate::solver::types::{Matrix, Vector, det};
use crate::solver::{DtLimit, Solver, StageTimes};

use super::spacing::{Spacing, median, node_spacing};

/// kappa = 0: the exact flow map alone, in one step to `t_max` (no shape functions at all).
pub(super) fn advective_step<const D: usize>(
    s: &mut Solver<D>,
    t_max: f64,
) -> Result<(), SolverError> {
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
    r.stage_seconds = StageTimes {
        advection: started.elapsed().as_secs_f64(),
        ..Default::default()
    };
    // walls.rs: rounding of the map can leave a wall point an ulp outside; put it back.
    crate::solver::walls::after_step(s, None);
    Ok(())
}

/// Advects `xs` by the flow map; with `jacobians`, also returns det of each point's Jacobian and
/// the Jacobian itself.
#[allow(clippy::type_complexity)]
pub(super) fn advect<const D: usize>(
    field: &crate::solver::advection::Advection<D>,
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

pub(super) fn check_finite<const D: usize>(
    nodes: &[Vector<D>],
    points: &[Vector<D>],
) -> Result<(), String> {
    if let Some(i) = nodes.iter().position(|x| x.iter().any(|c| !c.is_finite())) {
        return Err(format!("node {i} has a non-finite position"));
    }
    if let Some(p) = points.iter().position(|x| x.iter().any(|c| !c.is_finite())) {
        return Err(format!("material point {p} has a non-finite position"));
    }
    Ok(())
}

/// Courant limit of a non-rigid field (rigid motions commute with the diffusive step up to the
/// wall and are exact for any dt: rotation + diffusion = diffusion alone to round-off).
pub(super) fn advective_limit<const D: usize>(s: &Solver<D>, spacing: &Spacing<D>) -> f64 {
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
pub(super) struct Advected<const D: usize> {
    pub(super) nodes: Vec<Vector<D>>,
    pub(super) points: Vec<Vector<D>>,
    /// det and Jacobian of the map at each MP (a non-rigid field).
    pub(super) jac: Option<Vec<(f64, Matrix<D>)>>,
    /// The rotation of a rigid map (the diffusive stages were computed before it).
    pub(super) rotation: Option<Matrix<D>>,
}

/// Stage 1: advects nodes and MPs exactly (a rigid map in closed form).
pub(super) fn advect_state<const D: usize>(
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
pub(super) struct Moved<const D: usize> {
    pub(super) nodes: Vec<Vector<D>>,
    /// Displacement from the advected to the new position.
    pub(super) dx: Vec<Vector<D>>,
    /// How many were put back onto the wall.
    pub(super) projected: u64,
}

/// Stage 6: `x_a <- P(chi(x_a) + dt Q v_a)`, P the projection onto the container.
pub(super) fn move_nodes<const D: usize>(
    container: &crate::solver::container::Container<D>,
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
