//! The node's parameters: declarations with `rcl_interfaces/msg/ParameterDescriptor` contents,
//! validation, and (atomic) multi-set.
//!
//! Every parameter is declared up front in [`otm_sim_specs`] (add a line there for a new one); the
//! store holds exactly the declared names (plus `use_sim_time`, which every ROS 2 node has). A
//! set is checked against the declaration (type, range, array length, choices, finiteness,
//! read-only) before anything changes; a rejected set answers a reason that names the limit and
//! leaves the old value. Types are strict, as in rclcpp: `1` is an integer and does not set a
//! double parameter (`ros2 param set /otm_sim kappa 1.0`, not `1`).

use std::collections::BTreeMap;

use crate::config::params_file::{ParamOverride, ParamValue};
use crate::solver::{PRESETS, Scheme, Settings, VolumeUpdate};

/// The `rcl_interfaces/msg/ParameterType` constants.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum ParamType {
    /// `PARAMETER_NOT_SET`.
    NotSet = 0,
    /// `PARAMETER_BOOL`.
    Bool = 1,
    /// `PARAMETER_INTEGER`.
    Integer = 2,
    /// `PARAMETER_DOUBLE`.
    Double = 3,
    /// `PARAMETER_STRING`.
    String = 4,
    /// `PARAMETER_BYTE_ARRAY`.
    ByteArray = 5,
    /// `PARAMETER_BOOL_ARRAY`.
    BoolArray = 6,
    /// `PARAMETER_INTEGER_ARRAY`.
    IntegerArray = 7,
    /// `PARAMETER_DOUBLE_ARRAY`.
    DoubleArray = 8,
    /// `PARAMETER_STRING_ARRAY`.
    StringArray = 9,
}

impl ParamType {
    /// The type of a value.
    pub fn of(value: &ParamValue) -> Self {
        match value {
            ParamValue::Bool(_) => ParamType::Bool,
            ParamValue::Integer(_) => ParamType::Integer,
            ParamValue::Double(_) => ParamType::Double,
            ParamValue::String(_) => ParamType::String,
            ParamValue::BoolArray(_) => ParamType::BoolArray,
            ParamValue::IntegerArray(_) => ParamType::IntegerArray,
            ParamValue::DoubleArray(_) => ParamType::DoubleArray,
            ParamValue::StringArray(_) => ParamType::StringArray,
        }
    }

    /// The name rclcpp uses in messages.
    pub fn name(self) -> &'static str {
        match self {
            ParamType::NotSet => "not set",
            ParamType::Bool => "bool",
            ParamType::Integer => "integer",
            ParamType::Double => "double",
            ParamType::String => "string",
            ParamType::ByteArray => "byte_array",
            ParamType::BoolArray => "bool_array",
            ParamType::IntegerArray => "integer_array",
            ParamType::DoubleArray => "double_array",
            ParamType::StringArray => "string_array",
        }
    }
}

/// A numeric range (inclusive), as `rcl_interfaces/msg/{Floating,Integer}Range`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Range {
    /// No range.
    None,
    /// `FloatingPointRange{from_value, to_value, step}`; `step = 0` means continuous. For a double
    /// array the range applies to every element.
    Float {
        /// Lower bound (inclusive).
        from: f64,
        /// Upper bound (inclusive).
        to: f64,
        /// Step (0 = any value).
        step: f64,
    },
    /// `IntegerRange{from_value, to_value, step}`; `step = 0` means any value.
    Integer {
        /// Lower bound (inclusive).
        from: i64,
        /// Upper bound (inclusive).
        to: i64,
        /// Step (0 = any value).
        step: u64,
    },
}

/// One declared parameter.
#[derive(Debug, Clone)]
pub struct ParamSpec {
    /// Dotted name, e.g. `advection.angular_velocity`.
    pub name: String,
    /// The declared type (never changes: no dynamic typing).
    pub ty: ParamType,
    /// The default value.
    pub default: ParamValue,
    /// What it means, with units.
    pub description: String,
    /// Constraints the range cannot express (choices, lengths), in words.
    pub additional_constraints: String,
    /// Settable only at start-up (parameter files and `-p`), not at run time.
    pub read_only: bool,
    /// The numeric range.
    pub range: Range,
    /// For strings: the allowed values (empty = any).
    pub choices: Vec<String>,
    /// For arrays: the required length.
    pub length: Option<usize>,
    /// For strings: whether the empty string is allowed.
    pub allow_empty: bool,
    /// Parameters that setting this one also sets (e.g. `accuracy` sets `solver.*` to the
    /// preset's values): `(name, value)` pairs for a given new value.
    pub sets_also: Option<SetsAlso>,
}

/// For a new value of a parameter, the `(name, value)` pairs of the parameters it also sets.
pub type SetsAlso = fn(&ParamValue) -> Vec<(String, ParamValue)>;

impl ParamSpec {
    fn new(name: &str, default: ParamValue, description: &str) -> Self {
        Self {
            name: name.to_owned(),
            ty: ParamType::of(&default),
            default,
            description: description.to_owned(),
            additional_constraints: String::new(),
            read_only: false,
            range: Range::None,
            choices: Vec::new(),
            length: None,
            allow_empty: true,
            sets_also: None,
        }
    }
    /// A double parameter.
    pub fn double(name: &str, default: f64, description: &str) -> Self {
        Self::new(name, ParamValue::Double(default), description)
    }
    /// An integer parameter.
    pub fn integer(name: &str, default: i64, description: &str) -> Self {
        Self::new(name, ParamValue::Integer(default), description)
    }
    /// A bool parameter.
    pub fn boolean(name: &str, default: bool, description: &str) -> Self {
        Self::new(name, ParamValue::Bool(default), description)
    }
    /// A string parameter.
    pub fn string(name: &str, default: &str, description: &str) -> Self {
        Self::new(name, ParamValue::String(default.to_owned()), description)
    }
    /// A double array of fixed length (the length of `default`).
    pub fn vector(name: &str, default: &[f64], description: &str) -> Self {
        let mut s = Self::new(name, ParamValue::DoubleArray(default.to_vec()), description);
        s.length = Some(default.len());
        s.additional_constraints = format!("exactly {} finite elements", default.len());
        s
    }
    /// Sets a floating-point range (inclusive).
    pub fn float_range(mut self, from: f64, to: f64) -> Self {
        self.range = Range::Float {
            from,
            to,
            step: 0.0,
        };
        self
    }
    /// Sets an integer range (inclusive).
    pub fn int_range(mut self, from: i64, to: i64) -> Self {
        self.range = Range::Integer { from, to, step: 0 };
        self
    }
    /// Restricts a string to a set of values.
    pub fn choices(mut self, choices: &[&str]) -> Self {
        self.choices = choices.iter().map(|s| (*s).to_owned()).collect();
        self.additional_constraints = format!("one of: {}", choices.join(", "));
        self
    }
    /// Forbids the empty string.
    pub fn non_empty(mut self) -> Self {
        self.allow_empty = false;
        self.additional_constraints = "must not be empty".into();
        self
    }
    /// Makes the parameter read-only at run time.
    pub fn read_only(mut self) -> Self {
        self.read_only = true;
        self
    }
    /// Setting this parameter also sets the parameters `f` names (to the values it gives).
    pub fn sets_also(mut self, f: SetsAlso) -> Self {
        self.sets_also = Some(f);
        self
    }

    /// Checks a value against this declaration (not the read-only flag). `Err` is the reason,
    /// naming the limit.
    pub fn check(&self, value: &ParamValue) -> Result<(), String> {
        let name = &self.name;
        let got = ParamType::of(value);
        if got != self.ty {
            return Err(format!(
                "Wrong parameter type, parameter {{{name}}} is of type {{{}}}, setting it to {{{}}} is not allowed.",
                self.ty.name(),
                got.name()
            ));
        }
        match value {
            ParamValue::Double(v) => self.check_double(name, *v)?,
            ParamValue::Integer(v) => {
                if let Range::Integer { from, to, step } = self.range {
                    if *v < from || *v > to {
                        return Err(format!(
                            "parameter '{name}': {v} is outside the range [{from}, {to}]"
                        ));
                    }
                    if step > 0 && !((*v - from) as u64).is_multiple_of(step) && *v != to {
                        return Err(format!(
                            "parameter '{name}': {v} is not on the step {step} from {from}"
                        ));
                    }
                }
            }
            ParamValue::String(s) => {
                if !self.allow_empty && s.is_empty() {
                    return Err(format!("parameter '{name}' must not be empty"));
                }
                if !self.choices.is_empty() && !self.choices.iter().any(|c| c == s) {
                    return Err(format!(
                        "parameter '{name}': '{s}' is not one of: {}",
                        self.choices.join(", ")
                    ));
                }
            }
            ParamValue::DoubleArray(a) => {
                self.check_len(name, a.len())?;
                for (i, v) in a.iter().enumerate() {
                    self.check_double(&format!("{name}[{i}]"), *v)?;
                }
            }
            ParamValue::IntegerArray(a) => self.check_len(name, a.len())?,
            ParamValue::BoolArray(a) => self.check_len(name, a.len())?,
            ParamValue::StringArray(a) => self.check_len(name, a.len())?,
            ParamValue::Bool(_) => {}
        }
        Ok(())
    }

    fn check_len(&self, name: &str, len: usize) -> Result<(), String> {
        match self.length {
            Some(n) if n != len => Err(format!(
                "parameter '{name}' needs exactly {n} elements, got {len}"
            )),
            _ => Ok(()),
        }
    }

    fn check_double(&self, name: &str, v: f64) -> Result<(), String> {
        if !v.is_finite() {
            return Err(format!("parameter '{name}' must be finite, got {v}"));
        }
        if let Range::Float { from, to, step } = self.range {
            if v < from || v > to {
                return Err(format!(
                    "parameter '{name}': {v} is outside the range [{from}, {to}]"
                ));
            }
            if step > 0.0 {
                let k = ((v - from) / step).round();
                // A relative tolerance as in rclcpp (values on the step up to round-off).
                if ((from + k * step) - v).abs() > 1e-9 * step.max(v.abs()) && v != to {
                    return Err(format!(
                        "parameter '{name}': {v} is not on the step {step} from {from}"
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Every parameter of the node, with its default, description (units) and limits.
///
/// `kappa` and the advection parameters start from the scene: the node sets them from the scene
/// before it applies parameter files and `-p` (see [`ParamStore::set_initial`]).
pub fn otm_sim_specs() -> Vec<ParamSpec> {
    let base = Settings::default();
    vec![
        ParamSpec::double(
            "kappa",
            0.0,
            "Diffusivity kappa [m^2/s]; the default comes from the scene. Applies at the next step.",
        )
        .float_range(0.0, 1.0e3),
        ParamSpec::string(
            "advection.type",
            "none",
            "Advection field: 'none', 'rigid' (v = w x (x - c) + u) or 'swirl' (LeVeque's reversing flow in the cube of side advection.scale at advection.center); the default comes from the scene.",
        )
        .choices(&["none", "rigid", "swirl"]),
        ParamSpec::vector(
            "advection.angular_velocity",
            &[0.0, 0.0, 0.0],
            "Angular velocity w of the advection field [rad/s] (x, y, z; 2-D scenes use z).",
        )
        .float_range(-1.0e4, 1.0e4),
        ParamSpec::vector(
            "advection.center",
            &[0.0, 0.0, 0.0],
            "Centre c of the rotation [m] (x, y, z).",
        )
        .float_range(-1.0e6, 1.0e6),
        ParamSpec::vector(
            "advection.velocity",
            &[0.0, 0.0, 0.0],
            "Uniform translation velocity u of the advection field [m/s] (x, y, z).",
        )
        .float_range(-1.0e6, 1.0e6),
        ParamSpec::double(
            "advection.period",
            1.0,
            "Swirl: reversal period T [s]; the flow map over [0, T] is the identity.",
        )
        .float_range(1.0e-6, 1.0e9),
        ParamSpec::double(
            "advection.amplitude",
            1.0,
            "Swirl: rate [1/s]; the peak speed is amplitude * scale.",
        )
        .float_range(-1.0e6, 1.0e6),
        ParamSpec::double(
            "advection.scale",
            1.0,
            "Swirl: side of the swirl cube centred at advection.center [m].",
        )
        .float_range(1.0e-9, 1.0e9),
        ParamSpec::double(
            "rate_hz",
            30.0,
            "Tick rate [Hz]: each tick advances simulated time by real_time_factor / rate_hz and publishes.",
        )
        .float_range(0.1, 1000.0),
        ParamSpec::double(
            "real_time_factor",
            1.0,
            "Simulated seconds per wall-clock second requested [1]; the achieved factor is on /diagnostics.",
        )
        .float_range(1.0e-6, 1.0e6),
        ParamSpec::string(
            "accuracy",
            "balanced",
            "Accuracy preset of the solver: 'draft', 'balanced' or 'precise'. Setting it sets every solver.* parameter to the preset's value (the scene's solver overrides apply only at start-up); set solver.* afterwards to fine-tune.",
        )
        .choices(&PRESETS)
        .sets_also(preset_values),
        ParamSpec::double(
            "solver.gamma",
            base.gamma,
            "Locality of the max-ent shape functions, beta = gamma / h^2 [1]. Applies at the next step.",
        )
        .float_range(0.1, 20.0),
        ParamSpec::double(
            "solver.dt_factor",
            base.dt_factor,
            "Diffusive time-step factor c in dt <= c h_min^2 / kappa [1] (paper eq. 46). Applies at the next step.",
        )
        .float_range(1.0e-4, 10.0),
        ParamSpec::double(
            "solver.max_displacement",
            base.max_displacement,
            "Largest nodal displacement per step as a fraction of the node's nearest-node distance [1].",
        )
        .float_range(1.0e-3, 10.0),
        ParamSpec::double(
            "solver.courant",
            base.courant,
            "Advective Courant number: dt <= courant * h_min / max |u| when diffusion and a non-rigid field are both active [1].",
        )
        .float_range(1.0e-3, 10.0),
        ParamSpec::double(
            "solver.neighbor_tolerance",
            base.neighbor_tolerance,
            "Neighbour cutoff: nodes with exp(-beta r^2) below it are dropped from an MP's support [1].",
        )
        .float_range(1.0e-12, 0.5),
        ParamSpec::double(
            "solver.rebuild_tolerance",
            base.rebuild_tolerance,
            "Rebuild the neighbour lists when the stretch max |F^T F - I| since the last rebuild passes it [1]; 0 rebuilds every step.",
        )
        .float_range(0.0, 100.0),
        ParamSpec::string(
            "solver.scheme",
            "lumped",
            "Nodal velocity scheme: 'lumped' (the paper's row-sum mass, eq. 45) or 'lumped_floor' (the lumped mass floored at solver.mass_floor times the median nodal mass).",
        )
        .choices(&["lumped", "lumped_floor"]),
        ParamSpec::double(
            "solver.mass_floor",
            0.1,
            "Floor of the 'lumped_floor' scheme as a fraction of the median nodal mass [1]; unused with 'lumped'.",
        )
        .float_range(1.0e-6, 1.0),
        ParamSpec::string(
            "solver.volume_update",
            "point_jacobian",
            "MP volume update: 'point_jacobian' (the paper's v_p *= det F_p) or 'nodal_average' (det F averaged at the nodes).",
        )
        .choices(&["point_jacobian", "nodal_average"]),
        ParamSpec::integer(
            "solver.threads",
            0,
            "Worker threads of the solver's pool [threads]; 0 = one per core. Start-up only.",
        )
        .int_range(0, 1024)
        .read_only(),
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
        .int_range(1, 1_000_000),
        ParamSpec::integer(
            "publish.max_points",
            0,
            "Publish at most this many material points on ~/material_points: above it, every k-th \
             MP (k = ceil(MPs / max_points)), each with its own values, so that a subscriber with a \
             default socket receive buffer can take the cloud (24 bytes per point); 0 = all MPs. \
             Applies at the next cloud [points].",
        )
        .int_range(0, 1_000_000_000),
        ParamSpec::boolean(
            "publish.nodes",
            false,
            "Also publish the nodes as a PointCloud2 on ~/nodes.",
        ),
        ParamSpec::double(
            "diagnostic_updater.period",
            1.0,
            "Period of /diagnostics [s] (the diagnostic_updater parameter).",
        )
        .float_range(0.01, 3600.0),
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
        .read_only(),
        ParamSpec::string(
            "recording.compression",
            "zstd",
            "Chunk compression of the bag: 'none', 'lz4' or 'zstd'.",
        )
        .choices(&["none", "lz4", "zstd"])
        .read_only(),
        ParamSpec::string(
            "scene",
            "",
            "Scene file (YAML) the node was started with [path]; empty = the default scene.",
        )
        .read_only(),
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
    ];
    // The floor of a 'lumped' preset is left as it is (it only matters with 'lumped_floor').
    if let Some(f) = floor {
        out.push(d("mass_floor", f));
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

/// What a successful set changed: `(name, old value, new value)`.
pub type Change = (String, ParamValue, ParamValue);

/// The parameter values and their declarations.
#[derive(Debug, Clone)]
pub struct ParamStore {
    specs: BTreeMap<String, ParamSpec>,
    values: BTreeMap<String, ParamValue>,
}

impl ParamStore {
    /// A store with every declared parameter at its default.
    pub fn new(specs: Vec<ParamSpec>) -> Self {
        let values = specs
            .iter()
            .map(|s| (s.name.clone(), s.default.clone()))
            .collect();
        let specs = specs.into_iter().map(|s| (s.name.clone(), s)).collect();
        Self { specs, values }
    }

    /// The declared names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.specs.keys().map(String::as_str)
    }

    /// A parameter's value.
    pub fn get(&self, name: &str) -> Option<&ParamValue> {
        self.values.get(name)
    }

    /// A parameter's declaration.
    pub fn spec(&self, name: &str) -> Option<&ParamSpec> {
        self.specs.get(name)
    }

    /// A double parameter's value (panics if `name` is not a declared double: a bug).
    pub fn double(&self, name: &str) -> f64 {
        match self.values.get(name) {
            Some(ParamValue::Double(v)) => *v,
            other => panic!("parameter {name} is not a declared double: {other:?}"),
        }
    }
    /// An integer parameter's value (panics if not a declared integer: a bug).
    pub fn integer(&self, name: &str) -> i64 {
        match self.values.get(name) {
            Some(ParamValue::Integer(v)) => *v,
            other => panic!("parameter {name} is not a declared integer: {other:?}"),
        }
    }
    /// A bool parameter's value (panics if not a declared bool: a bug).
    pub fn boolean(&self, name: &str) -> bool {
        match self.values.get(name) {
            Some(ParamValue::Bool(v)) => *v,
            other => panic!("parameter {name} is not a declared bool: {other:?}"),
        }
    }
    /// A string parameter's value (panics if not a declared string: a bug).
    pub fn string(&self, name: &str) -> &str {
        match self.values.get(name) {
            Some(ParamValue::String(v)) => v,
            other => panic!("parameter {name} is not a declared string: {other:?}"),
        }
    }
    /// A 3-vector parameter's value (panics if not a declared double\[3\]: a bug).
    pub fn vector3(&self, name: &str) -> [f64; 3] {
        match self.values.get(name) {
            Some(ParamValue::DoubleArray(v)) if v.len() == 3 => [v[0], v[1], v[2]],
            other => panic!("parameter {name} is not a declared double[3]: {other:?}"),
        }
    }

    fn check(&self, name: &str, value: &ParamValue, runtime: bool) -> Result<(), String> {
        let spec = self.specs.get(name).ok_or_else(|| {
            format!("parameter '{name}' cannot be set because it was not declared")
        })?;
        if runtime && spec.read_only {
            return Err(format!(
                "parameter '{name}' cannot be set because it is read-only"
            ));
        }
        spec.check(value)
    }

    /// Sets a start-up value (from the scene, a parameter file or `-p`): read-only parameters may
    /// be set; everything else is checked as at run time. `Err` names the parameter and the
    /// limit.
    pub fn set_initial(&mut self, name: &str, value: ParamValue) -> Result<(), String> {
        self.check(name, &value, false)?;
        let derived = self.derived(name, &value);
        self.values.insert(name.to_owned(), value);
        for (n, v) in derived {
            self.check(&n, &v, false)?;
            self.values.insert(n, v);
        }
        Ok(())
    }

    /// What setting `name` to `value` also sets (its declaration's `sets_also`); nothing when
    /// the value does not change (setting `accuracy` to the preset in use keeps fine-tuned
    /// `solver.*` values, e.g. a scene's overrides under a parameter file naming the same preset).
    fn derived(&self, name: &str, value: &ParamValue) -> Vec<(String, ParamValue)> {
        if self.values.get(name) == Some(value) {
            return Vec::new();
        }
        self.specs
            .get(name)
            .and_then(|s| s.sets_also)
            .map(|f| f(value))
            .unwrap_or_default()
    }

    /// Applies start-up overrides in order. Undeclared names are returned (to be logged), as
    /// rclcpp ignores overrides of undeclared parameters; an invalid value is an error.
    pub fn apply_overrides(&mut self, overrides: &[ParamOverride]) -> Result<Vec<String>, String> {
        let mut unknown = Vec::new();
        for o in overrides {
            if !self.specs.contains_key(&o.name) {
                unknown.push(o.name.clone());
                continue;
            }
            self.set_initial(&o.name, o.value.clone())?;
        }
        Ok(unknown)
    }

    /// `SetParameters`: each parameter on its own, in order; one result per parameter: the
    /// change of the parameter itself first, then those of the parameters it also sets (see
    /// [`ParamSpec::sets_also`]) whose value changed. A value of `None` (`PARAMETER_NOT_SET`)
    /// would undeclare, which the node does not allow.
    pub fn set(
        &mut self,
        params: &[(String, Option<ParamValue>)],
    ) -> Vec<Result<Vec<Change>, String>> {
        params
            .iter()
            .map(|(name, value)| {
                let value = value.as_ref().ok_or_else(|| {
                    format!("parameter '{name}' cannot be undeclared (PARAMETER_NOT_SET)")
                })?;
                self.check(name, value, true)?;
                let derived = self.derived(name, value);
                // Derived values come from the node's own tables: check them before anything
                // changes, so that a bad table cannot leave half a set behind.
                for (n, v) in &derived {
                    self.check(n, v, false)?;
                }
                let old = self
                    .values
                    .insert(name.clone(), value.clone())
                    .unwrap_or_else(|| value.clone());
                let mut changes = vec![(name.clone(), old, value.clone())];
                for (n, v) in derived {
                    let old = self.values.insert(n.clone(), v.clone());
                    if old.as_ref() != Some(&v) {
                        changes.push((n.clone(), old.unwrap_or_else(|| v.clone()), v));
                    }
                }
                Ok(changes)
            })
            .collect()
    }

    /// `SetParametersAtomically`: all or nothing. `Err` is the first reason.
    pub fn set_atomically(
        &mut self,
        params: &[(String, Option<ParamValue>)],
    ) -> Result<Vec<Change>, String> {
        for (name, value) in params {
            let value = value.as_ref().ok_or_else(|| {
                format!("parameter '{name}' cannot be undeclared (PARAMETER_NOT_SET)")
            })?;
            self.check(name, value, true)?;
        }
        let mut trial = self.clone();
        let changes: Vec<Vec<Change>> = trial
            .set(params)
            .into_iter()
            .collect::<Result<_, String>>()?;
        *self = trial;
        Ok(changes.into_iter().flatten().collect())
    }

    /// What differs from `before` (same declarations): `(name, value in before, value here)`,
    /// for `/parameter_events` after a change made outside the parameter services (LoadScene).
    pub fn changes_since(&self, before: &ParamStore) -> Vec<Change> {
        self.values
            .iter()
            .filter_map(|(name, v)| match before.values.get(name) {
                Some(old) if old != v => Some((name.clone(), old.clone(), v.clone())),
                _ => None,
            })
            .collect()
    }

    /// `ListParameters` as rclcpp answers it: `depth = 0` is unlimited; `prefixes` empty lists
    /// everything. Returns `(names, prefixes)`.
    pub fn list(&self, prefixes: &[String], depth: u64) -> (Vec<String>, Vec<String>) {
        let dots = |s: &str| s.matches('.').count() as u64;
        let mut names = Vec::new();
        let mut out_prefixes: Vec<String> = Vec::new();
        for name in self.specs.keys() {
            let all = prefixes.is_empty() && (depth == 0 || dots(name) < depth);
            let matches = prefixes.iter().any(|p| {
                if name == p {
                    true
                } else if let Some(rest) = name.strip_prefix(&format!("{p}.")) {
                    depth == 0 || dots(rest) < depth
                } else {
                    false
                }
            });
            if all || matches {
                names.push(name.clone());
                if let Some((prefix, _)) = name.rsplit_once('.')
                    && !out_prefixes.iter().any(|p| p == prefix)
                {
                    out_prefixes.push(prefix.to_owned());
                }
            }
        }
        (names, out_prefixes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn store() -> ParamStore {
        ParamStore::new(otm_sim_specs())
    }
    fn d(v: f64) -> Option<ParamValue> {
        Some(ParamValue::Double(v))
    }

    #[test]
    fn defaults() {
        let s = store();
        assert_eq!(s.double("rate_hz"), 30.0);
        assert_eq!(s.double("diagnostic_updater.period"), 1.0);
        assert_eq!(s.string("frame_id"), "world");
        assert_eq!(s.vector3("advection.center"), [0.0; 3]);
        assert_eq!(s.integer("publish.every_n_ticks"), 1);
    }

    #[test]
    fn rejected_sets_name_the_limit_and_change_nothing() {
        let mut s = store();
        let before = s.clone();
        let cases: Vec<(&str, Option<ParamValue>, &str)> = vec![
            ("kappa", d(-1.0), "[0, 1000]"),
            ("kappa", d(f64::NAN), "finite"),
            ("kappa", Some(ParamValue::Integer(1)), "{double}"),
            (
                "advection.angular_velocity",
                Some(ParamValue::DoubleArray(vec![1.0, 2.0])),
                "exactly 3 elements",
            ),
            (
                "advection.angular_velocity",
                Some(ParamValue::DoubleArray(vec![0.0, f64::INFINITY, 0.0])),
                "angular_velocity[1]",
            ),
            (
                "advection.type",
                Some(ParamValue::String("spin".into())),
                "none, rigid, swirl",
            ),
            ("rate_hz", d(0.0), "[0.1, 1000]"),
            (
                "scene",
                Some(ParamValue::String("x.yaml".into())),
                "read-only",
            ),
            ("nope", d(1.0), "not declared"),
            ("kappa", None, "cannot be undeclared"),
            (
                "publish.every_n_ticks",
                Some(ParamValue::Integer(0)),
                "[1, 1000000]",
            ),
        ];
        for (name, value, needle) in cases {
            let r = s.set(&[(name.to_owned(), value.clone())]);
            let reason = r[0].as_ref().unwrap_err();
            assert!(reason.contains(needle), "{name} {value:?}: {reason}");
        }
        assert_eq!(format!("{:?}", s.values), format!("{:?}", before.values));
    }

    #[test]
    fn set_is_per_parameter_and_atomic_is_all_or_nothing() {
        let mut s = store();
        let r = s.set(&[("kappa".into(), d(0.01)), ("rate_hz".into(), d(-5.0))]);
        assert!(r[0].is_ok() && r[1].is_err());
        assert_eq!(s.double("kappa"), 0.01);
        assert_eq!(s.double("rate_hz"), 30.0);

        let e = s
            .set_atomically(&[("kappa".into(), d(0.02)), ("rate_hz".into(), d(-5.0))])
            .unwrap_err();
        assert!(e.contains("rate_hz"), "{e}");
        assert_eq!(s.double("kappa"), 0.01, "atomic set must change nothing");

        let changes = s
            .set_atomically(&[("kappa".into(), d(0.02)), ("rate_hz".into(), d(10.0))])
            .unwrap();
        assert_eq!(changes.len(), 2);
        assert_eq!(changes[0].1, ParamValue::Double(0.01));
        assert_eq!(s.double("kappa"), 0.02);
        assert_eq!(s.double("rate_hz"), 10.0);
    }

    #[test]
    fn initial_values_may_set_read_only_but_are_checked() {
        let mut s = store();
        s.set_initial(
            "scene",
            ParamValue::String("config/scenes/bucket.yaml".into()),
        )
        .unwrap();
        assert!(s.set_initial("kappa", ParamValue::Integer(1)).is_err());
        let unknown = s
            .apply_overrides(&[ParamOverride {
                name: "bogus".into(),
                value: ParamValue::Bool(true),
            }])
            .unwrap();
        assert_eq!(unknown, ["bogus"]);
    }

    #[test]
    fn solver_parameters_round_trip_every_preset() {
        let mut s = store();
        for name in PRESETS {
            let preset = Settings::preset(name).unwrap();
            s.set_initial("accuracy", ParamValue::String(name.into()))
                .unwrap();
            set_solver_initial(&mut s, &preset).unwrap();
            assert_eq!(solver_settings(&s), preset, "{name}");
        }
        // The declared defaults are the default settings.
        assert_eq!(solver_settings(&store()), Settings::default());
    }

    #[test]
    fn a_preset_change_sets_the_finer_settings_and_reports_them() {
        let mut s = store();
        let r = s.set(&[(
            "accuracy".into(),
            Some(ParamValue::String("precise".into())),
        )]);
        let changes = r[0].as_ref().unwrap();
        let names: Vec<&str> = changes.iter().map(|c| c.0.as_str()).collect();
        // accuracy itself, then what differs from balanced: gamma and the scheme (mass_floor is
        // already 0.1).
        assert_eq!(names, ["accuracy", "solver.gamma", "solver.scheme"]);
        assert_eq!(s.double("solver.gamma"), 1.2);
        assert_eq!(solver_settings(&s), Settings::preset("precise").unwrap());
        // A finer value set after the preset (same request, later) wins.
        let r = s.set(&[
            ("accuracy".into(), Some(ParamValue::String("draft".into()))),
            ("solver.gamma".into(), d(2.5)),
        ]);
        assert!(r.iter().all(Result::is_ok));
        assert_eq!(s.double("solver.gamma"), 2.5);
        assert_eq!(s.double("solver.max_displacement"), 1.0, "draft's");
        // Setting the preset in use changes nothing else (fine-tuning is kept).
        let r = s.set(&[("accuracy".into(), Some(ParamValue::String("draft".into())))]);
        assert_eq!(r[0].as_ref().unwrap().len(), 1);
        assert_eq!(s.double("solver.gamma"), 2.5);
        let before = store();
        let names: Vec<String> = s.changes_since(&before).into_iter().map(|c| c.0).collect();
        assert!(names.contains(&"accuracy".to_string()) && names.contains(&"solver.gamma".into()));
        assert!(!names.contains(&"kappa".to_string()));
    }

    #[test]
    fn solver_values_are_checked_and_atomic() {
        let mut s = store();
        let cases: Vec<(&str, Option<ParamValue>, &str)> = vec![
            ("solver.dt_factor", d(-0.1), "[0.0001, 10]"),
            ("solver.dt_factor", d(f64::INFINITY), "finite"),
            ("solver.gamma", d(0.0), "[0.1, 20]"),
            ("solver.neighbor_tolerance", d(1.0), "[0.000000000001, 0.5]"),
            (
                "solver.scheme",
                Some(ParamValue::String("consistent".into())),
                "lumped, lumped_floor",
            ),
            ("solver.threads", Some(ParamValue::Integer(2)), "read-only"),
        ];
        for (name, value, needle) in cases {
            let r = s.set(&[(name.to_owned(), value.clone())]);
            let reason = r[0].as_ref().unwrap_err();
            assert!(reason.contains(needle), "{name} {value:?}: {reason}");
        }
        assert_eq!(solver_settings(&s), Settings::default());
        let e = s
            .set_atomically(&[
                (
                    "accuracy".into(),
                    Some(ParamValue::String("precise".into())),
                ),
                ("solver.courant".into(), d(100.0)),
            ])
            .unwrap_err();
        assert!(e.contains("solver.courant"), "{e}");
        assert_eq!(s.string("accuracy"), "balanced", "nothing changed");
        assert_eq!(solver_settings(&s), Settings::default());
    }

    #[test]
    fn list_like_rclcpp() {
        let s = store();
        let (names, prefixes) = s.list(&[], 0);
        assert_eq!(names.len(), otm_sim_specs().len());
        assert!(prefixes.contains(&"advection".to_string()));
        let (names, _) = s.list(&[], 1);
        assert!(names.contains(&"kappa".to_string()));
        assert!(!names.iter().any(|n| n.contains('.')));
        let (names, prefixes) = s.list(&["advection".into()], 0);
        assert_eq!(
            names,
            [
                "advection.amplitude",
                "advection.angular_velocity",
                "advection.center",
                "advection.period",
                "advection.scale",
                "advection.type",
                "advection.velocity"
            ]
        );
        assert_eq!(prefixes, ["advection"]);
    }
}
