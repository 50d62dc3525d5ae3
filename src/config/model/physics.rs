//! The physics of a run as one typed value: diffusivity, advection field, accuracy preset and
//! solver settings. Both runners read it from the parameter store ([`Physics::from_store`]), a
//! scene writes its own into the store ([`Physics::write_initial`]), and it is mapped onto the
//! solver here and nowhere else ([`Field::to_solver`]), with the checks the solver applies to a
//! new value ([`Physics::check`]).

use serde::Deserialize;

use super::SimError;
use super::store::ParamStore;
use super::table::{set_solver_initial, solver_settings};
use crate::config::params_file::ParamValue;
use crate::solver::advection::{Advection, AdvectionError};
use crate::solver::{Settings, Vector};

/// An advection field, in three components whatever the scene's dimension (2-D scenes use x, y
/// and the rotation about z). A scene file's `advection:` is this (`type:` selects; a vector of
/// two components means z = 0).
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Field {
    /// No field.
    #[default]
    None,
    /// Rigid motion u = w x (x - c) + v.
    Rigid {
        /// w \[rad/s\] (3 components; 2-D uses z).
        #[serde(default, deserialize_with = "vec3")]
        angular_velocity: [f64; 3],
        /// c \[m\].
        #[serde(default, deserialize_with = "vec3")]
        center: [f64; 3],
        /// v \[m/s\].
        #[serde(default, deserialize_with = "vec3")]
        velocity: [f64; 3],
    },
    /// LeVeque's time-reversing swirl in the cube of side `scale` at `center`.
    Swirl {
        /// Reversal period T \[s\]: the flow reverses at T/2 and returns everything at T.
        period: f64,
        /// Rate \[1/s\]; the peak speed is amplitude * scale.
        #[serde(default = "one")]
        amplitude: f64,
        /// Centre of the cube \[m\].
        #[serde(default, deserialize_with = "vec3")]
        center: [f64; 3],
        /// Side of the cube \[m\] (the cube is `center +- scale / 2`).
        scale: f64,
    },
}

fn one() -> f64 {
    1.0
}

/// A vector of 2 or 3 components as 3 (z = 0 for 2).
fn vec3<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 3], D::Error> {
    let v = Vec::<f64>::deserialize(d)?;
    match v.as_slice() {
        [x, y] => Ok([*x, *y, 0.0]),
        [x, y, z] => Ok([*x, *y, *z]),
        _ => Err(serde::de::Error::custom(format!(
            "needs 2 or 3 components, got {}",
            v.len()
        ))),
    }
}

impl Field {
    /// The `advection.type` value.
    pub fn kind(&self) -> &'static str {
        match self {
            Field::None => "none",
            Field::Rigid { .. } => "rigid",
            Field::Swirl { .. } => "swirl",
        }
    }

    /// The solver's field in `D` dimensions, validated as `Solver::set_advection` does. `Err`
    /// names the parameter (a component beyond the scene's dimension) or is the solver's reason.
    pub fn to_solver<const D: usize>(&self) -> Result<Advection<D>, SimError> {
        let vec = |name: &str, v: &[f64; 3]| -> Result<Vector<D>, SimError> {
            if v[D.min(3)..].iter().any(|c| *c != 0.0) {
                return Err(SimError::Parameter(format!(
                    "parameter 'advection.{name}': a {D}-D scene takes {D} components, got {v:?}"
                )));
            }
            Ok(Vector::<D>::from_fn(|i, _| v[i]))
        };
        let field = match self {
            Field::None => Advection::None,
            Field::Rigid {
                angular_velocity,
                center,
                velocity,
            } => Advection::Rigid {
                angular_velocity: *angular_velocity,
                center: vec("center", center)?,
                velocity: vec("velocity", velocity)?,
            },
            Field::Swirl {
                period,
                amplitude,
                center,
                scale,
            } => Advection::swirl(*period, *amplitude, vec("center", center)?, *scale),
        };
        field.validate().map_err(|e| {
            // The solver's reason, under the name of the parameter that carries the value.
            let name = match &e {
                AdvectionError::NonFinite { field, .. }
                | AdvectionError::NonPositive { field, .. } => field,
                AdvectionError::NotAboutZ { .. } => "angular_velocity",
                _ => "type",
            };
            SimError::Parameter(format!("parameter 'advection.{name}': {e}"))
        })?;
        Ok(field)
    }
}

/// What the physics is checked against: the scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SceneContext {
    /// 2 or 3.
    pub dimension: usize,
    /// Nodes of the discretisation (None before the solver is built).
    pub node_count: Option<usize>,
}

/// The parameters that change the physics.
#[derive(Clone, Debug, PartialEq)]
pub struct Physics {
    /// Diffusivity \[m^2/s\].
    pub kappa: f64,
    /// Decay rate lambda \[1/s\] (0: none).
    pub decay_rate: f64,
    /// The advection field.
    pub advection: Field,
    /// Accuracy preset name.
    pub accuracy: String,
    /// The solver settings (the preset's, with the `solver.*` parameters applied).
    pub solver: Settings,
}

impl Physics {
    /// The physics the parameters describe (values of the other field's parameters are kept in
    /// the store and unused).
    pub fn from_store(p: &ParamStore) -> Self {
        let advection = match p.string("advection.type") {
            "rigid" => Field::Rigid {
                angular_velocity: p.vector3("advection.angular_velocity"),
                center: p.vector3("advection.center"),
                velocity: p.vector3("advection.velocity"),
            },
            "swirl" => Field::Swirl {
                period: p.double("advection.period"),
                amplitude: p.double("advection.amplitude"),
                center: p.vector3("advection.center"),
                scale: p.double("advection.scale"),
            },
            _ => Field::None,
        };
        Self {
            kappa: p.double("kappa"),
            decay_rate: p.double("decay_rate"),
            advection,
            accuracy: p.string("accuracy").to_owned(),
            solver: solver_settings(p),
        }
    }

    /// Writes this physics as start-up values (a scene's, at start-up and on LoadScene): the
    /// parameters of the other fields go back to their declared defaults. Each value is checked
    /// against its declaration; `Err` names the parameter and the limit.
    pub fn write_initial(&self, p: &mut ParamStore) -> Result<(), String> {
        use ParamValue as V;
        for name in [
            "advection.angular_velocity",
            "advection.center",
            "advection.velocity",
            "advection.period",
            "advection.amplitude",
            "advection.scale",
        ] {
            let default = p
                .spec(name)
                .map(|s| s.default.clone())
                .ok_or_else(|| format!("parameter '{name}' is not declared"))?;
            p.set_initial(name, default)?;
        }
        p.set_initial("kappa", V::Double(self.kappa))?;
        p.set_initial("decay_rate", V::Double(self.decay_rate))?;
        p.set_initial("advection.type", V::String(self.advection.kind().into()))?;
        match &self.advection {
            Field::None => {}
            Field::Rigid {
                angular_velocity,
                center,
                velocity,
            } => {
                p.set_initial(
                    "advection.angular_velocity",
                    V::DoubleArray(angular_velocity.to_vec()),
                )?;
                p.set_initial("advection.center", V::DoubleArray(center.to_vec()))?;
                p.set_initial("advection.velocity", V::DoubleArray(velocity.to_vec()))?;
            }
            Field::Swirl {
                period,
                amplitude,
                center,
                scale,
            } => {
                p.set_initial("advection.period", V::Double(*period))?;
                p.set_initial("advection.amplitude", V::Double(*amplitude))?;
                p.set_initial("advection.center", V::DoubleArray(center.to_vec()))?;
                p.set_initial("advection.scale", V::Double(*scale))?;
            }
        }
        p.set_initial("accuracy", V::String(self.accuracy.clone()))?;
        set_solver_initial(p, &self.solver)
    }

    /// The checks the solver applies when it is given this physics (`Solver::set_kappa`,
    /// `set_decay_rate`, `set_advection`, `set_settings`), for the scene `c`: finite values, the field's kind and
    /// its values, components beyond the scene's dimension, the settings' limits.
    pub fn check(&self, c: &SceneContext) -> Result<(), SimError> {
        if !(self.kappa.is_finite() && self.kappa >= 0.0) {
            return Err(SimError::Parameter(format!(
                "parameter 'kappa': must be finite and >= 0 [m^2/s], got {}",
                self.kappa
            )));
        }
        if !(self.decay_rate.is_finite() && self.decay_rate >= 0.0) {
            return Err(SimError::Parameter(format!(
                "parameter 'decay_rate': must be finite and >= 0 [1/s], got {}",
                self.decay_rate
            )));
        }
        if let Some(n) = c.node_count
            && self.kappa > 0.0
            && n < c.dimension + 1
        {
            return Err(SimError::Parameter(format!(
                "parameter 'kappa': {n} nodes: diffusion needs at least {}",
                c.dimension + 1
            )));
        }
        match c.dimension {
            2 => self.advection.to_solver::<2>().map(drop)?,
            3 => self.advection.to_solver::<3>().map(drop)?,
            d => {
                return Err(SimError::Parameter(format!(
                    "the scene's dimension is {d}: must be 2 or 3"
                )));
            }
        }
        self.solver.validate()?;
        Ok(())
    }
}
