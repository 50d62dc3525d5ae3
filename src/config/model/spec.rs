//! One parameter's declaration: type, unit, range, bound, description, default, read-only and
//! where it applies; and the check of a value against it (`ParamSpec::check`).

use crate::config::params_file::ParamValue;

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
    /// What it means; its unit in brackets (`[m^2/s]`, `[1]` for a ratio), as [`Self::unit`].
    pub description: String,
    /// The unit (`m^2/s`, `1` for a ratio, empty for names, flags and choices).
    pub unit: &'static str,
    /// Settable only at start-up (parameter files and `-p`), not at run time.
    pub read_only: bool,
    /// Which runners it applies to (node-only parameters are accepted and checked by the headless
    /// runner, and have no effect there).
    pub runners: Runners,
    /// The advection fields (`advection.type` values) it applies to; empty: every scene.
    pub fields: &'static [&'static str],
    /// The numeric range.
    pub range: Range,
    /// For strings: the allowed values (empty = any).
    pub choices: Vec<String>,
    /// For arrays: the required length.
    pub length: Option<usize>,
    /// For strings: whether the empty string is allowed.
    pub allow_empty: bool,
    /// For strings: the longest value accepted \[bytes\] (every string is bounded,
    /// since a value is carried by every message that names it, e.g. `frame_id`).
    pub max_len: usize,
    /// Parameters that setting this one also sets (e.g. `accuracy` sets `solver.*` to the
    /// preset's values): `(name, value)` pairs for a given new value.
    pub sets_also: Option<SetsAlso>,
}

/// For a new value of a parameter, the `(name, value)` pairs of the parameters it also sets.
pub type SetsAlso = fn(&ParamValue) -> Vec<(String, ParamValue)>;

/// Which runners a parameter applies to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Runners {
    /// The node and the headless runner (the physics: `kappa`, `advection.*`, `accuracy`,
    /// `solver.*`).
    Both,
    /// The node only (tick loop, publishing, recording, the scene it loads).
    Node,
}

/// The bound of a string parameter unless declared otherwise \[bytes\].
pub const STRING_BOUND: usize = 256;

/// The bound of a path parameter \[bytes\] (`PATH_MAX` on Linux).
pub const PATH_BOUND: usize = 4096;

impl ParamSpec {
    fn new(name: &str, default: ParamValue, description: &str) -> Self {
        Self {
            name: name.to_owned(),
            ty: ParamType::of(&default),
            default,
            description: description.to_owned(),
            unit: "",
            read_only: false,
            runners: Runners::Node,
            fields: &[],
            range: Range::None,
            choices: Vec::new(),
            length: None,
            allow_empty: true,
            max_len: STRING_BOUND,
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
        self
    }
    /// Forbids the empty string.
    pub fn non_empty(mut self) -> Self {
        self.allow_empty = false;
        self
    }
    /// A path: a string bounded by [`PATH_BOUND`].
    pub fn path(mut self) -> Self {
        self.max_len = PATH_BOUND;
        self
    }
    /// Declares the unit (the description names it in brackets).
    pub fn unit(mut self, unit: &'static str) -> Self {
        self.unit = unit;
        self
    }
    /// The parameter is physics: it applies to the headless runner too.
    pub fn physics(mut self) -> Self {
        self.runners = Runners::Both;
        self
    }
    /// The parameter applies only to scenes with these advection fields.
    pub fn fields(mut self, fields: &'static [&'static str]) -> Self {
        self.fields = fields;
        self
    }
    /// Constraints the range cannot express (choices, lengths, bounds), in words: the
    /// descriptor's `additional_constraints`.
    pub fn constraints(&self) -> String {
        let mut c = Vec::new();
        if let Some(n) = self.length {
            c.push(format!("exactly {n} finite elements"));
        }
        if !self.choices.is_empty() {
            c.push(format!("one of: {}", self.choices.join(", ")));
        }
        if self.ty == ParamType::String {
            if !self.allow_empty {
                c.push("must not be empty".into());
            }
            c.push(format!("at most {} bytes", self.max_len));
        }
        if !self.fields.is_empty() {
            c.push(format!(
                "used with advection.type {}",
                self.fields.join(" | ")
            ));
        }
        c.join("; ")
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
                if s.len() > self.max_len {
                    return Err(format!(
                        "parameter '{name}': a value of {} bytes is longer than its bound of {} bytes",
                        s.len(),
                        self.max_len
                    ));
                }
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
