//! The numerical core: the OTM scheme of Fedeli, Pandolfi & Ortiz for advection-diffusion
//! (seed paper, Sec. 2.2-2.3, Algorithm 1). Knows nothing of ROS, files or YAML.
//!
//! Dimension-generic: `D = 2` or `D = 3` (scenes declare their dimension; 2-D scenes are solved
//! in 2-D). A [`Solver`] is built from a [`Setup`], [`Solver::step`]ped or
//! [`Solver::advance`]d, and read through its accessors and its [`StepReport`].
//!
//! State layout (one array per field, index = identity of the node or MP):
//!
//! ```text
//!   nodes:   [x_0, x_1, ..., x_{N-1}]        positions (m)
//!   points:  [x_0, x_1, ..., x_{M-1}]        MP positions (m)
//!   masses:  [m_0, ..., m_{M-1}]             constant (eq. 27); times exp(-lambda dt) per step
//!                                            with a decay rate (`ledger.rs`)
//!   volumes: [v_0, ..., v_{M-1}]             v_p *= det F_p every step; density = m_p / v_p
//!   mu:      [mu_0, ..., mu_{M-1}]           LME multipliers (scaled), the Newton warm start
//!   mu_prev: [mu_0, ..., mu_{M-1}]           the step before's, in the same frame and scale
//!   stretch: [F_0, ..., F_{M-1}]             deformation since the last neighbour rebuild
//! ```

pub mod advection;
pub mod any;
pub mod container;
mod error;
pub mod exact;
pub mod ledger;
pub mod max_ent;
pub mod metrics;
pub mod neighbors;
pub mod par;
mod report;
mod settings;
pub mod simd;
pub mod smoothing;
mod step;
mod types;
pub mod walls;

pub use any::{AnySolver, Snapshot};
pub use error::SolverError;
pub use report::{DtLimit, StageTimes, StepReport, TickReport};
pub use settings::{BetaSchedule, Integration, PRESETS, Scheme, Settings, VolumeUpdate};
pub use types::{Matrix, Vector, det};

use advection::Advection;
use container::Container;

/// The initial discretisation of a scene: nodes and material points (MPs).
///
/// Produced by [`crate::mesh`]: nodes at the vertices of a simplex mesh of the initial support,
/// MPs at the simplex barycentres with the simplex volume.
#[derive(Clone, Debug, Default)]
pub struct Discretisation<const D: usize> {
    /// Node positions \[m\].
    pub nodes: Vec<Vector<D>>,
    /// Material-point positions \[m\].
    pub points: Vec<Vector<D>>,
    /// Material-point volumes [m^D] (all > 0).
    pub volumes: Vec<f64>,
    /// The boundary of the initial mesh: facets (segments in 2-D, triangles in 3-D) through the
    /// nodes, flat with stride `D`, oriented outward. Nodes move with the material, so these
    /// facets through the moved nodes enclose the region the material occupies
    /// ([`Solver::enclosed_volume`]). Empty when the discretisation has no mesh.
    pub boundary: Vec<usize>,
}

/// Everything a solver is built from.
#[derive(Clone, Debug)]
pub struct Setup<const D: usize> {
    /// Nodes and MPs.
    pub discretisation: Discretisation<D>,
    /// Initial uniform density `rho0` [kg/m^D]: `m_p = rho0 v_p`.
    pub density: f64,
    /// Diffusivity [m^2/s], >= 0.
    pub kappa: f64,
    /// The domain.
    pub container: Container<D>,
    /// The advection field ([`Advection::None`] when the scene has none).
    pub advection: Advection<D>,
    /// Accuracy settings.
    pub settings: Settings,
}

/// The OTM solver for one scene.
pub struct Solver<const D: usize> {
    // --- state (see the module doc) ---
    nodes: Vec<Vector<D>>,
    points: Vec<Vector<D>>,
    masses: Vec<f64>,
    volumes: Vec<f64>,
    mu: Vec<Vector<D>>,
    /// The multipliers of the step before `mu`'s, carried to `mu`'s frame and spacing: with
    /// `mu` they extrapolate the next warm start (zeros: no history).
    mu_prev: Vec<Vector<D>>,
    stretch: Vec<Matrix<D>>,
    time: f64,
    // --- physics and settings ---
    kappa: f64,
    container: Container<D>,
    advection: Advection<D>,
    settings: Settings,
    // --- derived, rebuilt as needed ---
    work: step::Work<D>,
    /// The instruction sets of the kernels, detected once, here (`simd/mod.rs`).
    isa: simd::Isa,
    initial: Discretisation<D>,
    density0: f64,
    /// The decay rate lambda [1/s] (0: no decay stage runs).
    decay_rate: f64,
    /// What entered, left and decayed since the initial state (`ledger.rs`).
    ledger: ledger::Ledger,
    report: StepReport,
    pool: std::sync::Arc<rayon::ThreadPool>,
    interrupt: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl<const D: usize> Solver<D> {
    /// Validates the setup and builds the solver. Nothing runs on invalid input.
    pub fn new(setup: Setup<D>) -> Result<Self, SolverError> {
        assert!(D == 2 || D == 3, "the solver is 2-D or 3-D");
        setup.settings.validate()?;
        check_kappa(setup.kappa)?;
        if !(setup.density.is_finite() && setup.density > 0.0) {
            return Err(SolverError::InvalidSetting {
                name: "density",
                value: setup.density,
                limit: "must be finite and > 0",
            });
        }
        setup.container.validate()?;
        setup.advection.validate()?;
        let d = &setup.discretisation;
        if d.points.is_empty() {
            return Err(SolverError::InvalidDiscretisation(
                "no material points (empty region)".into(),
            ));
        }
        if d.points.len() != d.volumes.len() {
            return Err(SolverError::InvalidDiscretisation(format!(
                "{} points but {} volumes",
                d.points.len(),
                d.volumes.len()
            )));
        }
        if setup.kappa > 0.0 && d.nodes.len() < D + 1 {
            return Err(SolverError::InvalidDiscretisation(format!(
                "{} nodes: diffusion needs at least {} to enclose a point",
                d.nodes.len(),
                D + 1
            )));
        }
        if let Some(i) = d
            .nodes
            .iter()
            .position(|x| x.iter().any(|c| !c.is_finite()))
        {
            return Err(SolverError::InvalidDiscretisation(format!(
                "node {i} has a non-finite coordinate"
            )));
        }
        if let Some(i) = d
            .points
            .iter()
            .position(|x| x.iter().any(|c| !c.is_finite()))
        {
            return Err(SolverError::InvalidDiscretisation(format!(
                "material point {i} has a non-finite coordinate"
            )));
        }
        if let Some(i) = d.volumes.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(SolverError::InvalidDiscretisation(format!(
                "material point {i} has volume {} (must be finite and > 0)",
                d.volumes[i]
            )));
        }
        if let Some(i) = d.nodes.iter().position(|x| !setup.container.contains(x)) {
            return Err(SolverError::InvalidDiscretisation(format!(
                "node {i} at {:?} lies outside the container",
                d.nodes[i].as_slice()
            )));
        }
        let pool = build_pool(setup.settings.threads)?;
        let masses: Vec<f64> = d.volumes.iter().map(|v| setup.density * v).collect();
        let ledger = ledger::Ledger::new(&masses);
        let m = d.points.len();
        let mut s = Self {
            nodes: d.nodes.clone(),
            points: d.points.clone(),
            masses,
            volumes: d.volumes.clone(),
            mu: vec![Vector::<D>::zeros(); m],
            mu_prev: vec![Vector::<D>::zeros(); m],
            stretch: vec![Matrix::<D>::identity(); m],
            time: 0.0,
            kappa: setup.kappa,
            container: setup.container,
            advection: setup.advection,
            settings: setup.settings,
            work: step::Work::default(),
            isa: simd::Isa::detect(),
            initial: setup.discretisation,
            density0: setup.density,
            decay_rate: 0.0,
            ledger,
            report: StepReport::default(),
            pool,
            interrupt: Default::default(),
        };
        s.refresh_report();
        Ok(s)
    }

    /// Simulation time \[s\].
    pub fn time(&self) -> f64 {
        self.time
    }
    /// Node positions \[m\].
    pub fn nodes(&self) -> &[Vector<D>] {
        &self.nodes
    }
    /// MP positions \[m\].
    pub fn points(&self) -> &[Vector<D>] {
        &self.points
    }
    /// MP masses \[kg\] (constant without decay; each times `exp(-lambda dt)` per step with
    /// a decay rate lambda, [`Self::set_decay_rate`]).
    pub fn masses(&self) -> &[f64] {
        &self.masses
    }
    /// MP volumes [m^D].
    pub fn volumes(&self) -> &[f64] {
        &self.volumes
    }
    /// MP densities `m_p / v_p` [kg/m^D].
    pub fn densities(&self) -> Vec<f64> {
        self.masses
            .iter()
            .zip(&self.volumes)
            .map(|(m, v)| m / v)
            .collect()
    }
    /// The volume enclosed by the boundary of the initial mesh through the current nodes
    /// [m^D] ([`Discretisation::boundary`]): the volume the material occupies. `None` without a
    /// boundary.
    pub fn enclosed_volume(&self) -> Option<f64> {
        enclosed_volume(&self.nodes, &self.initial.boundary)
    }
    /// Diffusivity [m^2/s].
    pub fn kappa(&self) -> f64 {
        self.kappa
    }
    /// The container.
    pub fn container(&self) -> &Container<D> {
        &self.container
    }
    /// The advection field.
    pub fn advection(&self) -> &Advection<D> {
        &self.advection
    }
    /// The settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }
    /// The report of the last step (of the initial state before the first).
    pub fn report(&self) -> &StepReport {
        &self.report
    }
    /// Shape functions at the MPs from the last diffusive step: per MP `p`, the node indices
    /// and the values and gradients of `N_a(x_p)` (for tests and studies).
    pub fn shape_functions(&self, p: usize) -> (&[u32], &[f64], &[Vector<D>]) {
        self.work.shape_functions(p)
    }
    /// Whether each step's report carries `h_min`, the smallest nearest-node distance of the
    /// mass-carrying nodes (a diagnostic: a per-node search that the step itself needs only for a
    /// non-rigid field or the `diffusion` width schedule). Off by default (`h_min` NaN);
    /// `otm_sim headless --diagnostics-csv` turns it on.
    pub fn set_report_node_spacing(&mut self, on: bool) {
        self.work.report_spacing = on;
    }
    /// Lumped nodal masses and nodal fluxes from the last diffusive step.
    pub fn nodal_mass_and_flux(&self) -> (&[f64], &[Vector<D>]) {
        (&self.work.nodal_mass, &self.work.flux)
    }

    /// Sets the diffusivity [m^2/s] (>= 0, finite); applies at the next step.
    pub fn set_kappa(&mut self, kappa: f64) -> Result<(), SolverError> {
        check_kappa(kappa)?;
        if kappa > 0.0 && self.nodes.len() < D + 1 {
            return Err(SolverError::InvalidDiscretisation(format!(
                "{} nodes: diffusion needs at least {}",
                self.nodes.len(),
                D + 1
            )));
        }
        self.kappa = kappa;
        self.report.kappa = kappa;
        Ok(())
    }
    /// The decay rate lambda [1/s] (0: none).
    pub fn decay_rate(&self) -> f64 {
        self.decay_rate
    }
    /// The mass ledger since the initial state or the last reset.
    pub fn ledger(&self) -> &ledger::Ledger {
        &self.ledger
    }
    /// Sets the decay rate lambda [1/s] (finite, >= 0); applies at the next step: after each
    /// step of length dt every MP mass is multiplied by `exp(-lambda dt)` (a mass that falls
    /// below `f64::MIN_POSITIVE` is retired: 0, all of it counted as decayed). 0 runs no decay
    /// stage at all.
    pub fn set_decay_rate(&mut self, lambda: f64) -> Result<(), SolverError> {
        check_decay_rate(lambda)?;
        self.decay_rate = lambda;
        self.report.decay_rate = lambda;
        Ok(())
    }
    /// Sets the advection field; applies at the next step.
    pub fn set_advection(&mut self, advection: Advection<D>) -> Result<(), SolverError> {
        advection.validate()?;
        self.advection = advection;
        Ok(())
    }
    /// Replaces the settings; applies at the next step.
    pub fn set_settings(&mut self, settings: Settings) -> Result<(), SolverError> {
        settings.validate()?;
        if settings.threads != self.settings.threads {
            self.pool = build_pool(settings.threads)?;
        }
        // Shape-function caches depend on gamma and the tolerances: rebuild at the next step.
        self.work.invalidate();
        self.settings = settings;
        Ok(())
    }
    /// Back to the initial state (same physics and settings).
    pub fn reset(&mut self) {
        let d = &self.initial;
        self.nodes = d.nodes.clone();
        self.points = d.points.clone();
        self.volumes = d.volumes.clone();
        self.masses = d.volumes.iter().map(|v| self.density0 * v).collect();
        self.ledger = ledger::Ledger::new(&self.masses);
        self.mu = vec![Vector::<D>::zeros(); self.points.len()];
        self.mu_prev = vec![Vector::<D>::zeros(); self.points.len()];
        self.stretch = vec![Matrix::<D>::identity(); self.points.len()];
        self.time = 0.0;
        self.work = step::Work::default();
        self.report = StepReport::default();
        self.refresh_report();
    }

    /// Advances the simulation time by exactly `duration` \[s\] with as many steps as stability
    /// needs.
    pub fn advance(&mut self, duration: f64) -> Result<TickReport, SolverError> {
        if !(duration.is_finite() && duration >= 0.0) {
            return Err(SolverError::InvalidSetting {
                name: "duration",
                value: duration,
                limit: "must be finite and >= 0",
            });
        }
        let start = std::time::Instant::now();
        let target = self.time + duration;
        let mut substeps = 0;
        while self.time < target {
            self.step_until(target)?;
            substeps += 1;
        }
        Ok(TickReport {
            substeps,
            wall_seconds: start.elapsed().as_secs_f64(),
        })
    }

    /// A flag that, once set (from any thread), abandons the step in progress and every later
    /// one with [`SolverError::Interrupted`] until it is cleared. The step is abandoned at its
    /// next stage boundary (or its next failed MP in the shape-function fallback), before its
    /// commit: the state stays that of the last completed step. For a prompt shutdown while a
    /// long step runs.
    pub fn interrupt_handle(&self) -> std::sync::Arc<std::sync::atomic::AtomicBool> {
        std::sync::Arc::clone(&self.interrupt)
    }

    /// Makes `flag` this solver's interrupt flag ([`Self::interrupt_handle`]): one flag can then
    /// stop whichever solver a thread is running.
    pub fn set_interrupt_handle(&mut self, flag: std::sync::Arc<std::sync::atomic::AtomicBool>) {
        self.interrupt = flag;
    }

    /// One step of the largest stable size.
    pub fn step(&mut self) -> Result<&StepReport, SolverError> {
        self.step_until(f64::INFINITY)?;
        Ok(&self.report)
    }

    /// One step, not past `t_max`.
    pub fn step_until(&mut self, t_max: f64) -> Result<&StepReport, SolverError> {
        let pool = std::sync::Arc::clone(&self.pool);
        let t0 = self.time;
        pool.install(|| step::step(self, t_max))?;
        let dt = self.time - t0;
        if self.decay_rate > 0.0 && dt > 0.0 {
            // The decay stage (`ledger.rs`): one factor per committed step, the same for every
            // MP. The scheme is linear in the masses (velocities f_a / M_a, volumes by det F),
            // so this commutes with the step: docs/numerics.md, "Decay and the mass ledger".
            let (lost, retired) = ledger::decay(&mut self.masses, (-self.decay_rate * dt).exp());
            self.ledger.decayed.add_sum(&lost);
            self.report.points_retired += retired;
        }
        self.refresh_report();
        Ok(&self.report)
    }

    /// Recomputes the state-derived report fields.
    fn refresh_report(&mut self) {
        let c = self.container.center();
        let r = &mut self.report;
        r.time = self.time;
        r.dimension = D;
        r.kappa = self.kappa;
        r.node_count = self.nodes.len();
        r.point_count = self.points.len();
        // Sequential sums in index order: bitwise reproducible.
        r.total_mass = self.masses.iter().sum();
        r.mass_injected = self.ledger.injected.total();
        r.mass_removed = self.ledger.removed.total();
        r.mass_decayed = self.ledger.decayed.total();
        r.mass_drift = self.ledger.residual(&self.masses);
        // A NaN residual sticks (it is not below anything).
        if r.mass_drift.is_nan() || r.mass_drift > r.mass_drift_max {
            r.mass_drift_max = r.mass_drift;
        }
        r.decay_rate = self.decay_rate;
        r.occupied_volume = self.volumes.iter().sum();
        r.enclosed_volume =
            enclosed_volume(&self.nodes, &self.initial.boundary).unwrap_or(f64::NAN);
        r.mean_density = r.total_mass / r.occupied_volume;
        r.max_node_radius = self
            .nodes
            .iter()
            .map(|x| (x - c).norm())
            .fold(0.0, f64::max);
        r.max_point_radius = self
            .points
            .iter()
            .map(|x| (x - c).norm())
            .fold(0.0, f64::max);
        r.second_moment = self
            .points
            .iter()
            .zip(&self.masses)
            .map(|(x, m)| m * (x - c).norm_squared())
            .sum();
        r.points_outside = self
            .points
            .iter()
            .filter(|x| !self.container.contains(x))
            .count();
        if r.step == 0 {
            r.min_det_f = 1.0;
            r.dt_limit_diffusive = f64::INFINITY;
            r.dt_limit_advective = f64::INFINITY;
            r.dt_limit_displacement = f64::INFINITY;
            r.dt_limit_wall = f64::INFINITY;
        }
    }
}

fn check_kappa(kappa: f64) -> Result<(), SolverError> {
    if kappa.is_finite() && kappa >= 0.0 {
        Ok(())
    } else {
        Err(SolverError::InvalidSetting {
            name: "kappa",
            value: kappa,
            limit: "must be finite and >= 0 [m^2/s]",
        })
    }
}

/// The check of [`Solver::set_decay_rate`]: finite and >= 0.
pub fn check_decay_rate(lambda: f64) -> Result<(), SolverError> {
    if lambda.is_finite() && lambda >= 0.0 {
        Ok(())
    } else {
        Err(SolverError::InvalidSetting {
            name: "decay_rate",
            value: lambda,
            limit: "must be finite and >= 0 [1/s]",
        })
    }
}

fn build_pool(threads: usize) -> Result<std::sync::Arc<rayon::ThreadPool>, SolverError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("otm-solver-{i}"))
        .build()
        .map(std::sync::Arc::new)
        .map_err(|e| SolverError::ThreadPool(e.to_string()))
}

/// The volume enclosed by the oriented `boundary` facets (stride `D`) through `nodes` [m^D]: the
/// sum of the signed simplices spanned by each facet and a reference point (the divergence
/// theorem; any reference point gives the same sum for a closed surface, the first node keeps
/// the round-off small). `None` for an empty boundary.
pub fn enclosed_volume<const D: usize>(nodes: &[Vector<D>], boundary: &[usize]) -> Option<f64> {
    if boundary.is_empty() {
        return None;
    }
    let o = nodes[boundary[0]];
    let v: f64 = boundary
        .chunks(D)
        .map(|f| {
            let m = Matrix::<D>::from_fn(|i, j| nodes[f[j]][i] - o[i]);
            det(&m)
        })
        .sum();
    Some(v / if D == 3 { 6.0 } else { 2.0 })
}
