//! The parameter values and their declarations: start-up values, (atomic) sets checked against
//! the declaration and then against the physics model of the scene, listing.

use std::collections::BTreeMap;

use super::physics::{Physics, SceneContext};
use super::spec::ParamSpec;
use crate::config::params_file::{ParamOverride, ParamValue};

/// What a successful set changed: `(name, old value, new value)`.
pub type Change = (String, ParamValue, ParamValue);

/// The parameter values and their declarations.
///
/// A run-time set is checked twice before anything changes: against the parameter's
/// declaration ([`ParamSpec::check`]), then the physics the store would then describe against
/// the scene ([`Physics::check`]: the checks the solver applies to a new kappa, field and
/// settings). A set that is answered successful is therefore one the solver takes.
#[derive(Debug, Clone)]
pub struct ParamStore {
    specs: BTreeMap<String, ParamSpec>,
    values: BTreeMap<String, ParamValue>,
    /// The scene the physics parameters apply to (None: not known yet, no model check).
    context: Option<SceneContext>,
}

impl ParamStore {
    /// A store with every declared parameter at its default.
    pub fn new(specs: Vec<ParamSpec>) -> Self {
        let values = specs
            .iter()
            .map(|s| (s.name.clone(), s.default.clone()))
            .collect();
        let specs = specs.into_iter().map(|s| (s.name.clone(), s)).collect();
        Self {
            specs,
            values,
            context: None,
        }
    }

    /// The scene the physics parameters apply to (set at start-up and by LoadScene): from now
    /// on a set is also checked against it.
    pub fn set_context(&mut self, context: SceneContext) {
        self.context = Some(context);
    }

    /// The scene the physics parameters apply to.
    pub fn context(&self) -> Option<&SceneContext> {
        self.context.as_ref()
    }

    /// Checks the physics these values describe against the scene (nothing before the scene is
    /// known). `Err` is the solver's reason, naming the parameter.
    pub fn check_model(&self) -> Result<(), String> {
        match &self.context {
            Some(c) => Physics::from_store(self)
                .check(c)
                .map_err(|e| e.to_string()),
            None => Ok(()),
        }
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
                let mut trial = self.clone();
                let changes = trial.set_one(name, value.as_ref())?;
                // What the solver would say of the result (dimension, field, settings).
                trial.check_model()?;
                *self = trial;
                Ok(changes)
            })
            .collect()
    }

    /// One parameter of a run-time set, checked against its declaration (not the model).
    fn set_one(&mut self, name: &str, value: Option<&ParamValue>) -> Result<Vec<Change>, String> {
        let value = value.ok_or_else(|| {
            format!("parameter '{name}' cannot be undeclared (PARAMETER_NOT_SET)")
        })?;
        self.check(name, value, true)?;
        let derived = self.derived(name, value);
        // Derived values come from the node's own tables: check them before anything changes, so
        // that a bad table cannot leave half a set behind.
        for (n, v) in &derived {
            self.check(n, v, false)?;
        }
        let old = self
            .values
            .insert(name.to_owned(), value.clone())
            .unwrap_or_else(|| value.clone());
        let mut changes = vec![(name.to_owned(), old, value.clone())];
        for (n, v) in derived {
            let old = self.values.insert(n.clone(), v.clone());
            if old.as_ref() != Some(&v) {
                changes.push((n.clone(), old.unwrap_or_else(|| v.clone()), v));
            }
        }
        Ok(changes)
    }

    /// `SetParametersAtomically`: all or nothing; the model is checked on the result as a whole
    /// (a field type and its values may change together). `Err` is the first reason.
    pub fn set_atomically(
        &mut self,
        params: &[(String, Option<ParamValue>)],
    ) -> Result<Vec<Change>, String> {
        let mut trial = self.clone();
        let mut changes = Vec::new();
        for (name, value) in params {
            changes.extend(trial.set_one(name, value.as_ref())?);
        }
        trial.check_model()?;
        *self = trial;
        Ok(changes)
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
