//! The declaration table: every parameter of the node and the headless runner, once (name,
//! type, unit, range, bound, description, default, read-only, where it applies). Add a line in
//! [`declarations`] for a new parameter; a physics parameter also gets its arm in
//! [`super::physics::Physics`] (see docs/architecture.md).

use super::spec::{ParamSpec, ParamType};
use super::store::ParamStore;
use crate::config::params_file::ParamValue;
use crate::solver::{BetaSchedule, Integration, PRESETS, Scheme, Settings, VolumeUpdate};

/// The advection fields the swirl parameters apply to.
const SWIRL: &[&str] = &["swirl"];
/// The fields the rigid-motion parameters apply to.
const RIGID: &[&str] = &["rigid"];
/// The fields a centre applies to.
const CENTERED: &[&str] = &["rigid", "swirl"];

/// Every parameter, with its default, description (units) and limits.
///
/// `kappa`, `advection.*`, `accuracy` and `solver.*` start from the scene: both runners set them
/// from the scene before they apply parameter files and `-p` (see [`super::resolve`]).
pub fn declarations() -> Vec<ParamSpec> {
    let base = Settings::default();
    // The schedule's values when 'diffusion' is chosen (the default schedule is 'fixed').
    let diffusion = match BetaSchedule::DIFFUSION {
        BetaSchedule::Diffusion {
            width,
            gamma_max,
            first_dt,
        } => (width, gamma_max, first_dt),
        BetaSchedule::Fixed => unreachable!("DIFFUSION is a diffusion schedule"),
    };
    vec![
        ParamSpec::double(
            "kappa",
            0.0,
            "Diffusivity kappa [m^2/s]; the default comes from the scene. Applies at the next step.",
        )
        .float_range(0.0, 1.0e3)
        .unit("m^2/s")
        .physics(),
        ParamSpec::double(
            "decay_rate",
            0.0,
            "Decay rate lambda [1/s]: every material point's mass is multiplied by exp(-lambda dt) after each step (0: no decay); the default comes from the scene. Applies at the next step.",
        )
        .float_range(0.0, 1.0e6)
        .unit("1/s")
        .physics(),
        ParamSpec::string(
            "advection.type",
            "none",
            "Advection field: 'none', 'rigid' (v = w x (x - c) + u) or 'swirl' (LeVeque's reversing flow in the cube of side advection.scale at advection.center); the default comes from the scene.",
        )
        .choices(&["none", "rigid", "swirl"])
        .physics(),
        ParamSpec::vector(
            "advection.angular_velocity",
            &[0.0, 0.0, 0.0],
            "Angular velocity w of the advection field [rad/s] (x, y, z; 2-D scenes use z).",
        )
        .float_range(-1.0e4, 1.0e4)
        .unit("rad/s")
        .physics()
        .fields(RIGID),
        ParamSpec::vector(
            "advection.center",
            &[0.0, 0.0, 0.0],
            "Centre c of the rotation [m] (x, y, z).",
        )
        .float_range(-1.0e6, 1.0e6)
        .unit("m")
        .physics()
        .fields(CENTERED),
        ParamSpec::vector(
            "advection.velocity",
            &[0.0, 0.0, 0.0],
            "Uniform translation velocity u of the advection field [m/s] (x, y, z).",
        )
        .float_range(-1.0e6, 1.0e6)
        .unit("m/s")
        .physics()
        .fields(RIGID),
        ParamSpec::double(
            "advection.period",
            1.0,
            "Swirl: reversal period T [s]; the flow map over [0, T] is the identity.",
        )
        .float_range(1.0e-6, 1.0e9)
        .unit("s")
        .physics()
        .fields(SWIRL),
        ParamSpec::double(
            "advection.amplitude",
            1.0,
            "Swirl: rate [1/s]; the peak speed is amplitude * scale.",
        )
        .float_range(-1.0e6, 1.0e6)
        .unit("1/s")
        .physics()
        .fields(SWIRL),
        ParamSpec::double(
            "advection.scale",
            1.0,
            "Swirl: side of the swirl cube centred at advection.center [m].",
        )
        .float_range(1.0e-9, 1.0e9)
        .unit("m")
        .physics()
        .fields(SWIRL),
        ParamSpec::double(
            "rate_hz",
            30.0,
            "Tick rate [Hz]: each tick advances simulated time by real_time_factor / rate_hz and publishes.",
        )
        .float_range(0.1, 1000.0)
        .unit("Hz"),
        ParamSpec::double(
            "real_time_factor",
            1.0,
            "Simulated seconds per wall-clock second requested [1]; the achieved factor is on /diagnostics.",
        )
        .float_range(1.0e-6, 1.0e6)
        .unit("1"),
        ParamSpec::string(
            "accuracy",
            "balanced",
            "Accuracy preset of the solver: 'draft', 'balanced' or 'precise'. Setting it sets every solver.* parameter to the preset's value (the scene's solver overrides apply only at start-up); set solver.* afterwards to fine-tune.",
        )
        .choices(&PRESETS)
        .sets_also(preset_values)
        .physics(),
        ParamSpec::double(
            "solver.gamma",
            base.gamma,
            "Locality of the max-ent shape functions, beta = gamma / h^2 [1]. Applies at the next step.",
        )
        .float_range(0.1, 20.0)
        .unit("1")
        .physics(),
        ParamSpec::double(
            "solver.dt_factor",
            base.dt_factor,
            "Diffusive time-step factor c in dt <= c h_min^2 / kappa [1] (paper eq. 46). Applies at the next step.",
        )
        .float_range(1.0e-4, 10.0)
        .unit("1")
        .physics(),
        ParamSpec::double(
            "solver.max_displacement",
            base.max_displacement,
            "Largest nodal displacement per step as a fraction of the node's nearest-node distance [1].",
        )
        .float_range(1.0e-3, 10.0)
        .unit("1")
        .physics(),
        ParamSpec::double(
            "solver.courant",
            base.courant,
            "Advective Courant number: dt <= courant * h_min / max |u| when diffusion and a non-rigid field are both active [1].",
        )
        .float_range(1.0e-3, 10.0)
        .unit("1")
        .physics(),
        ParamSpec::double(
            "solver.neighbor_tolerance",
            base.neighbor_tolerance,
            "Neighbour cutoff: nodes with exp(-beta r^2) below it are dropped from an MP's support [1].",
        )
        .float_range(1.0e-12, 0.5)
        .unit("1")
        .physics(),
        ParamSpec::double(
            "solver.rebuild_tolerance",
            base.rebuild_tolerance,
            "Rebuild the neighbour lists when the stretch max |F^T F - I| since the last rebuild passes it [1]; 0 rebuilds every step.",
        )
        .float_range(0.0, 100.0)
        .unit("1")
        .physics(),
        ParamSpec::string(
            "solver.scheme",
            "lumped",
            "Nodal velocity scheme: 'lumped' (the paper's row-sum mass, eq. 45) or 'lumped_floor' (the lumped mass floored at solver.mass_floor times the median nodal mass).",
        )
        .choices(&["lumped", "lumped_floor"])
        .physics(),
        ParamSpec::double(
            "solver.mass_floor",
            0.1,
            "Floor of the 'lumped_floor' scheme as a fraction of the median nodal mass [1]; unused with 'lumped'.",
        )
        .float_range(1.0e-6, 1.0)
        .unit("1")
        .physics(),
        ParamSpec::string(
            "solver.volume_update",
            "point_jacobian",
            "MP volume update: 'point_jacobian' (the paper's v_p *= det F_p) or 'nodal_average' (det F averaged at the nodes).",
        )
        .choices(&["point_jacobian", "nodal_average"])
        .physics(),
        ParamSpec::string(
            "solver.integration",
            "point",
            "Gradient integration: 'point' (the paper's one-point quadrature per MP) or 'consistent' (variationally consistent: no interior flux at uniform density, MP volumes that stop growing once a container is filled; docs/numerics.md#volumes) or 'walls' ('point' while the material is in free space, 'consistent' once it touches a wall).",
        )
        .choices(&["point", "consistent", "walls"])
        .physics(),
        ParamSpec::string(
            "solver.beta_schedule",
            "fixed",
            "Max-ent width: 'fixed' (the paper's beta = gamma / h^2) or 'diffusion' (beta follows the diffusion length early, 1 / (2 c^2 kappa t) clipped to [gamma, solver.beta_gamma_max] / h^2, with short first steps; docs/accuracy.md).",
        )
        .choices(&["fixed", "diffusion"])
        .physics(),
        ParamSpec::double(
            "solver.beta_width",
            diffusion.0,
            "c of the 'diffusion' width schedule: the max-ent width as a multiple of the diffusion length sqrt(2 kappa t) [1]; unused with 'fixed'.",
        )
        .float_range(0.1, 10.0)
        .unit("1")
        .physics(),
        ParamSpec::double(
            "solver.beta_gamma_max",
            diffusion.1,
            "Sharpest locality of the 'diffusion' width schedule, beta <= gamma_max / h^2 [1]; at least solver.gamma; unused with 'fixed'.",
        )
        .float_range(0.1, 50.0)
        .unit("1")
        .physics(),
        ParamSpec::double(
            "solver.beta_first_dt",
            diffusion.2,
            "First step of the 'diffusion' width schedule as a fraction of h_min^2 / kappa [1] (later steps grow as 0.25 t); unused with 'fixed'.",
        )
        .float_range(1.0e-6, 1.0)
        .unit("1")
        .physics(),
        ParamSpec::integer(
            "solver.threads",
            0,
            "Worker threads of the solver's pool [threads]; 0 = one per core. Start-up only.",
        )
        .int_range(0, 1024)
        .read_only()
        .unit("threads")
        .physics(),
        ParamSpec::string(
            "frame_id",
            "world",
            "header.frame_id of the published point clouds.",
        )
        .non_empty(),
        ParamSpec::integer(
            "publish.every_n_ticks",
            1,
            "Publish ~/material_points (and ~/nodes) every N ticks [ticks].",
        )
        .int_range(1, 1_000_000)
        .unit("ticks"),
        ParamSpec::integer(
            "publish.max_points",
            0,
            "Publish at most this many material points on ~/material_points: above it, every k-th \
             MP (k = ceil(MPs / max_points)), each with its own values, so that a subscriber with a \
             default socket receive buffer can take the cloud (24 bytes per point); 0 = all MPs. \
             Applies at the next cloud [points].",
        )
        .int_range(0, 1_000_000_000)
        .unit("points"),
        ParamSpec::boolean(
            "publish.nodes",
            false,
            "Also publish the nodes as a PointCloud2 on ~/nodes.",
        ),
        ParamSpec::boolean(
            "publish.density_smoothed",
            false,
            "Add a FLOAT32 field density_smoothed after mass to ~/material_points (and the \
             headless runner's bag): at each MP a quadratic weighted least-squares fit of m/v over \
             its publish.density_smoothed_neighbors nearest MPs. Applies at the next cloud.",
        ),
        ParamSpec::integer(
            "publish.density_smoothed_neighbors",
            crate::solver::smoothing::DEFAULT_NEIGHBORS as i64,
            "Nearest MPs of each density_smoothed fit (the MP itself included); a quadratic fit \
             needs 20 in 3-D, 12 in 2-D, fewer give the linear fit. Applies at the next cloud \
             [points].",
        )
        .int_range(12, 256)
        .unit("points"),
        ParamSpec::double(
            "diagnostic_updater.period",
            1.0,
            "Period of /diagnostics [s] (the diagnostic_updater parameter).",
        )
        .float_range(0.01, 3600.0)
        .unit("s"),
        ParamSpec::boolean(
            "recording.enabled",
            true,
            "Record every topic to a rosbag2 MCAP bag under recording.directory.",
        )
        .read_only(),
        ParamSpec::string(
            "recording.directory",
            "bags",
            "Directory that receives the bag directories (a bag is <directory>/<node>_<time>/) [path].",
        )
        .non_empty()
        .read_only()
        .unit("path")
        .path(),
        ParamSpec::string(
            "recording.compression",
            "zstd",
            "Chunk compression of the bag: 'none', 'lz4' or 'zstd'.",
        )
        .choices(&["none", "lz4", "zstd"])
        .read_only(),
        ParamSpec::integer(
            "recording.max_bag_size",
            0,
            "Split the bag into a new file (<name>_1.mcap, ...) once the current one holds this \
             many bytes, as ros2 bag record --max-bag-size; 0 = never [bytes].",
        )
        .int_range(0, i64::MAX)
        .read_only()
        .unit("bytes"),
        ParamSpec::integer(
            "recording.max_bag_duration",
            0,
            "Split the bag into a new file once the current one spans this many seconds, as \
             ros2 bag record --max-bag-duration; 0 = never [s].",
        )
        .int_range(0, i64::MAX)
        .read_only()
        .unit("s"),
        ParamSpec::string(
            "scene",
            "",
            "Scene file (YAML) the node was started with [path]; empty = the default scene.",
        )
        .read_only()
        .unit("path")
        .path(),
        ParamSpec::boolean(
            "use_sim_time",
            false,
            "ROS 2 standard parameter; the node's own stamps are always simulation time.",
        ),
    ]
}

/// The `solver.*` parameter values of solver settings (the names the headless runner takes as
/// `-p solver.X:=...`). `solver.threads` is not included: it is start-up only.
pub fn solver_values(s: &Settings) -> Vec<(String, ParamValue)> {
    let d = |name: &str, v: f64| (format!("solver.{name}"), ParamValue::Double(v));
    let t = |name: &str, v: &str| (format!("solver.{name}"), ParamValue::String(v.to_owned()));
    let (scheme, floor) = match s.scheme {
        Scheme::Lumped => ("lumped", None),
        Scheme::LumpedFloor { floor } => ("lumped_floor", Some(floor)),
    };
    let mut out = vec![
        d("gamma", s.gamma),
        d("dt_factor", s.dt_factor),
        d("max_displacement", s.max_displacement),
        d("courant", s.courant),
        d("neighbor_tolerance", s.neighbor_tolerance),
        d("rebuild_tolerance", s.rebuild_tolerance),
        t("scheme", scheme),
        t(
            "volume_update",
            match s.volume_update {
                VolumeUpdate::PointJacobian => "point_jacobian",
                VolumeUpdate::NodalAverage => "nodal_average",
            },
        ),
        t(
            "integration",
            match s.integration {
                Integration::Point => "point",
                Integration::Consistent => "consistent",
                Integration::Walls => "walls",
            },
        ),
    ];
    // The floor of a 'lumped' preset is left as it is (it only matters with 'lumped_floor'),
    // and so are the schedule's values of a 'fixed' one.
    if let Some(f) = floor {
        out.push(d("mass_floor", f));
    }
    match s.beta_schedule {
        BetaSchedule::Fixed => out.push(t("beta_schedule", "fixed")),
        BetaSchedule::Diffusion {
            width,
            gamma_max,
            first_dt,
        } => {
            out.push(t("beta_schedule", "diffusion"));
            out.push(d("beta_width", width));
            out.push(d("beta_gamma_max", gamma_max));
            out.push(d("beta_first_dt", first_dt));
        }
    }
    out
}

/// What setting `accuracy` also sets: the preset's `solver.*` values (nothing for an unknown
/// name, which the choices check rejects first).
fn preset_values(value: &ParamValue) -> Vec<(String, ParamValue)> {
    match value {
        ParamValue::String(name) => Settings::preset(name)
            .map(|s| solver_values(&s))
            .unwrap_or_default(),
        _ => Vec::new(),
    }
}

/// The solver settings the parameters describe: the `accuracy` preset (for what the parameters
/// do not expose, e.g. the Newton settings) with every `solver.*` value applied.
pub fn solver_settings(p: &ParamStore) -> Settings {
    let mut s = Settings::preset(p.string("accuracy")).unwrap_or_default();
    s.gamma = p.double("solver.gamma");
    s.dt_factor = p.double("solver.dt_factor");
    s.max_displacement = p.double("solver.max_displacement");
    s.courant = p.double("solver.courant");
    s.neighbor_tolerance = p.double("solver.neighbor_tolerance");
    s.rebuild_tolerance = p.double("solver.rebuild_tolerance");
    s.scheme = match p.string("solver.scheme") {
        "lumped_floor" => Scheme::LumpedFloor {
            floor: p.double("solver.mass_floor"),
        },
        _ => Scheme::Lumped,
    };
    s.volume_update = match p.string("solver.volume_update") {
        "nodal_average" => VolumeUpdate::NodalAverage,
        _ => VolumeUpdate::PointJacobian,
    };
    s.integration = match p.string("solver.integration") {
        "consistent" => Integration::Consistent,
        "walls" => Integration::Walls,
        _ => Integration::Point,
    };
    s.beta_schedule = match p.string("solver.beta_schedule") {
        "diffusion" => BetaSchedule::Diffusion {
            width: p.double("solver.beta_width"),
            gamma_max: p.double("solver.beta_gamma_max"),
            first_dt: p.double("solver.beta_first_dt"),
        },
        _ => BetaSchedule::Fixed,
    };
    s.threads = p.integer("solver.threads").max(0) as usize;
    s
}

/// Sets solver settings (a scene's preset and overrides) as start-up values of `solver.*`,
/// `solver.threads` included.
pub fn set_solver_initial(p: &mut ParamStore, s: &Settings) -> Result<(), String> {
    for (name, value) in solver_values(s) {
        p.set_initial(&name, value)?;
    }
    p.set_initial(
        "solver.threads",
        ParamValue::Integer(i64::try_from(s.threads).unwrap_or(i64::MAX)),
    )
}

/// The settings of the preset `accuracy` with `overrides` (`key` = the parameter
/// `solver.<key>`, as a scene file's `solver:` gives them) applied through the declarations:
/// each value is checked as a start-up value is (a whole number is taken for a double). `Err`
/// names the parameter and the limit, or the keys there are.
pub fn solver_settings_with(
    accuracy: &str,
    overrides: &[(String, ParamValue)],
) -> Result<Settings, String> {
    let preset = Settings::preset(accuracy).ok_or_else(|| {
        format!(
            "parameter 'accuracy': '{accuracy}' is not one of: {}",
            PRESETS.join(", ")
        )
    })?;
    let mut p = ParamStore::new(declarations());
    p.set_initial("accuracy", ParamValue::String(accuracy.to_owned()))?;
    set_solver_initial(&mut p, &preset)?;
    for (key, value) in overrides {
        let name = format!("solver.{key}");
        let Some(spec) = p.spec(&name) else {
            let keys: Vec<&str> = p
                .names()
                .filter_map(|n| n.strip_prefix("solver."))
                .collect();
            return Err(format!(
                "unknown key '{key}' (the solver.* parameters: {})",
                keys.join(", ")
            ));
        };
        let value = match (spec.ty, value) {
            (ParamType::Double, ParamValue::Integer(i)) => ParamValue::Double(*i as f64),
            _ => value.clone(),
        };
        p.set_initial(&name, value)?;
    }
    Ok(solver_settings(&p))
}
