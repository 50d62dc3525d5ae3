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

use super::node::{self, NodeSetup, SceneLoader, Tap, apply_scene_defaults, domain_id_from_env};
use super::params::{ParamStore, otm_sim_specs};
use super::sim::Simulation;
use super::solver_sim::SolverSim;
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

/// Resolves the ROS arguments into a node setup: names, parameters, scene and solver.
pub fn prepare(ros: &RosArgs, tap: Option<Box<dyn Tap>>) -> anyhow::Result<Prepared> {
    let name = ros.node_name.clone().unwrap_or_else(|| NODE_NAME.into());
    let namespace = ros.namespace.clone().unwrap_or_else(|| "/".into());
    let fqn = ros.node_fqn(NODE_NAME);

    let mut overrides: Vec<ParamOverride> = Vec::new();
    if let Some(path) = find(DEFAULT_PARAMS) {
        let file = ParamsFile::load(&path).map_err(|e| anyhow!("{e}"))?;
        overrides.extend(file.params_for(&fqn));
    }
    overrides.extend(
        ros.resolve_overrides(&fqn, NODE_NAME)
            .map_err(|e| anyhow!("{e}"))?,
    );

    let scene_path = match overrides.iter().rev().find(|o| o.name == "scene") {
        Some(ParamOverride {
            value: ParamValue::String(s),
            ..
        }) if !s.is_empty() => PathBuf::from(s),
        Some(ParamOverride {
            value: ParamValue::String(_),
            ..
        })
        | None => DEFAULT_SCENES
            .iter()
            .find_map(|s| find(s))
            .ok_or_else(|| anyhow!("no default scene found ({})", DEFAULT_SCENES.join(", ")))?,
        Some(o) => bail!(
            "parameter 'scene' is a string (a scene file path), got {} {}",
            o.value.type_name(),
            o.value
        ),
    };
    let (sim, defaults) = SolverSim::from_scene(&scene_path)
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| format!("loading scene {}", scene_path.display()))?;

    let mut params = ParamStore::new(otm_sim_specs());
    apply_scene_defaults(&mut params, &defaults)
        .map_err(|e| anyhow!("scene {}: {e}", scene_path.display()))?;
    let unknown = params
        .apply_overrides(&overrides)
        .map_err(|e| anyhow!("{e}"))?;
    // An explicit `solver.*` value wins over the preset whatever the order they were given in
    // (an `accuracy` override resets every `solver.*` value), as in the headless runner.
    for o in overrides.iter().filter(|o| o.name.starts_with("solver.")) {
        params
            .set_initial(&o.name, o.value.clone())
            .map_err(|e| anyhow!("{e}"))?;
    }
    params
        .set_initial(
            "scene",
            ParamValue::String(scene_path.display().to_string()),
        )
        .map_err(|e| anyhow!("{e}"))?;

    // LoadScene reads only scene files under the allowed directories (config/scenes, the
    // start-up scene's directory, $OTM_SCENE_DIRS), and its errors quote no file content.
    let dirs = SceneDirs::node_default(&scene_path);
    let loader: SceneLoader = Arc::new(move |path: &str| {
        let file = dirs.resolve(path)?;
        let scene = Scene::load(&file).map_err(|e| remote_message(&e))?;
        let (sim, defaults) = SolverSim::from_loaded(&scene).map_err(|e| remote_message(&e))?;
        Ok((Box::new(sim) as Box<dyn Simulation>, defaults))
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
        let s = crate::ros::params::solver_settings(&p.setup.params);
        let precise = crate::solver::Settings::preset("precise").unwrap();
        assert_eq!(
            s.gamma, 1.5,
            "the explicit value, though given before the preset"
        );
        assert_eq!(s.scheme, precise.scheme, "the rest is the preset's");
        assert_eq!(s.threads, 2);
        assert_eq!(super::node::physics_params(&p.setup.params).solver, s);
    }

    /// One parameter file serves the node and the headless runner: every `solver.*` parameter
    /// of the node is a `-p` name the headless runner takes (at its default value).
    #[test]
    fn every_solver_parameter_is_a_headless_override() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("config/scenes/expanding_sphere_coarse.yaml");
        let mut scene = crate::config::scene::Scene::load(&path).unwrap();
        let specs = otm_sim_specs();
        let solver: Vec<_> = specs
            .iter()
            .filter(|s| s.name.starts_with("solver.") || s.name == "accuracy")
            .collect();
        assert_eq!(solver.len(), 11);
        for spec in solver {
            scene
                .apply_override(&ParamOverride {
                    name: spec.name.clone(),
                    value: spec.default.clone(),
                })
                .unwrap_or_else(|e| panic!("{}: {e}", spec.name));
        }
        assert_eq!(
            scene.settings().unwrap(),
            crate::solver::Settings::default()
        );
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
