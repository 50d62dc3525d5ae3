//! The messages the node and the headless bag publish, built from a step report, a tick and a
//! snapshot: `otm_msgs/SolverStatus` and the `sensor_msgs/PointCloud2` clouds. No DDS here: the
//! headless runner builds its bag's messages with these and never imports the node.

use super::tick_loop::{Snapshot, TickOutput};
use crate::msgs::sim_srv::simulation_state;
use crate::msgs::{CloudError, Header, PointCloud2, SolverStatus, Time};

/// The node's `~/status`: the tick's step report with the tick's timing.
pub fn node_status(out: &TickOutput, frame_id: &str, accuracy: &str) -> SolverStatus {
    SolverStatus {
        substeps: out.substeps,
        step_wall_time: out.step_wall,
        real_time_factor: out.achieved_rtf,
        tick_rate: out.achieved_rate_hz,
        short_ticks: out.short_ticks,
        late_ticks: out.late_ticks,
        paused: out.state != simulation_state::PLAYING,
        ..solver_status(&out.summary, frame_id, accuracy)
    }
}

/// The `otm_msgs/SolverStatus` of a step report (the headless bag's; the node's through
/// [`node_status`]): the timing fields are 0 / false, as for a run without ticks.
pub fn solver_status(
    r: &crate::solver::StepReport,
    frame_id: &str,
    accuracy: &str,
) -> SolverStatus {
    SolverStatus {
        header: Header {
            stamp: Time::from_seconds(r.time),
            frame_id: frame_id.to_owned(),
        },
        sim_time: r.time,
        step: r.step,
        dt: r.dt,
        dt_limit_diffusive: r.dt_limit_diffusive,
        dt_limit_advective: r.dt_limit_advective,
        dt_limit_displacement: r.dt_limit_displacement,
        dt_limit_wall: r.dt_limit_wall,
        dt_limited_by: r.dt_limited_by.as_str().to_owned(),
        kappa: r.kappa,
        node_count: r.node_count as u64,
        point_count: r.point_count as u64,
        total_mass: r.total_mass,
        mass_injected: r.mass_injected,
        mass_removed: r.mass_removed,
        mass_decayed: r.mass_decayed,
        mass_drift: r.mass_drift,
        mean_density: r.mean_density,
        occupied_volume: r.occupied_volume,
        max_node_radius: r.max_node_radius,
        second_moment: r.second_moment,
        min_det_f: r.min_det_f,
        newton_iterations_max: r.newton_iterations_max,
        newton_fallbacks: r.newton_fallbacks,
        neighbourhood_growths: r.neighborhood_growths,
        failed_solves: u32::try_from(r.failed_solves).unwrap_or(u32::MAX),
        rebuilds: r.rebuilds,
        rejected_steps: r.rejected_steps,
        under_resolved: r.under_resolved,
        spill_ratio: r.spill_ratio,
        spill_measured: r.spill_measured,
        nodes_projected: r.nodes_projected,
        points_projected: r.points_projected,
        accuracy: accuracy.to_owned(),
        ..SolverStatus::default()
    }
}

/// The PointCloud2 of a snapshot's material points: x y z density volume mass, FLOAT32. `Err`
/// for a snapshot whose columns differ in length (never one of the solver's: its columns come
/// from one state) or too large for the message's `uint32` fields; the caller reports it.
pub fn points_cloud(snapshot: &Snapshot, frame_id: &str) -> Result<PointCloud2, CloudError> {
    points_cloud_subset(snapshot, frame_id, 1, None)
}

/// The decimation stride for `publish.max_points`: every `k`-th material point, `k = ceil(n /
/// max_points)`, so that at most `max_points` of the `n` are published; 1 (all) when
/// `max_points` is 0 (no limit) or `n <= max_points`.
pub fn decimation_stride(n: usize, max_points: usize) -> usize {
    if max_points == 0 || n <= max_points {
        1
    } else {
        n.div_ceil(max_points)
    }
}

/// The material points a cloud with decimation stride `stride` carries: indices `0, k, 2k, ...`
/// below `n` (`ceil(n / k)` of them). Deterministic (the same `n` and `k` give the same rows
/// every tick, so a viewer's points do not flicker) and spread evenly over the solver's MP order,
/// which follows the scene's lattice: the subset covers the body uniformly, each point with its
/// own values (nothing averaged).
pub fn subset_indices(n: usize, stride: usize) -> impl Iterator<Item = usize> {
    (0..n).step_by(stride.max(1))
}

/// The PointCloud2 of every `stride`-th material point of a snapshot (see [`subset_indices`];
/// 1: all): x y z density volume mass, FLOAT32, each row the MP's own values, and with
/// `smoothed = Some(k)` (`publish.density_smoothed`) a seventh field `density_smoothed` after
/// them: [`smoothed_densities`] with `k` neighbours, fitted over all MPs and evaluated at the
/// published ones. `Err` as [`points_cloud`].
pub fn points_cloud_subset(
    snapshot: &Snapshot,
    frame_id: &str,
    stride: usize,
    smoothed: Option<usize>,
) -> Result<PointCloud2, CloudError> {
    points_cloud_with(snapshot, frame_id, stride, smoothed.map(Smoothed::Fit))
}

/// Where a cloud's `density_smoothed` field comes from.
#[derive(Clone, Copy, Debug)]
pub enum Smoothed<'a> {
    /// Fit with this many neighbours, at the published MPs.
    Fit(usize),
    /// Already fitted, one value per MP of the snapshot (the node's: the simulation thread
    /// computes it with the snapshot); the published MPs' are taken.
    Given(&'a [f64]),
}

/// [`points_cloud_subset`] with the smoothed density fitted here or given.
pub fn points_cloud_with(
    snapshot: &Snapshot,
    frame_id: &str,
    stride: usize,
    smoothed: Option<Smoothed<'_>>,
) -> Result<PointCloud2, CloudError> {
    let n = snapshot.points.len();
    // All MPs: the snapshot's own columns, no copy (a column of another length is passed as it
    // is, for `from_columns` to refuse).
    fn pick(v: &[f64], n: usize, stride: usize) -> std::borrow::Cow<'_, [f64]> {
        if stride <= 1 || v.len() != n {
            std::borrow::Cow::Borrowed(v)
        } else {
            subset_indices(n, stride).map(|i| v[i]).collect()
        }
    }
    let col = |k: usize| {
        subset_indices(n, stride)
            .map(|i| snapshot.points[i][k])
            .collect::<Vec<f64>>()
    };
    let (x, y, z) = (col(0), col(1), col(2));
    let density = pick(&snapshot.densities, n, stride);
    let volume = pick(&snapshot.volumes, n, stride);
    let mass = pick(&snapshot.masses, n, stride);
    let mut columns: Vec<(&str, &[f64])> = vec![
        ("x", &x),
        ("y", &y),
        ("z", &z),
        ("density", &density),
        ("volume", &volume),
        ("mass", &mass),
    ];
    // Columns of unequal length: no fit (from_columns names the short column, which comes
    // before this one).
    let smooth = match smoothed {
        Some(Smoothed::Fit(k)) if snapshot.masses.len() == n && snapshot.volumes.len() == n => {
            let at: Vec<usize> = subset_indices(n, stride).collect();
            smoothed_densities(snapshot, k, &at).into()
        }
        Some(Smoothed::Given(v)) => pick(v, n, stride),
        _ => Vec::new().into(),
    };
    if smoothed.is_some() {
        columns.push((DENSITY_SMOOTHED, &smooth));
    }
    PointCloud2::from_columns(
        Header {
            stamp: Time::from_seconds(snapshot.time),
            frame_id: frame_id.to_owned(),
        },
        &columns,
    )
}

/// `publish.density_smoothed`: the neighbours of the cloud's `density_smoothed` fit
/// (`publish.density_smoothed_neighbors`), `None` when off. The node reads it at every cloud (a
/// change applies at the next one); the headless runner once, for its bag.
pub fn density_smoothed(params: &crate::config::model::ParamStore) -> Option<usize> {
    params.boolean("publish.density_smoothed").then(|| {
        usize::try_from(params.integer("publish.density_smoothed_neighbors"))
            .unwrap_or(crate::solver::smoothing::DEFAULT_NEIGHBORS)
    })
}

/// The name of the cloud's optional smoothed-density field.
pub const DENSITY_SMOOTHED: &str = "density_smoothed";

/// The smoothed density ([`crate::solver::smoothing`]: a quadratic weighted least-squares fit of
/// `m_q / v_q` over the `k` nearest MPs) at the snapshot's MPs `at`, fitted over all its MPs.
/// A snapshot carries 3-D positions with z = 0 in 2-D: one whose z are all 0 is fitted in the
/// plane (6 coefficients), any other in space (10). (A 3-D scene with every MP at z = 0 is
/// planar, and the fit in its plane is the only one it has.)
///
/// # Panics
/// If the masses or volumes are not one per point.
pub fn smoothed_densities(snapshot: &Snapshot, k: usize, at: &[usize]) -> Vec<f64> {
    use crate::solver::smoothing::smoothed_density;
    let (m, v) = (&snapshot.masses, &snapshot.volumes);
    if snapshot.points.iter().all(|p| p[2] == 0.0) {
        let xy: Vec<[f64; 2]> = snapshot.points.iter().map(|p| [p[0], p[1]]).collect();
        smoothed_density(&xy, m, v, k, at)
    } else {
        smoothed_density(&snapshot.points, m, v, k, at)
    }
}

/// The PointCloud2 of a snapshot's nodes: x y z, FLOAT32. `Err` only for more nodes than the
/// message's `uint32` fields hold.
pub fn nodes_cloud(snapshot: &Snapshot, frame_id: &str) -> Result<PointCloud2, CloudError> {
    let col = |k: usize| snapshot.nodes.iter().map(|p| p[k]).collect::<Vec<f64>>();
    let (x, y, z) = (col(0), col(1), col(2));
    PointCloud2::from_columns(
        Header {
            stamp: Time::from_seconds(snapshot.time),
            frame_id: frame_id.to_owned(),
        },
        &[("x", &x), ("y", &y), ("z", &z)],
    )
}

#[cfg(test)]
#[path = "messages_tests.rs"]
mod tests;
