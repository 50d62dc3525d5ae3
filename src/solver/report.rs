//! What a step tells its caller: the step report (diagnostics, status message, CSV time series).

/// Wall-clock seconds spent in each stage of the last step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Advection by the exact flow map \[s\].
    pub advection: f64,
    /// Neighbour-list rebuilds and nearest-node distances \[s\].
    pub neighbors: f64,
    /// Max-ent shape functions at the MPs \[s\].
    pub shape_functions: f64,
    /// Lumped mass, flux and nodal velocities \[s\].
    pub fluxes: f64,
    /// Node move, projection, MP positions, deformation gradients and volumes \[s\].
    pub update: f64,
}

/// Which bound set the time step of the last step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DtLimit {
    /// No step yet, or a step with nothing to bound it.
    #[default]
    None,
    /// The end of the interval asked for (a tick, a snapshot time).
    Interval,
    /// The diffusive limit `c h^2 / kappa` (eq. 46).
    Diffusive,
    /// The nodal displacement limit.
    Displacement,
    /// The advective Courant limit.
    Advective,
    /// The concave-wall limit `kappa dt <= 0.01 R^2` (eq. 48, `solver::walls`): handled by
    /// substepping, **not** a sign of under-resolution.
    Wall,
    /// A shorter step after a rejected attempt (an MP would have inverted).
    Rejection,
}

impl DtLimit {
    /// Lower-case name (CSV, diagnostics).
    pub fn as_str(self) -> &'static str {
        match self {
            DtLimit::None => "none",
            DtLimit::Interval => "interval",
            DtLimit::Diffusive => "diffusive",
            DtLimit::Displacement => "displacement",
            DtLimit::Advective => "advective",
            DtLimit::Wall => "wall",
            DtLimit::Rejection => "rejection",
        }
    }
}

/// The state of the solver after a step. Counts are cumulative since construction.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepReport {
    /// Simulation time \[s\].
    pub time: f64,
    /// Steps taken.
    pub step: u64,
    /// Time step of the last step \[s\] (0 before the first).
    pub dt: f64,
    /// Diffusive limit `c h_min^2 / kappa` \[s\] (infinite without diffusion).
    pub dt_limit_diffusive: f64,
    /// Advective Courant limit \[s\] (infinite when it does not apply).
    pub dt_limit_advective: f64,
    /// Nodal displacement limit \[s\] (infinite without diffusion).
    pub dt_limit_displacement: f64,
    /// Concave-wall limit of eq. 48 \[s\] (infinite without a concave wall or diffusion).
    pub dt_limit_wall: f64,
    /// The bound that set the last step's dt.
    pub dt_limited_by: DtLimit,
    /// Smallest distance between two mass-carrying nodes \[m\] (eq. 46's Delta x).
    /// NaN unless asked for (`Solver::set_report_node_spacing`): a per-node search that the step
    /// itself does not need on most scenes.
    pub h_min: f64,
    /// Smallest max-ent support spacing h_p over the MPs \[m\] (the length of the diffusive limit).
    pub h_support_min: f64,
    /// Diffusivity [m^2/s].
    pub kappa: f64,
    /// Nodes.
    pub node_count: usize,
    /// Material points.
    pub point_count: usize,
    /// Total mass `sum m_p` \[kg\].
    pub total_mass: f64,
    /// Mass injected since the initial state \[kg\] (cumulative; 0: no sources exist yet).
    pub mass_injected: f64,
    /// Mass removed since the initial state \[kg\] (cumulative; 0: no outlets or absorbing
    /// boundaries exist yet).
    pub mass_removed: f64,
    /// Mass decayed since the initial state \[kg\] (cumulative, summed from each MP's loss).
    pub mass_decayed: f64,
    /// The ledger's residual `|M0 + injected - removed - decayed - M| / (M0 + injected)`
    /// (compensated sums; 0 without decay, round-off with it: `solver::ledger`).
    pub mass_drift: f64,
    /// The largest `mass_drift` since the initial state or the last reset.
    pub mass_drift_max: f64,
    /// The decay rate lambda in force [1/s].
    pub decay_rate: f64,
    /// MPs retired by decay (mass underflowed to 0; cumulative; they stay with mass 0).
    pub points_retired: u64,
    /// Average density `M / sum v_p` [kg/m^D].
    pub mean_density: f64,
    /// Volume occupied by the MPs, `sum v_p` [m^D] (a quadrature, not a tiling: docs/numerics.md#volumes).
    pub occupied_volume: f64,
    /// Volume enclosed by the initial mesh's boundary through the current nodes [m^D]: the
    /// region the material occupies (NaN without a mesh boundary). `occupied_volume` tracks it.
    pub enclosed_volume: f64,
    /// Largest node distance from the container centre \[m\].
    pub max_node_radius: f64,
    /// Largest MP distance from the container centre \[m\].
    pub max_point_radius: f64,
    /// Second moment `sum m_p |x_p - c|^2` about the container centre [kg m^2].
    pub second_moment: f64,
    /// Smallest `det F_p` of the last step (1 without diffusion).
    pub min_det_f: f64,
    /// Largest Newton iteration count of the last step.
    pub newton_iterations_max: u32,
    /// Mean Newton iterations per MP of the last step.
    pub newton_iterations_mean: f64,
    /// MPs whose shape functions needed the last-resort fallback (cumulative).
    pub newton_fallbacks: u64,
    /// MPs whose neighbourhood had to grow, or whose support had to widen, for Newton to
    /// converge (cumulative; `step/fallback.rs`).
    pub neighborhood_growths: u64,
    /// MPs whose first Newton solve failed in the last step, before the fallback fixed them
    /// (`step/fallback.rs`; each costs extra solves, so many of them make a slow step).
    pub failed_solves: usize,
    /// Neighbour-list rebuilds (cumulative).
    pub rebuilds: u64,
    /// Steps rejected (an MP would have inverted) and redone with a smaller dt (cumulative).
    pub rejected_steps: u64,
    /// Steps shortened by the displacement limit after the fact (cumulative).
    pub shortened_steps: u64,
    /// Node positions put back on the container wall (cumulative).
    pub nodes_projected: u64,
    /// MPs outside the container after the last step.
    pub points_outside: usize,
    /// MPs put back on the container wall after a step (cumulative; only possible at a concave
    /// wall or by rounding: see `solver::walls`).
    pub points_projected: u64,
    /// Largest distance an MP was moved back onto the wall in the last step \[m\].
    pub max_spill: f64,
    /// Largest predicted spill depth of the last step over the MPs near a concave wall, as a
    /// fraction of each MP's support spacing (dimensionless; `solver::walls::spill_ratio`): the
    /// worst case, with all of an MP's nodes pressed onto the wall.
    pub spill_ratio: f64,
    /// Largest distance an MP was actually put back onto the wall in the last step, as a
    /// fraction of that MP's support spacing h_p (dimensionless; `max_spill` over h_p).
    pub spill_measured: f64,
    /// Whether the discretisation under-resolves a concave wall: `spill_ratio` exceeds
    /// `solver::walls::MAX_SPILL_FRACTION` (eq. 47). A step cut by the wall's dt limit (eq. 48)
    /// is not under-resolved: substepping handles it; it shows in `dt_limited_by`.
    pub under_resolved: bool,
    /// Mean neighbours per MP.
    pub neighbors_mean: f64,
    /// Largest neighbourhood of an MP \[nodes\] (a widened one is capped at
    /// `step/fallback.rs` `MAX_FALLBACK_NEIGHBORS`).
    pub neighbors_max: usize,
    /// Stage times of the last step.
    pub stage_seconds: StageTimes,
    /// Space dimension D of the solver (2 or 3).
    pub dimension: usize,
}

/// What [`super::Solver::advance`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TickReport {
    /// Steps taken to cover the interval.
    pub substeps: u32,
    /// Wall-clock time spent \[s\].
    pub wall_seconds: f64,
}
