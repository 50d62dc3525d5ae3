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
//!
//! One file per stage or noun, in the order a step meets them (this file: the entry [`step`]
//! and the attempt loop `diffusive_step`):
//!
//! ```text
//!   work.rs         Work: the caches kept from step to step (adjacency, shape functions, spares)
//!   spacing.rs      Spacing: the node tree, nearest-node distances where read, the median
//!   lists.rs        stage 1 of the lists: build, or rebuild the distorted (rebuild_tolerance)
//!   shape.rs        stage 2: max-ent at every MP from the warm starts, the width plan
//!   blocks.rs       the 16 fixed blocks of MPs the flux sums run over (shape.rs, diffusion.rs)
//!   fallback.rs     stage 2 where Newton failed: more neighbours, wider support, centroid
//!   diffusion.rs    stages 2-5: lumped mass, flux, velocities, dt limits
//!   contact.rs      nodes that carry mass, nodes on the wall and their sliding velocity
//!   correction.rs   the flux corrections of Integration and Scheme
//!   integration.rs  stage 1 (exact flow map), the advective step, stage 6 (move nodes)
//!   update.rs       stages 7-8: the incremental MP update and its checks, volume factors
//!   commit.rs       the accepted step: state, warm starts, report, walls.rs
//!   interrupt.rs    the interruption check between parallel passes
//!   tests.rs        the stages' tests
//! ```
//!
//! The SIMD sums are in `solver/simd/`, the one disjoint-write pointer in `solver/par.rs`. No two
//! of these files import each other (`.ci/run`, "layering").

mod blocks;
mod commit;
mod contact;
mod correction;
mod diffusion;
mod fallback;
mod integration;
mod interrupt;
mod lists;
mod shape;
mod spacing;
mod update;
mod work;

#[cfg(test)]
mod tests;

pub(in crate::solver) use work::Work;

use std::time::Instant;

use crate::solver::error::SolverError;
use crate::solver::{Solver, StageTimes};

use commit::{StepLimits, commit};
use diffusion::{Diffusion, diffusion};
use integration::{advect_state, advective_limit, advective_step, check_finite, move_nodes};
use interrupt::interruption;
use lists::neighbor_stage;
use shape::beta_plan;
use update::{check_points, check_volumes, update_points, volume_factors};

/// Attempts per step before giving up (each halves dt: 2^-40 of the first try).
const MAX_ATTEMPTS: u32 = 40;

pub(in crate::solver) fn step<const D: usize>(
    s: &mut Solver<D>,
    t_max: f64,
) -> Result<(), SolverError> {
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

/// One diffusive step (kappa > 0), stage by stage as in the module doc: neighbour lists and the
/// time-step limits, then attempts (advect, shape functions and fluxes, move the nodes, update
/// the MPs, accept or halve dt), then the commit of an accepted attempt and its report.
fn diffusive_step<const D: usize>(s: &mut Solver<D>, t_max: f64) -> Result<(), SolverError> {
    let mut times = StageTimes::default();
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
    let dt_wall = crate::solver::walls::dt_limit(&s.container, s.kappa);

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
