//! Scene files (`config/scenes/*.yaml`): what is simulated. Validated with errors that name the
//! file, the key and the problem; an impossible scene is refused before anything runs.
//!
//! ```yaml
//! name: expanding_sphere_medium
//! dimension: 3                  # 2 or 3
//! container: {type: sphere, center: [0, 0, 0], radius: 7.0}
//! initial:                      # uniform density in a ball (disc in 2-D)
//!   center: [0, 0, 0]
//!   radius: 1.0
//!   density: 1.0                # [kg/m^D]
//!   mesh: medium                # coarse | medium | fine (the paper's Table I) | {spacing: 0.1}
//!   seed: 1
//! kappa: 1.0                    # [m^2/s]
//! decay_rate: 0.0               # [1/s], optional: masses decay as exp(-decay_rate t)
//! advection: {type: none}       # none | rigid | swirl
//! accuracy: balanced            # draft | balanced | precise
//! solver: {gamma: 1.8}          # optional overrides of the preset, same names as the node's
//!                               # `solver.*` parameters
//! end_time: 0.5                 # \[s\], the headless runner's default --until
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::config::model::{Field, Physics, SimError};
use crate::config::params_file::ParamValue;
use crate::mesh;
use crate::solver::advection::Advection;
use crate::solver::container::Container;
use crate::solver::{AnySolver, Settings, Setup, Solver, SolverError, Vector};

/// A scene file that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// YAML syntax, an unknown key or a wrong type.
    #[error("{path}: {message}")]
    Parse {
        /// File.
        path: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// A value out of its range.
    #[error("{path}: {key}: {problem}")]
    Invalid {
        /// File.
        path: PathBuf,
        /// Dotted key.
        key: String,
        /// What is wrong, with the limit.
        problem: String,
    },
    /// The solver refused the scene.
    #[error("{path}: {source}")]
    Solver {
        /// File.
        path: PathBuf,
        /// Why.
        source: SolverError,
    },
    /// The mesh could not be built.
    #[error("{path}: initial.mesh: {message}")]
    Mesh {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// The scene file's contents.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Scene name (used for bag names).
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// 2 or 3.
    pub dimension: u8,
    /// The domain.
    pub container: ContainerSpec,
    /// The initial density and its discretisation.
    pub initial: InitialSpec,
    /// Diffusivity [m^2/s].
    pub kappa: f64,
    /// Decay rate lambda [1/s] (>= 0; absent: 0, no decay).
    #[serde(default)]
    pub decay_rate: f64,
    /// Advection field (the parameter model's: `advection.*`).
    #[serde(default)]
    pub advection: Field,
    /// Accuracy preset.
    #[serde(default)]
    pub accuracy: Option<String>,
    /// Overrides of the preset's settings.
    #[serde(default)]
    pub solver: SolverOverrides,
    /// Default end time of a headless run \[s\].
    #[serde(default)]
    pub end_time: Option<f64>,
}

/// Container of a scene (`type:` selects).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ContainerSpec {
    /// No wall.
    None,
    /// A sphere (3-D) or disc (2-D).
    #[serde(alias = "disc")]
    Sphere {
        /// Centre \[m\].
        center: Vec<f64>,
        /// Radius \[m\].
        radius: f64,
    },
    /// Circular cylinder with axis z through the origin (3-D).
    Cylinder {
        /// Radius \[m\].
        radius: f64,
        /// Bottom \[m\].
        z_min: f64,
        /// Top \[m\].
        z_max: f64,
    },
    /// Hollow cylinder with a square (rectangular) cross section, axis z (3-D).
    SquareRing {
        /// Inner radius \[m\].
        inner_radius: f64,
        /// Outer radius \[m\].
        outer_radius: f64,
        /// Bottom \[m\].
        z_min: f64,
        /// Top \[m\].
        z_max: f64,
    },
    /// Annulus (2-D).
    Annulus {
        /// Centre \[m\].
        center: Vec<f64>,
        /// Inner radius \[m\].
        inner_radius: f64,
        /// Outer radius \[m\].
        outer_radius: f64,
    },
    /// Axis-aligned box.
    Box {
        /// Lower corner \[m\].
        min: Vec<f64>,
        /// Upper corner \[m\].
        max: Vec<f64>,
    },
}

/// The initial state: uniform density in a ball (disc in 2-D).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct InitialSpec {
    /// Ball centre \[m\].
    pub center: Vec<f64>,
    /// Ball radius \[m\].
    pub radius: f64,
    /// Density [kg/m^D].
    pub density: f64,
    /// Discretisation.
    pub mesh: MeshSpec,
    /// Seed of the mesh's jitter.
    #[serde(default = "default_seed")]
    pub seed: u64,
}

fn default_seed() -> u64 {
    1
}

/// Mesh of the initial ball: a named size of the paper's Table I or a uniform spacing.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum MeshSpec {
    /// `coarse`, `medium` or `fine`.
    Named(String),
    /// Equal surface and interior spacing \[m\].
    Uniform {
        /// Node spacing \[m\].
        spacing: f64,
    },
    /// A surface denser than the interior (see [`mesh::BallMesh::Graded`]).
    Graded {
        /// Boundary points.
        surface_points: usize,
        /// Interior lattice spacing \[m\].
        interior_spacing: f64,
        /// Lattice-to-boundary gap in interior spacings (dimensionless).
        margin: f64,
    },
}

/// The scene file's `solver:` overrides of its preset: `key: value` for the parameter
/// `solver.<key>`, in file order. Nothing about them is declared here: each is checked against
/// the parameter's declaration (`config/model/table.rs`: type, range, choices) and mapped onto
/// the settings as a `-p solver.<key>:=value` is ([`crate::config::model::solver_settings_with`]);
/// a whole number is taken for a double (`gamma: 2`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SolverOverrides(Vec<(String, ParamValue)>);

impl SolverOverrides {
    /// Sets `key` (without the `solver.` prefix) to `value`, replacing an earlier value.
    pub fn set(&mut self, key: &str, value: ParamValue) {
        match self.0.iter_mut().find(|(k, _)| k == key) {
            Some(entry) => entry.1 = value,
            None => self.0.push((key.to_owned(), value)),
        }
    }

    /// The value given for `key`, if any.
    pub fn get(&self, key: &str) -> Option<&ParamValue> {
        self.0.iter().find(|(k, _)| k == key).map(|(_, v)| v)
    }

    /// The overrides in file order, keys without the prefix.
    pub fn entries(&self) -> &[(String, ParamValue)] {
        &self.0
    }
}

impl<'de> Deserialize<'de> for SolverOverrides {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::{self, MapAccess, Visitor};
        /// One scalar: what a `solver.*` parameter can hold.
        struct Scalar(ParamValue);
        impl<'de> Deserialize<'de> for Scalar {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                struct V;
                impl Visitor<'_> for V {
                    type Value = Scalar;
                    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                        f.write_str("a number, a string or a boolean")
                    }
                    fn visit_bool<E>(self, v: bool) -> Result<Scalar, E> {
                        Ok(Scalar(ParamValue::Bool(v)))
                    }
                    fn visit_i64<E>(self, v: i64) -> Result<Scalar, E> {
                        Ok(Scalar(ParamValue::Integer(v)))
                    }
                    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Scalar, E> {
                        i64::try_from(v)
                            .map(|v| Scalar(ParamValue::Integer(v)))
                            .map_err(|_| E::custom(format!("{v} is out of the int64 range")))
                    }
                    fn visit_f64<E>(self, v: f64) -> Result<Scalar, E> {
                        Ok(Scalar(ParamValue::Double(v)))
                    }
                    fn visit_str<E>(self, v: &str) -> Result<Scalar, E> {
                        Ok(Scalar(ParamValue::String(v.to_owned())))
                    }
                }
                d.deserialize_any(V)
            }
        }
        struct M;
        impl<'de> Visitor<'de> for M {
            type Value = SolverOverrides;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a map of solver.* parameter names (without the prefix) to values")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<SolverOverrides, A::Error> {
                let mut out = SolverOverrides::default();
                while let Some((k, Scalar(v))) = m.next_entry::<String, Scalar>()? {
                    out.set(&k, v);
                }
                Ok(out)
            }
        }
        d.deserialize_map(M)
    }
}

/// A loaded, validated scene.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Where it came from.
    pub path: PathBuf,
    /// Its contents.
    pub file: SceneFile,
}

impl Scene {
    /// Reads and validates a scene file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, SceneError> {
        let path = path.as_ref().to_path_buf();
        // A regular file of bounded size, opened without blocking (a FIFO or /dev/zero is
        // refused, never read): see super::scene_file.
        let text = super::scene_file::read_limited(&path, super::scene_file::MAX_SCENE_BYTES)
            .map_err(|source| SceneError::Io {
                path: path.clone(),
                source,
            })?;
        Self::from_str(&text, path)
    }

    /// Parses and validates scene text (`path` names it in errors).
    pub fn from_str(text: &str, path: PathBuf) -> Result<Self, SceneError> {
        let file: SceneFile =
            serde_saphyr::from_str_with_options(text, super::scene_file::yaml_options()).map_err(
                |e| SceneError::Parse {
                    path: path.clone(),
                    message: super::scene_file::explain_parse_in(&e.to_string(), &path),
                },
            )?;
        let scene = Self { path, file };
        scene.validate()?;
        Ok(scene)
    }

    fn invalid(&self, key: &str, problem: impl Into<String>) -> SceneError {
        SceneError::Invalid {
            path: self.path.clone(),
            key: key.into(),
            problem: problem.into(),
        }
    }

    /// Checks every value that can be checked without building anything.
    pub fn validate(&self) -> Result<(), SceneError> {
        let f = &self.file;
        if f.dimension != 2 && f.dimension != 3 {
            return Err(self.invalid("dimension", format!("must be 2 or 3, got {}", f.dimension)));
        }
        if !(f.kappa.is_finite() && f.kappa >= 0.0) {
            return Err(self.invalid(
                "kappa",
                format!("must be finite and >= 0 [m^2/s], got {}", f.kappa),
            ));
        }
        if !(f.decay_rate.is_finite() && f.decay_rate >= 0.0) {
            return Err(self.invalid(
                "decay_rate",
                format!("must be finite and >= 0 [1/s], got {}", f.decay_rate),
            ));
        }
        let i = &f.initial;
        if !(i.radius.is_finite() && i.radius > 0.0) {
            return Err(self.invalid(
                "initial.radius",
                format!(
                    "must be finite and > 0 (an empty region has no material), got {}",
                    i.radius
                ),
            ));
        }
        if !(i.density.is_finite() && i.density > 0.0) {
            return Err(self.invalid(
                "initial.density",
                format!("must be finite and > 0, got {}", i.density),
            ));
        }
        self.vector("initial.center", &i.center)?;
        match &i.mesh {
            MeshSpec::Named(n) if !["coarse", "medium", "fine"].contains(&n.as_str()) => {
                return Err(self.invalid(
                    "initial.mesh",
                    format!(
                        "unknown size '{n}' (expected coarse | medium | fine | {{spacing: h}})"
                    ),
                ));
            }
            MeshSpec::Uniform { spacing }
                if !(spacing.is_finite() && *spacing > 0.0 && *spacing < i.radius) =>
            {
                return Err(self.invalid(
                    "initial.mesh.spacing",
                    format!(
                        "must be in (0, initial.radius = {}), got {spacing}",
                        i.radius
                    ),
                ));
            }
            _ => {}
        }
        if let Some(t) = f.end_time
            && !(t.is_finite() && t >= 0.0)
        {
            return Err(self.invalid("end_time", format!("must be finite and >= 0 [s], got {t}")));
        }
        self.settings()?
            .validate()
            .map_err(|e| self.invalid("solver", e.to_string()))?;
        Ok(())
    }

    fn vector(&self, key: &str, v: &[f64]) -> Result<(), SceneError> {
        let d = self.file.dimension as usize;
        if v.len() != d && v.len() != 3 {
            return Err(self.invalid(key, format!("needs {d} components, got {}", v.len())));
        }
        if v.iter().any(|c| !c.is_finite()) {
            return Err(self.invalid(key, "components must be finite"));
        }
        Ok(())
    }

    /// The settings of the scene's accuracy preset (default `balanced`).
    pub fn preset_settings(&self) -> Result<Settings, SceneError> {
        let name = self.file.accuracy.as_deref().unwrap_or("balanced");
        Settings::preset(name).ok_or_else(|| {
            self.invalid(
                "accuracy",
                format!("unknown preset '{name}' (expected draft | balanced | precise)"),
            )
        })
    }

    /// The solver settings: preset, then the scene's overrides, each checked against its
    /// declaration (the error names the file, `solver` and the parameter's limit).
    pub fn settings(&self) -> Result<Settings, SceneError> {
        self.preset_settings()?;
        let accuracy = self.file.accuracy.as_deref().unwrap_or("balanced");
        crate::config::model::solver_settings_with(accuracy, self.file.solver.entries())
            .map_err(|problem| self.invalid("solver", problem))
    }

    /// Builds the solver of this scene with its own physics.
    pub fn build(&self) -> Result<AnySolver, SimError> {
        self.build_with(&self.physics()?)
    }

    /// Builds the solver of this scene (container and initial state) with `physics` (the
    /// parameters' : [`crate::config::model::resolve`]).
    pub fn build_with(&self, physics: &Physics) -> Result<AnySolver, SimError> {
        match self.file.dimension {
            2 => Ok(AnySolver::D2(Box::new(self.build_dim::<2>(physics)?))),
            _ => Ok(AnySolver::D3(Box::new(self.build_dim::<3>(physics)?))),
        }
    }

    fn vec_d<const D: usize>(&self, key: &str, v: &[f64]) -> Result<Vector<D>, SceneError> {
        self.vector(key, v)?;
        if v.len() > D && v[D..].iter().any(|c| *c != 0.0) {
            return Err(self.invalid(key, format!("a {D}-D scene takes {D} components")));
        }
        Ok(Vector::<D>::from_fn(|i, _| v[i]))
    }

    /// The container in `D` dimensions.
    pub fn container<const D: usize>(&self) -> Result<Container<D>, SceneError> {
        let c = match &self.file.container {
            ContainerSpec::None => Container::Unbounded,
            ContainerSpec::Sphere { center, radius } => Container::Ball {
                center: self.vec_d::<D>("container.center", center)?,
                radius: *radius,
            },
            ContainerSpec::Cylinder {
                radius,
                z_min,
                z_max,
            } => Container::Cylinder {
                radius: *radius,
                z_min: *z_min,
                z_max: *z_max,
            },
            ContainerSpec::SquareRing {
                inner_radius,
                outer_radius,
                z_min,
                z_max,
            } => Container::SquareRing {
                inner_radius: *inner_radius,
                outer_radius: *outer_radius,
                z_min: *z_min,
                z_max: *z_max,
            },
            ContainerSpec::Annulus {
                center,
                inner_radius,
                outer_radius,
            } => Container::Annulus {
                center: self.vec_d::<D>("container.center", center)?,
                inner_radius: *inner_radius,
                outer_radius: *outer_radius,
            },
            ContainerSpec::Box { min, max } => Container::Box {
                min: self.vec_d::<D>("container.min", min)?,
                max: self.vec_d::<D>("container.max", max)?,
            },
        };
        c.validate()
            .map_err(|e| self.invalid("container", e.to_string()))?;
        Ok(c)
    }

    /// The physics of the scene: its kappa, advection field, accuracy preset and solver
    /// settings (the preset with the `solver:` overrides). Both runners start from it
    /// ([`crate::config::model::resolve`]).
    pub fn physics(&self) -> Result<Physics, SceneError> {
        let advection = self.file.advection.clone();
        Ok(Physics {
            kappa: self.file.kappa,
            decay_rate: self.file.decay_rate,
            advection,
            accuracy: self
                .file
                .accuracy
                .clone()
                .unwrap_or_else(|| "balanced".into()),
            solver: self.settings()?,
        })
    }

    /// The scene's own advection field in `D` dimensions.
    pub fn advection<const D: usize>(&self) -> Result<Advection<D>, SimError> {
        self.physics()?.advection.to_solver::<D>()
    }

    /// The initial discretisation.
    pub fn discretisation<const D: usize>(
        &self,
    ) -> Result<crate::solver::Discretisation<D>, SceneError> {
        let i = &self.file.initial;
        let center = self.vec_d::<D>("initial.center", &i.center)?;
        let kind = match &i.mesh {
            MeshSpec::Named(n) => mesh::BallMesh::Paper(match n.as_str() {
                "coarse" => mesh::PaperSize::Coarse,
                "medium" => mesh::PaperSize::Medium,
                _ => mesh::PaperSize::Fine,
            }),
            MeshSpec::Uniform { spacing } => mesh::BallMesh::Uniform { spacing: *spacing },
            MeshSpec::Graded {
                surface_points,
                interior_spacing,
                margin,
            } => mesh::BallMesh::Graded {
                surface_points: *surface_points,
                interior_spacing: *interior_spacing,
                margin: *margin,
            },
        };
        mesh::ball::<D>(center, i.radius, &kind, i.seed).map_err(|e| SceneError::Mesh {
            path: self.path.clone(),
            message: e.to_string(),
        })
    }

    fn build_dim<const D: usize>(&self, physics: &Physics) -> Result<Solver<D>, SimError> {
        let container = self.container::<D>()?;
        let mut discretisation = self.discretisation::<D>()?;
        // solver::walls: the mesher scales its boundary nodes out by up to 1.5 % of the radius
        // (volume-exact mesh); a ball touching the wall (hollow cylinder, bucket) gets those put
        // on the wall. Farther out is the user's error, reported here.
        let tolerance = 0.02 * self.file.initial.radius;
        crate::solver::walls::fit_initial_nodes(&container, &mut discretisation.nodes, tolerance)
            .map_err(|(i, d)| {
            self.invalid(
                "initial",
                format!(
                    "mesh node {i} lies {d:e} m outside the container (more than 2 % of \
                         initial.radius): the initial ball must lie inside the container"
                ),
            )
        })?;
        let setup = Setup {
            discretisation,
            density: self.file.initial.density,
            kappa: physics.kappa,
            container,
            advection: physics.advection.to_solver::<D>()?,
            settings: physics.solver.clone(),
        };
        let solver_error = |source| {
            SimError::Scene(SceneError::Solver {
                path: self.path.clone(),
                source,
            })
        };
        let mut solver = Solver::new(setup).map_err(solver_error)?;
        solver
            .set_decay_rate(physics.decay_rate)
            .map_err(solver_error)?;
        Ok(solver)
    }
}
