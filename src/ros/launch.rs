//! `otm_sim [--ros-args ...]`: the node as an application.
//!
//! Start-up order of parameter values (later wins): declared defaults, the scene's (`kappa`,
//! `advection.*`, `accuracy` and the `solver.*` values of its preset and `solver:` overrides),
//! `config/otm_sim.yaml` if present, each `--params-file` in order, each `-p` in order; an
//! explicit `solver.*` value wins over an `accuracy` given after it. Topic remaps (`-r FROM:=TO`)
//! go to the node. The scene is the `scene` parameter (read-only at run time; `-p scene:=FILE`), default
//! `config/scenes/bucket.yaml`, else `config/scenes/expanding_sphere_coarse.yaml`. Node name and
//! namespace from `-r __node:=NAME -r __ns:=/NS`, domain from `ROS_DOMAIN_ID`. SIGINT/SIGTERM stop
//! the node cleanly (the simulation thread is joined, the recorder tap is dropped in order).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context as _, anyhow, bail};

use super::node::{self, NodeSetup, SceneLoader, Tap, domain_id_from_env};
use super::simulation::SolverSim;
use super::tick_loop::Simulation;
use crate::config::model::{
    ParamStore, Physics, Resolved, SceneContext, SimError, declarations, resolve,
};
use crate::config::params_file::{ParamOverride, ParamValue, ParamsFile};
use crate::config::ros_args::RosArgs;
use crate::config::scene::Scene;
use crate::config::scene_file::{SceneDirs, remote_message};

/// The node's default base name.
pub const NODE_NAME: &str = "otm_sim";

/// The default parameter file, read when it exists (relative to the working directory).
pub const DEFAULT_PARAMS: &str = "config/otm_sim.yaml";

/// The default scenes, first existing wins.
pub const DEFAULT_SCENES: [&str; 2] = [
    "config/scenes/bucket.yaml",
    "config/scenes/expanding_sphere_coarse.yaml",
];

/// Finds a config-relative path in the working directory, else in the source tree.
fn find(rel: &str) -> Option<PathBuf> {
    let here = PathBuf::from(rel);
    if here.exists() {
        return Some(here);
    }
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
    src.exists().then_some(src)
}

/// Everything the node will start with, resolved from the command line (no DDS yet).
pub struct Prepared {
    /// The setup for [`node::run`].
    pub setup: NodeSetup,
    /// Undeclared parameter names given on the command line or in files (ignored, as rclcpp).
    pub unknown: Vec<String>,
}

/// The node's scene and start-up parameters from the ROS arguments (no solver yet): the
/// default parameter file, `--params-file`s and `-p`s, resolved by the parameter model as for
/// the headless runner ([`crate::config::model::resolve`]).
pub fn resolve_params(ros: &RosArgs) -> Result<(Scene, Resolved), SimError> {
    let fqn = ros.node_fqn(NODE_NAME);
    let mut overrides: Vec<ParamOverride> = Vec::new();
    if let Some(path) = find(DEFAULT_PARAMS) {
        let file = ParamsFile::load(&path).map_err(|e| SimError::Parameter(e.to_string()))?;
        overrides.extend(file.params_for(&fqn));
    }
    overrides.extend(
        ros.resolve_overrides(&fqn, NODE_NAME)
            .map_err(|e| SimError::Parameter(e.to_string()))?,
    );
    let scene_override = overrides.iter().rev().find(|o| o.name == "scene");
    if let Some(o) = scene_override {
        // The declaration's check first (type, bound), with the text any other parameter gets.
        let store = ParamStore::new(declarations());
        if let Some(Err(e)) = store.spec("scene").map(|s| s.check(&o.value)) {
            return Err(SimError::Parameter(e));
        }
    }
    let scene_path = match scene_override {
        Some(ParamOverride {
            value: ParamValue::String(s),
            ..
        }) if !s.is_empty() => PathBuf::from(s),
        Some(ParamOverride {
            value: ParamValue::String(_),
            ..
        })
        | None => DEFAULT_SCENES.iter().find_map(|s| find(s)).ok_or_else(|| {
            SimError::Unavailable(format!(
                "no default scene found ({})",
                DEFAULT_SCENES.join(", ")
            ))
        })?,
        Some(o) => {
            return Err(SimError::Parameter(format!(
                "parameter 'scene' is a string, got {}",
                o.value.type_name()
            )));
        }
    };
    let scene = Scene::load(&scene_path)?;
    let mut resolved = resolve(&scene, &overrides)?;
    resolved
        .params
        .set_initial(
            "scene",
            ParamValue::String(scene_path.display().to_string()),
        )
        .map_err(SimError::Parameter)?;
    Ok((scene, resolved))
}

/// Resolves the ROS arguments into a node setup: names, parameters, scene and solver.
pub fn prepare(ros: &RosArgs, tap: Option<Box<dyn Tap>>) -> anyhow::Result<Prepared> {
    let name = ros.node_name.clone().unwrap_or_else(|| NODE_NAME.into());
    let namespace = ros.namespace.clone().unwrap_or_else(|| "/".into());
    let (
        scene,
        Resolved {
            mut params,
            unknown,
        },
    ) = resolve_params(ros)?;
    let physics = Physics::from_store(&params);
    let solver = scene
        .build_with(&physics)
        .with_context(|| format!("building scene {}", scene.path.display()))?;
    params.set_context(SceneContext {
        dimension: solver.dimension(),
        node_count: Some(solver.report().node_count),
    });
    let sim = SolverSim::new(solver, physics);

    // LoadScene reads only scene files under the allowed directories (config/scenes, the
    // start-up scene's directory, $OTM_SCENE_DIRS), and its errors quote no file content.
    let dirs = SceneDirs::node_default(&scene.path);
    let loader: SceneLoader = Arc::new(move |path: &str| {
        let file = dirs.resolve(path)?;
        let scene = Scene::load(&file).map_err(|e| remote_message(&e))?;
        let (sim, physics) = SolverSim::from_loaded(&scene).map_err(|e| match e {
            SimError::Scene(e) => remote_message(&e),
            other => other.to_string(),
        })?;
        Ok((Box::new(sim) as Box<dyn Simulation>, physics))
    });
    Ok(Prepared {
        setup: NodeSetup {
            name,
            namespace,
            domain_id: domain_id_from_env()?,
            params,
            sim: Box::new(sim),
            loader: Some(loader),
            tap,
            // The solver has its own pool.
            threads: 0,
            remaps: ros.remaps.clone(),
        },
        unknown,
    })
}

/// Runs the node from the program's arguments (without the program name).
/// Builds the recorder for a prepared node (None: recording disabled).
pub type TapFactory = fn(&NodeSetup) -> anyhow::Result<Option<Box<dyn Tap>>>;

/// Runs the node; `make_tap` builds its recorder from the resolved parameters (the application
/// layer passes one; the ROS layer knows nothing of MCAP).
pub fn run(args: &[String], make_tap: Option<TapFactory>) -> anyhow::Result<()> {
    let (ros, rest) = RosArgs::split(args.iter().cloned()).map_err(|e| anyhow!("{e}"))?;
    if !rest.is_empty() {
        bail!(
            "unexpected arguments {rest:?}: the node takes only --ros-args ... (see otm_sim --help)"
        );
    }
    let mut prepared = prepare(&ros, None)?;
    for u in &prepared.unknown {
        eprintln!("otm_sim: warning: parameter '{u}' is not declared; ignored");
    }
    if let Some(tap) = make_tap {
        prepared.setup.tap = tap(&prepared.setup)?;
    }
    let shutdown = Arc::new(AtomicBool::new(false));
    let flag = shutdown.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
        .context("installing the SIGINT/SIGTERM handler")?;
    // A SIGINT/SIGTERM during start-up, noted by crate::app::signals (installed first thing in
    // main): the node stops at once and finishes its bag (a signal there killed the process
    // between the creation of the MCAP file and its first bytes).
    if crate::app::signals::received().is_some() {
        shutdown.store(true, Ordering::SeqCst);
    }
    node::run(prepared.setup, shutdown)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_values_then_files_then_p_overrides() {
        let scene = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("config/scenes/expanding_sphere_coarse.yaml");
        let (ros, _) = RosArgs::split([
            "--ros-args".to_string(),
            "-p".into(),
            format!("scene:={}", scene.display()),
            "-p".into(),
            "advection.type:=rigid".into(),
            "-p".into(),
            "bogus:=1".into(),
            "-r".into(),
            "__ns:=/lab".into(),
        ])
        .unwrap();
        let p = prepare(&ros, None).unwrap();
        let params = &p.setup.params;
        // The scene's kappa (1.0) and accuracy, the -p advection type, the default-file rate.
        assert_eq!(params.double("kappa"), 1.0);
        assert_eq!(params.string("accuracy"), "balanced");
        assert_eq!(params.string("advection.type"), "rigid");
        assert_eq!(params.double("rate_hz"), 30.0);
        assert_eq!(params.string("scene"), scene.display().to_string());
        assert_eq!(p.unknown, ["bogus"]);
        assert_eq!(p.setup.namespace, "/lab");
        assert_eq!(p.setup.name, "otm_sim");
    }

    #[test]
    fn explicit_solver_values_win_over_the_preset_in_any_order() {
        let scene = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("config/scenes/expanding_sphere_coarse.yaml");
        let (ros, _) = RosArgs::split([
            "--ros-args".to_string(),
            "-p".into(),
            format!("scene:={}", scene.display()),
            "-p".into(),
            "solver.gamma:=1.5".into(),
            "-p".into(),
            "accuracy:=precise".into(),
            "-p".into(),
            "solver.threads:=2".into(),
        ])
        .unwrap();
        let p = prepare(&ros, None).unwrap();
        let s = crate::config::model::solver_settings(&p.setup.params);
        let precise = crate::solver::Settings::preset("precise").unwrap();
        assert_eq!(
            s.gamma, 1.5,
            "the explicit value, though given before the preset"
        );
        assert_eq!(s.scheme, precise.scheme, "the rest is the preset's");
        assert_eq!(s.threads, 2);
        assert_eq!(Physics::from_store(&p.setup.params).solver, s);
    }

    #[test]
    fn errors_name_the_problem() {
        let (ros, _) =
            RosArgs::split(["--ros-args", "-p", "scene:=/nonexistent/scene.yaml"]).unwrap();
        let e = prepare(&ros, None).err().unwrap();
        assert!(
            format!("{e:#}").contains("/nonexistent/scene.yaml"),
            "{e:#}"
        );
        let scene = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("config/scenes/expanding_sphere_coarse.yaml");
        let (ros, _) = RosArgs::split([
            "--ros-args".to_string(),
            "-p".into(),
            format!("scene:={}", scene.display()),
            "-p".into(),
            "kappa:=1".into(),
        ])
        .unwrap();
        let e = prepare(&ros, None).err().unwrap().to_string();
        assert!(e.contains("{double}") && e.contains("{integer}"), "{e}");
    }
}
