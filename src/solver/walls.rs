//! Concave walls: the resolution requirements of the seed paper's eqs. (47)-(48) made
//! quantitative, and the guarantee that no node and no material point (MP) ever leaves the
//! container, at any kappa.
//!
//! # Why MPs can leave a concave container (and not a convex one)
//!
//! Nodes are put back on the wall by [`Container::project`] after every move (stage 6 of the
//! step), so nodes never leave. An MP is moved by the incremental update
//! `x_p += sum_a N_a(x_p) dx_a`; with linear reproduction `sum_a N_a x_a = x_p` (max-ent shape
//! functions, to the Newton residual) this is `x_p' = sum_a N_a x_a'`: a **convex combination of
//! the new node positions** (N_a >= 0, sum N_a = 1). In a convex container a convex combination
//! of inside points is inside, so an MP outside a convex container cannot happen (beyond the
//! rounding of the sum, ~1e-16 of the scale, and the Newton residual, ~1e-12 of the spacing).
//! At a concave wall it can: the hull of nodes lying on the inner wall of radius R reaches into
//! the hole.
//!
//! # How deep (the refined eq. 47)
//!
//! For nodes x_a on a circle (sphere) of radius R about c, the identity
//! `sum_a sum_b N_a N_b |x_a - x_b|^2 / 2 = sum_a N_a |x_a - x_p|^2` gives exactly
//!
//! ```text
//!   |x_p - c|^2 = sum_a N_a |x_a - c|^2 - s_p^2,        s_p^2 = sum_a N_a |x_a - x_p|^2
//! ```
//!
//! (in the plane normal to the axis for the cylinders: radial components only). So an MP whose
//! nodes have all been pressed onto the wall sits at depth `d_p = R - sqrt(R^2 - s_p^2)
//! ~ s_p^2 / (2R)` inside the hole, where `s_p` is the spread of its own shape functions (about
//! 0.6 h_p for gamma = 1.8, h_p the MP's support spacing). This is the paper's "Delta x << R"
//! with the constant: the projection that puts such an MP back moves it by `d_p`, and we call the
//! wall **resolved** when that is a small part of the MP's own spacing, `d_p <= 0.1 h_p`
//! ([`MAX_SPILL_FRACTION`]); then moving it changes its neighbourhood and its shape functions
//! by a small fraction and the density it carries is that of a point a tenth of a spacing away.
//! With s_p ~ 0.6 h_p this is `h_p <~ 0.56 R`. Under-resolution is reported in
//! [`super::StepReport::under_resolved`] (the node turns it into a WARN).
//!
//! `d_p` is a worst case (every node of the MP pressed onto the wall; largest for the sparse MPs
//! of a diffusion front, whose supports are widest). What the projection below actually does is
//! measured too, [`super::StepReport::spill_measured`] (largest move over h_p in the step). On
//! the hollow cylinder to t = 10 s (`otm_sim headless --scene config/scenes/hollow_cylinder.yaml
//! --until 10 --diagnostics-csv F --ros-args -p kappa:=K`): kappa 0.001 / 0.005 / 0.01 predict
//! at most 0.28 / 0.74 / 2.1 h_p and measure at most 0.005 / 0.03 / 0.04 h_p per step. So the
//! flag says that the front's spacing is not small against R (true at kappa = 0.001 too once
//! the ring fills, which the paper calls resolved), and the measured value says how far the
//! handling relocates MPs: a few percent of a spacing per step.
//!
//! # Time (eq. 48)
//!
//! Eq. (48), `dt << R^2 / kappa`, follows from eq. 46 and eq. 47 when the wall is resolved
//! (`h_p < R`); it only bites when it is not. We enforce `kappa dt <= 0.01 R^2`
//! ([`WALL_DT_FRACTION`]): the diffusion length of one step, `sqrt(2 D kappa dt) <= 0.25 R`
//! (D = 3), is then short enough that within a step the wall is flat to `(0.25 R)^2 / (2 R)
//! = 3 %` of R, so nodes pressed against it in one step cannot sweep round the curvature. Because
//! [`super::Solver::advance`] substeps, a fixed tick is still reached exactly; it just takes
//! more steps. A step cut by this limit is also reported as under-resolved.
//!
//! # Handling (MP projection)
//!
//! After every accepted step (and after a pure-advection step, where rounding of a rigid
//! rotation can leave a wall point an ulp outside), an MP outside the container is put back at
//! the closest point of the container, [`Container::project`]. Mass is untouched (m_p is
//! constant, so total mass stays bitwise conserved). The volume is accounted for by keeping
//! `v_p`: the volume is the Jacobian-transported `v_p det F_p` of the interpolated step map, which
//! measures how the material around the MP was compressed; the projection is not part of that map
//! (it moves the quadrature point, not the material it represents: a displacement by d_p of a
//! point, whose gradient over the MP would be the identity in the tangential directions and a
//! collapse of the normal one, which is not a deformation of the material but a relocation of a
//! sample). The number of MPs moved, the largest distance and that distance over the MP's h_p are
//! counted in the report (`points_projected`, `max_spill`, `spill_measured`): a few percent of a
//! spacing per step on the paper's scenes (module doc above), so the density is attached to a
//! point close to where the map put it.
//!
//! # The volume bound
//!
//! `v_p` is a one-point quadrature weight of the region the material occupies
//! (docs/numerics.md#volumes), and that region is inside the container, so `sum_p v_p` can
//! never rightly exceed the container's volume `|C|`. The Jacobian update does not know this:
//! `sum_p v_p det F_p` changes at first order by `sum_a dx_a . S_a` with
//! `S_a = sum_p v_p grad N_a(x_p)`, and only the normal part of `S_a` at the walls is stopped
//! (the nodes' projection, stage 6, makes `dx_a` tangential there, so the step map `F` is
//! already that of the projected motion). With the paper's integration the interior and
//! tangential parts are quadrature errors that the flux itself follows (`f_a = kappa rho S_a`
//! at a uniform density), so the sum grows at `kappa rho sum_a |S_a|^2 / M_a >= 0` for ever
//! (1.36 |C| in the filled bucket); the consistent integration removes that but keeps the
//! free surface's (1.02-1.14 |C|). So after every step (`after_step`, [`cap_volumes`]), when
//! the volumes sum to more than `|C|`: first the runaway MPs (specific volume `v_p / m_p`
//! above [`RUNAWAY_VOLUME_RATIO`] times the median MP's) are cut to that limit, or only as far
//! as brings the sum to `|C|`; then, if the sum is still above `|C|`, every volume is scaled by
//! one common factor. Then `sum_p v_p <= |C|` after every step, to the rounding of the sums (a
//! relative 1e-15), by construction. It changes nothing (bitwise) while `sum_p v_p <= |C|`,
//! i.e. never in the expanding sphere's accuracy runs (kappa t <= 0.5); once it binds the sum
//! is `|C|` and the volume-weighted mean density `M / sum_p v_p` is `M / |C|`. It can bind
//! before the material fills the container (the front's over-expanded MPs make the excess: the
//! bucket with the paper's integration at t < 2 s), so until the container is filled it is an
//! upper bound, not the occupied volume. It is a global constraint, not a local one: the spread
//! of the densities (std/mean) is that of the update. The runaway stage: single MPs' volumes
//! run away in long walled runs (an MP left in a gap between the nodes that diffusion pressed
//! onto a wall and the interior ones: 3e3 times the median volume on the bucket, 1e5 on the
//! hollow cylinder, at kappa 0.01), and with the common factor alone such an MP, holding most
//! of the container's volume, raised every density in it (median MP density 2.3x the uniform
//! one on the bucket at t = 40-60 s, 28-53x on the hollow cylinder; docs/numerics.md "Long runs
//! to the uniform state"). Without a runaway the bound is the common factor alone, as it was
//! before that stage. With the paper's integration the volumes do not enter the motion (the
//! flux is `kappa sum_p m_p grad N_a`), so the bound changes densities, never positions; the
//! consistent integration reads them through `V_a`.
//! The MP projection below relocates an MP without touching `v_p` (at a concave wall or by
//! rounding only: on the bucket and the disc it never happens), so it is not where volume is
//! made.
//!
//! # What stopped long runs at kappa = 0.01 (and was not the wall)
//!
//! The hollow cylinder (t = 7.4-8.4 s) and the 2-D annulus (t = 2.2-2.5 s) used to stop with
//! a StepFailed whose MP had 3-4 neighbours at one point. Those MPs were in the interior of the
//! ring (radius 0.37 of 0.25-0.5), not at the concave wall: the cause is that nodes cluster
//! under diffusion in any container (the 2-D disc, convex, does it too), which collapsed the
//! support spacing h_p of the MPs next to a cluster. The fix is in the spacing (count clustered
//! nodes once, `neighbors` module doc) and in the shape-function fallback (widen the support,
//! `step/fallback.rs`), not here.

use rayon::prelude::*;

use super::Solver;
use super::container::Container;
use super::types::Vector;

/// Largest predicted spill depth, as a fraction of the MP's support spacing h_p, for which a
/// concave wall counts as resolved (dimensionless). See the module doc.
pub const MAX_SPILL_FRACTION: f64 = 0.1;

/// `kappa dt <= WALL_DT_FRACTION R^2` at a concave wall of radius R (eq. 48; dimensionless).
pub const WALL_DT_FRACTION: f64 = 0.01;

/// MPs farther than this many support spacings from the concave wall cannot have all their
/// nodes on it (the cutoff radius at gamma 1.8 and tolerance 1e-6 is 2.8 h_p): they are not
/// checked for resolution.
const NEAR_WALL_SPACINGS: f64 = 3.0;

/// Distance from `x` to the concave part of the wall \[m\] (positive inside the domain) and the
/// wall's radius R \[m\]. `None` for containers without a concave wall.
fn concave_distance<const D: usize>(c: &Container<D>, x: &Vector<D>) -> Option<(f64, f64)> {
    match c {
        Container::SquareRing { inner_radius, .. } => {
            Some((x[0].hypot(x[1]) - inner_radius, *inner_radius))
        }
        Container::Annulus {
            center,
            inner_radius,
            ..
        } => Some(((x - center).norm() - inner_radius, *inner_radius)),
        _ => None,
    }
}

/// The part of `d` that the concave wall's curvature acts on: the radial plane (x, y) of the
/// cylinders, everything for the annulus.
fn curved_part<const D: usize>(c: &Container<D>, d: &Vector<D>) -> f64 {
    match c {
        Container::SquareRing { .. } => d[0] * d[0] + d[1] * d[1],
        _ => d.norm_squared(),
    }
}

/// `s^2 = sum_a N_a curved_part(x_a - x)` over an MP's slots (`slots` its node indices, `n` its
/// shape functions), summed in slot order; the container's case chosen once, not per slot.
pub(super) fn curved_sum<const D: usize>(
    c: &Container<D>,
    nodes: &[Vector<D>],
    x: &Vector<D>,
    slots: &[u32],
    n: &[f64],
) -> f64 {
    let sum = |part: fn(&Vector<D>) -> f64| {
        slots
            .iter()
            .zip(n)
            .fold(0.0, |s, (&a, &w)| s + w * part(&(nodes[a as usize] - x)))
    };
    match c {
        Container::SquareRing { .. } => sum(|d| d[0] * d[0] + d[1] * d[1]),
        _ => sum(|d| d.norm_squared()),
    }
}

/// The time-step limit of eq. (48) \[s\]: `WALL_DT_FRACTION R^2 / kappa` for a container with a
/// concave wall of radius R and kappa > 0; infinite otherwise.
pub fn dt_limit<const D: usize>(container: &Container<D>, kappa: f64) -> f64 {
    match container.min_concave_radius() {
        Some(r) if kappa > 0.0 => WALL_DT_FRACTION * r * r / kappa,
        _ => f64::INFINITY,
    }
}

/// Largest predicted spill depth over the MPs near a concave wall, as a fraction of each MP's
/// support spacing: `max_p (R - sqrt(R^2 - s_p^2)) / h_p` (module doc), 0 without a concave wall.
///
/// `offsets`, `slots` and `n` are the MPs' shape functions in CSR form (MP p's node indices are
/// `slots[offsets[p]..offsets[p + 1]]` with values `n[..]`), `h` the support spacings.
pub fn spill_ratio<const D: usize>(
    container: &Container<D>,
    points: &[Vector<D>],
    nodes: &[Vector<D>],
    offsets: &[usize],
    slots: &[u32],
    n: &[f64],
    h: &[f64],
) -> f64 {
    if container.min_concave_radius().is_none() {
        return 0.0;
    }
    (0..points.len())
        .into_par_iter()
        .map(|p| {
            let x = &points[p];
            let Some(r) = spill_probe(container, x, h[p]) else {
                return 0.0;
            };
            let range = offsets[p]..offsets[p + 1];
            let s2 = slots[range.clone()]
                .iter()
                .zip(&n[range])
                .map(|(&a, &w)| w * curved_part(container, &(nodes[a as usize] - x)))
                .fold(0.0, |s, t| s + t);
            spill_depth(r, s2, h[p])
        })
        .reduce(|| 0.0, f64::max)
}

/// The MPs [`spill_ratio`] checks: the concave wall's radius R when the MP at `x`, of support
/// spacing `h`, lies within `NEAR_WALL_SPACINGS h` of it; `None` otherwise. (The step sums
/// `s^2 = sum_a N_a curved_part(x_a - x)` of such an MP in its update pass, `step/update.rs`,
/// and takes [`spill_depth`]: the same value as [`spill_ratio`], bit for bit, without a second
/// pass over the shape functions.)
pub(super) fn spill_probe<const D: usize>(c: &Container<D>, x: &Vector<D>, h: f64) -> Option<f64> {
    let (dist, r) = concave_distance(c, x)?;
    if !(h.is_finite() && h > 0.0) || dist > NEAR_WALL_SPACINGS * h {
        return None;
    }
    Some(r)
}

/// The predicted spill depth over the support spacing, `(R - sqrt(R^2 - s^2)) / h`.
pub(super) fn spill_depth(r: f64, s2: f64, h: f64) -> f64 {
    // s^2 >= R^2 would mean the support wraps round the whole hole: depth R.
    let depth = r - (r * r - s2).max(0.0).sqrt();
    depth / h
}

/// Whether a step with this predicted spill ratio (from [`spill_ratio`]) under-resolves the
/// concave wall (eq. 47, module doc). The time limit (eq. 48) does not enter: a dt cut by
/// [`dt_limit`] is handled by substepping.
pub fn under_resolved(spill_ratio: f64) -> bool {
    spill_ratio > MAX_SPILL_FRACTION
}

/// Puts every MP (or node) outside the container back at the closest point of it; returns how
/// many moved and the largest distance moved \[m\]. Positions inside are untouched (bitwise).
/// Each point is written by one task: the result does not depend on the thread count.
pub fn project_points<const D: usize>(
    container: &Container<D>,
    xs: &mut [Vector<D>],
) -> (u64, f64) {
    xs.par_iter_mut()
        .map(|x| {
            if container.contains(x) {
                (0, 0.0)
            } else {
                let y = container.project(x);
                let d = (y - *x).norm();
                *x = y;
                (1, d)
            }
        })
        .reduce(|| (0, 0.0), |a, b| (a.0 + b.0, a.1.max(b.1)))
}

/// The walls stage of a step, called once the step is committed: MPs that ended outside the
/// container go back onto it (only possible at a concave wall or by rounding, see the module
/// doc), nodes likewise (stage 6 already projected them; this catches the rounding of a pure
/// advection step). Counts go into the report; with the MPs' support spacings `h` (a diffusion
/// step), so does the largest move as a fraction of the MP's own spacing,
/// [`super::StepReport::spill_measured`].
pub(super) fn after_step<const D: usize>(s: &mut Solver<D>, h: Option<&[f64]>) {
    let container = &s.container;
    let (moved, far, ratio) = s
        .points
        .par_iter_mut()
        .enumerate()
        .map(|(p, x)| {
            if container.contains(x) {
                (0, 0.0, 0.0)
            } else {
                let y = container.project(x);
                let d = (y - *x).norm();
                *x = y;
                let ratio = h
                    .and_then(|h| h.get(p))
                    .filter(|hp| hp.is_finite() && **hp > 0.0)
                    .map_or(0.0, |hp| d / hp);
                (1, d, ratio)
            }
        })
        .reduce(
            || (0, 0.0, 0.0),
            |a, b| (a.0 + b.0, a.1.max(b.1), a.2.max(b.2)),
        );
    let (nodes_moved, _) = project_points(&s.container, &mut s.nodes);
    bound_densities(s.density0, &s.masses, &mut s.volumes);
    cap_volumes(s.container.volume(), &s.masses, &mut s.volumes);
    let r = &mut s.report;
    r.points_projected += moved;
    r.max_spill = far;
    r.spill_measured = ratio;
    r.nodes_projected += nodes_moved;
}

/// No MP density may exceed this many times the initial density (dimensionless; see
/// [`bound_densities`]).
pub const MAX_DENSITY_RATIO: f64 = 2.0;

/// The maximum principle, with a margin: the advection-diffusion equation with the fields the
/// solver has (none, rigid, LeVeque's swirl: all divergence-free) and no-flux walls never makes
/// a density above the initial maximum `density0` \[kg/m^D\] (every MP starts at it). An MP
/// whose `m_p / v_p` exceeds [`MAX_DENSITY_RATIO`] times that has collapsed (an MP pressed between
/// clustered wall nodes: the hollow cylinder at kappa 0.01 after t = 60-70 s had one at 2e8
/// times the mean, docs/numerics.md "Long runs to the uniform state"); its volume is raised to
/// `m_p / (MAX_DENSITY_RATIO density0)`. The margin leaves the scheme's own overshoot near the
/// peak to the update (the accuracy table is unchanged to its printed digits with the bound);
/// only a collapse is caught. Returns how many MPs were raised; volumes of the others are untouched bitwise.
pub fn bound_densities(density0: f64, masses: &[f64], volumes: &mut [f64]) -> usize {
    let rho_max = MAX_DENSITY_RATIO * density0;
    if !(rho_max.is_finite() && rho_max > 0.0) {
        return 0;
    }
    let mut raised = 0;
    for (v, m) in volumes.iter_mut().zip(masses) {
        if *m > rho_max * *v {
            *v = m / rho_max;
            raised += 1;
        }
    }
    raised
}

/// An MP whose specific volume `v_p / m_p` is more than this many times the median MP's has
/// run away (dimensionless; the volume bound below, [`cap_volumes`]). The healthy spread on the
/// paper's scenes is up to 5-13x the median volume (docs/numerics.md "Long runs to the uniform
/// state"); the runaways are 30x to 1e5x.
pub const RUNAWAY_VOLUME_RATIO: f64 = 10.0;

/// What [`cap_volumes`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VolumeCap {
    /// MPs whose volume was cut to the runaway limit or to the common floor.
    pub clipped: usize,
    /// The common factor every volume was then multiplied by (1 when none).
    pub factor: f64,
}

/// The volume bound of the module doc (`# The volume bound`). When the MP volumes sum to more
/// than the container's volume `capacity` \[m^D\], in two stages: first the runaway MPs (a
/// specific volume `v_p / m_p` above [`RUNAWAY_VOLUME_RATIO`] times the median's) are cut to
/// that limit, or only as far as brings the sum to `capacity` (one common floor on the lowest
/// densities); then, if the sum is still above `capacity`, every volume is multiplied by one
/// common factor. Nothing is touched (bitwise) when the volumes sum to at most `capacity`;
/// without a runaway it is the common factor alone. `masses` and `volumes` have equal length,
/// masses positive. Sequential, in a fixed order (thread-count independent).
///
/// Why the runaway stage: one MP whose volume runs away (an MP left in a gap between the nodes
/// clustered on a wall and the interior ones: thousands of times the median volume,
/// docs/numerics.md "Long runs to the uniform state") holds most of the excess, and scaled
/// with all the others it would raise every density in the container (the bucket at kappa
/// 0.01: median MP density 2.3x the uniform one at t = 40-60 s).
pub fn cap_volumes(capacity: f64, masses: &[f64], volumes: &mut [f64]) -> VolumeCap {
    assert_eq!(masses.len(), volumes.len(), "one mass per volume");
    let untouched = VolumeCap {
        clipped: 0,
        factor: 1.0,
    };
    let total: f64 = volumes.iter().sum();
    if !(capacity.is_finite() && capacity > 0.0 && total > capacity) {
        return untouched;
    }
    // Specific volumes u_p = v_p / m_p; the median by selection, and the MPs above the
    // runaway limit (usually none) in ascending order (ties by index) with the largest one
    // below the limit in front.
    let u = |p: usize| volumes[p] / masses[p];
    let mut sorted: Vec<f64> = (0..volumes.len()).map(u).collect();
    let mid = sorted.len() / 2;
    let limit = RUNAWAY_VOLUME_RATIO * *sorted.select_nth_unstable_by(mid, f64::total_cmp).1;
    // `sorted` is partitioned at `mid`: everything above the limit is in its upper part.
    let below_limit = sorted[mid..]
        .iter()
        .copied()
        .filter(|x| *x <= limit)
        .fold(0.0, f64::max);
    let mut order: Vec<usize> = (0..volumes.len()).filter(|&p| u(p) > limit).collect();
    order.sort_by(|&a, &b| u(a).total_cmp(&u(b)).then(a.cmp(&b)));
    // Cutting every u above theta to theta gives sum_p m_p min(u_p, theta) = (the uncut v) +
    // theta (the cut m), increasing in theta: walk down from the largest u while theta stays
    // above the limit, and stop at the floor theta* that gives exactly `capacity` if that
    // comes first.
    let mut kept = total;
    let mut cut_mass = 0.0;
    let mut theta = f64::INFINITY;
    let mut cut = 0;
    for j in (0..order.len()).rev() {
        let p = order[j];
        kept -= volumes[p];
        cut_mass += masses[p];
        cut += 1;
        let below = if j == 0 { below_limit } else { u(order[j - 1]) };
        let floor = (capacity - kept) / cut_mass;
        if floor >= below.max(limit) {
            theta = floor;
            break;
        }
        theta = limit;
    }
    for &p in order.iter().rev().take(cut) {
        volumes[p] = masses[p] * theta;
    }
    let total: f64 = volumes.iter().sum();
    let factor = if total > capacity {
        let f = capacity / total;
        for v in volumes.iter_mut() {
            *v *= f;
        }
        f
    } else {
        1.0
    };
    VolumeCap {
        clipped: cut,
        factor,
    }
}

/// Fits an initial node set to the container: nodes outside by at most `tolerance` \[m\] are put
/// on the wall (the ball mesher scales its boundary nodes out by up to 1.5 % of the radius so
/// that the simplex volumes add up to the ball's, which puts a ball that touches the wall a
/// little through it). Returns how many moved, or the first node farther out than `tolerance`
/// (index and distance \[m\]), which is a scene error and is left to the solver's check.
pub fn fit_initial_nodes<const D: usize>(
    container: &Container<D>,
    nodes: &mut [Vector<D>],
    tolerance: f64,
) -> Result<usize, (usize, f64)> {
    let mut moved = 0;
    for (i, x) in nodes.iter_mut().enumerate() {
        if container.contains(x) {
            continue;
        }
        let y = container.project(x);
        let d = (y - *x).norm();
        if d > tolerance {
            return Err((i, d));
        }
        *x = y;
        moved += 1;
    }
    Ok(moved)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ring() -> Container<3> {
        Container::SquareRing {
            inner_radius: 0.25,
            outer_radius: 0.5,
            z_min: -0.125,
            z_max: 0.125,
        }
    }

    /// The depth identity of the module doc: nodes on the inner wall, the convex combination
    /// lies at radius sqrt(R^2 - s^2), i.e. the predicted depth is the actual one.
    #[test]
    fn predicted_depth_is_exact_for_nodes_on_the_wall() {
        let c = ring();
        let r = 0.25;
        let angles = [-0.3, -0.1, 0.05, 0.2, 0.35];
        let nodes: Vec<Vector<3>> = angles
            .iter()
            .enumerate()
            .map(|(i, a): (usize, &f64)| {
                Vector::<3>::new(r * a.cos(), r * a.sin(), 0.01 * i as f64)
            })
            .collect();
        let w = [0.1, 0.3, 0.25, 0.2, 0.15];
        let x: Vector<3> = nodes.iter().zip(&w).map(|(x, w)| x * *w).sum();
        let slots: Vec<u32> = (0..5).collect();
        let h = 0.05;
        let ratio = spill_ratio(&c, &[x], &nodes, &[0, 5], &slots, &w, &[h]);
        let actual = r - x[0].hypot(x[1]);
        assert!(actual > 0.0, "the convex combination is in the hole");
        // Round-off of sums of five terms of size r.
        assert!(
            (ratio * h - actual).abs() < 1e-15,
            "{} vs {actual}",
            ratio * h
        );
        // And the projection puts it back, moving it by exactly that depth.
        let mut xs = [x];
        let (moved, far) = project_points(&c, &mut xs);
        assert_eq!(moved, 1);
        assert!((far - actual).abs() < 1e-15);
        assert!(c.contains(&xs[0]));
    }

    #[test]
    fn convex_containers_have_no_wall_limit_or_spill() {
        let b = Container::<3>::Cylinder {
            radius: 0.5,
            z_min: -0.125,
            z_max: 0.125,
        };
        assert_eq!(dt_limit(&b, 1.0), f64::INFINITY);
        assert_eq!(dt_limit(&ring(), 0.0), f64::INFINITY);
        assert!((dt_limit(&ring(), 0.01) - WALL_DT_FRACTION * 0.0625 / 0.01).abs() < 1e-15);
        let x = Vector::<3>::new(0.1, 0.0, 0.0);
        assert_eq!(
            spill_ratio(&b, &[x], &[x], &[0, 1], &[0], &[1.0], &[0.1]),
            0.0
        );
    }

    /// The volume bound: untouched (bitwise) at or below the capacity and without one; above
    /// it without a runaway MP, one common factor (ratios kept); with a runaway, the runaway
    /// gives up the excess first, down to the runaway limit, and the rest is scaled.
    #[test]
    fn volumes_above_the_container_are_cut_at_a_runaway_then_scaled() {
        let sum = |v: &[f64]| v.iter().sum::<f64>();
        let untouched = VolumeCap {
            clipped: 0,
            factor: 1.0,
        };
        // No runaway (largest specific volume 3x the median): the common factor.
        let m = [1.0, 2.0, 1.0];
        let mut v = vec![0.1, 0.2, 0.3];
        assert_eq!(cap_volumes(0.6 + 1e-9, &m, &mut v), untouched);
        assert_eq!(v, [0.1, 0.2, 0.3]);
        assert_eq!(cap_volumes(f64::INFINITY, &m, &mut v), untouched);
        assert_eq!(v, [0.1, 0.2, 0.3]);
        let c = cap_volumes(0.3, &m, &mut v);
        assert_eq!(c.clipped, 0);
        assert!((c.factor - 0.5).abs() < 1e-15, "{c:?}");
        assert!((sum(&v) - 0.3).abs() < 1e-15);
        assert!((v[2] / v[0] - 3.0).abs() < 1e-14, "ratios kept: {v:?}");
        // A runaway of 100x the median specific volume (0.1): cutting it to the limit (1.0)
        // would leave 1.3, under the capacity 1.5, so it is cut only to the floor 1.2 that gives
        // the capacity exactly, and the others keep their volumes bit for bit.
        let m = [1.0, 1.0, 1.0, 1.0];
        let mut v = vec![0.1, 0.1, 0.1, 10.0];
        let c = cap_volumes(1.5, &m, &mut v);
        assert_eq!(c.clipped, 1);
        assert!((c.factor - 1.0).abs() < 1e-15, "{c:?}");
        assert_eq!(&v[..3], &[0.1, 0.1, 0.1]);
        assert!((v[3] - 1.2).abs() < 1e-15, "{v:?}");
        // Tighter: the runaway is cut to the limit, 1.0 (its density a tenth of the median
        // MP's), and the remaining 1.3 is scaled to 0.65 by one factor.
        let mut v = vec![0.1, 0.1, 0.1, 10.0];
        let c = cap_volumes(0.65, &m, &mut v);
        assert_eq!(c.clipped, 1);
        assert!((c.factor - 0.5).abs() < 1e-15, "{c:?}");
        assert!((sum(&v) - 0.65).abs() < 1e-15, "{v:?}");
        assert!((v[3] / v[2] - 10.0).abs() < 1e-12, "{v:?}");
        // Masses count: the same volumes, but the last MP is also 100x heavier, so it is
        // not a runaway (the same specific volume as the others).
        let m = [1.0, 1.0, 1.0, 100.0];
        let mut v = vec![0.1, 0.1, 0.1, 10.0];
        let c = cap_volumes(5.15, &m, &mut v);
        assert_eq!(c.clipped, 0);
        assert!((c.factor - 0.5).abs() < 1e-15, "{c:?}");
    }

    /// The density bound: a collapsed MP (density above twice the initial one) gets the
    /// volume of that density, the others keep theirs bit for bit; at the bound nothing moves.
    #[test]
    fn a_collapsed_mp_is_raised_to_the_density_bound() {
        let m = [1.0, 1.0, 2.0];
        let mut v = vec![1.0, 1e-9, 1.0];
        assert_eq!(bound_densities(1.0, &m, &mut v), 1);
        assert_eq!(v, [1.0, 0.5, 1.0]);
        assert_eq!(
            bound_densities(1.0, &m, &mut v),
            0,
            "at the bound: untouched"
        );
        assert_eq!(v, [1.0, 0.5, 1.0]);
        assert_eq!(bound_densities(f64::INFINITY, &m, &mut v), 0);
    }

    /// The walls stage applies both bounds to the solver's own state: in a disc that its mesh
    /// fills, one MP made to collapse and one made to run away (as in the long runs of
    /// docs/numerics.md) are raised to the density bound and cut to the runaway limit, then
    /// every volume is scaled by one factor to the container's; masses do not move.
    #[test]
    fn the_walls_stage_bounds_a_collapsed_and_a_runaway_mp() {
        use crate::mesh::{BallMesh, ball};
        use crate::solver::{Advection, Settings, Setup};
        let disc = ball::<2>(
            Vector::<2>::zeros(),
            1.0,
            &BallMesh::Uniform { spacing: 0.2 },
            1,
        )
        .unwrap();
        // Through the outermost node (a relative 1e-9 for its rounding).
        let radius = disc.nodes.iter().map(|x| x.norm()).fold(0.0, f64::max) * (1.0 + 1e-9);
        let mut s = Solver::new(Setup {
            discretisation: disc,
            density: 1.0,
            kappa: 0.0,
            container: Container::Ball {
                center: Vector::<2>::zeros(),
                radius,
            },
            advection: Advection::None,
            settings: Settings::default(),
        })
        .unwrap();
        let capacity = s.container.volume();
        let masses = s.masses.clone();
        let n = s.volumes.len();
        assert!(n > 20, "{n} MPs");
        s.volumes[0] *= 1e-9;
        s.volumes[1] *= 1e4;
        let before = s.volumes.clone();
        after_step(&mut s, None);
        assert_eq!(s.masses, masses);
        // One common factor on all the others (ratios kept to rounding), a little below 1:
        // the runaway's excess over the limit went first.
        let f = s.volumes[2] / before[2];
        assert!(f > 0.5 && f < 1.0, "factor {f}");
        for (j, (v, v0)) in s.volumes.iter().zip(&before).enumerate().skip(2) {
            assert!((v / v0 / f - 1.0).abs() < 1e-14, "MP {j}");
        }
        // The collapsed MP: at twice the initial density, then scaled with the rest.
        assert!((masses[0] / s.volumes[0] * f / MAX_DENSITY_RATIO - 1.0).abs() < 1e-12);
        // The runaway: at the limit, RUNAWAY_VOLUME_RATIO times the median specific volume
        // (the common factor keeps the ratio).
        let mut u: Vec<f64> = s.volumes.iter().zip(&masses).map(|(v, m)| v / m).collect();
        let u1 = u[1];
        u.sort_by(f64::total_cmp);
        assert!(
            (u1 / u[n / 2] / RUNAWAY_VOLUME_RATIO - 1.0).abs() < 1e-12,
            "u1 {u1}"
        );
        // The sum is the container's (to the rounding of sums of n terms).
        let total: f64 = s.volumes.iter().sum();
        assert!(
            (total / capacity - 1.0).abs() < 1e-12,
            "{total} vs {capacity}"
        );
    }

    #[test]
    fn fitting_moves_only_near_nodes() {
        let c = ring();
        let mut xs = vec![
            Vector::<3>::new(0.375, 0.0, 0.0),
            Vector::<3>::new(0.5 + 1e-4, 0.0, 0.0),
        ];
        assert_eq!(fit_initial_nodes(&c, &mut xs, 1e-3), Ok(1));
        assert!(c.contains(&xs[1]));
        let mut far = vec![Vector::<3>::new(0.6, 0.0, 0.0)];
        let e = fit_initial_nodes(&c, &mut far, 1e-3).unwrap_err();
        assert_eq!(e.0, 0);
        assert!((e.1 - 0.1).abs() < 1e-12);
    }
}
