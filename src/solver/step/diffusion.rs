//! Stages 2-5 at one configuration ([`Diffusion`]): the shape functions (with the fallback),
//! the lumped mass M_a (eq. 45) and flux f_a (eq. 42) by fixed blocks of MPs, the nodal
//! velocities v_a = f_a / M_a (eq. 44) and the time-step limits (eq. 46, displacement).

use std::time::Instant;

use rayon::prelude::*;

use crate::solver::error::SolverError;
use crate::solver::simd;
use crate::solver::types::Vector;
use crate::solver::{Integration, Scheme, Solver, StageTimes};

use super::blocks::FluxBlocks;
use super::contact::{CARRYING_FRACTION, WALL_CONTACT, sliding_velocity, touches_wall};
use super::correction::{consistent_correction, correct_flux, remove_mean_velocity};
use super::fallback::fallback;
use super::interrupt::interruption;
use super::shape::{BetaPlan, ShapeStage, shape_stage};
use super::spacing::{Spacing, median};

/// Stages 2-5 of a step at one configuration: shape functions (with the fallback), lumped mass,
/// flux, nodal velocities and the time-step limits that follow from them.
///
/// For a rigid motion chi(x) = Q x + c these are computed once, before the step's advection, at
/// the configuration the step starts from: `N_a(x_p)` and `h_p` depend only on the distances
/// between the MP and its nodes, which chi keeps, while gradients, fluxes and velocities turn
/// with the frame (`grad N_a(chi(x_p)) = Q grad N_a(x_p)`, `f_a -> Q f_a`, `v_a -> Q v_a`) and every
/// limit is a norm. So the step's dt is known before anything is advected, and a shorter dt (or
/// a rejected step) redoes only the advection and the update, never the shape functions.
pub(super) struct Diffusion<const D: usize> {
    pub(super) shape: ShapeStage<D>,
    pub(super) failed_solves: usize,
    pub(super) nodal_mass: Vec<f64>,
    pub(super) flux: Vec<Vector<D>>,
    /// The consistent-integration correction of each node's gradients (`Integration`), if on.
    pub(super) xi: Option<Vec<Vector<D>>>,
    pub(super) velocity: Vec<Vector<D>>,
    pub(super) h_min: f64,
    pub(super) h_lme: f64,
    pub(super) dt_diff: f64,
    pub(super) dt_disp: f64,
    /// `BetaSchedule::Diffusion`'s limits, `min(dt_cap, 0.5 / (kappa max_p beta_p))` (infinite
    /// when fixed); reported as part of the diffusive limit.
    pub(super) dt_beta: f64,
}

pub(super) fn diffusion<const D: usize>(
    s: &mut Solver<D>,
    nodes: &[Vector<D>],
    points: &[Vector<D>],
    spacing: &Spacing<D>,
    plan: Option<BetaPlan>,
    times: &mut StageTimes,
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

/// Nodal velocities from the lumped mass and the flux (eqs. 44-45).
pub(super) fn velocities<const D: usize>(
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
