//! One parameter model for both runners: every declared parameter goes through the
//! node's start-up (`ros::launch::resolve_params`) and the headless runner's
//! (`app::headless::prepare`) with the same outcome and the same message; the headless runner
//! (the binary) takes what the node takes; strings are bounded.

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use otm_sim::app::headless::{self, HeadlessArgs};
use otm_sim::config::model::{ParamSpec, Range, declarations};
use otm_sim::config::params_file::{ParamOverride, ParamValue};
use otm_sim::config::ros_args::RosArgs;
use otm_sim::ros::params::{ParamStore, otm_sim_specs};

use super::support;

fn scene(file: &str) -> PathBuf {
    support::root().join("config/scenes").join(file)
}

/// Values to try for a declaration: its default, the wrong type, each side of its range, a
/// string one byte over its bound, a string outside its choices, an array of the wrong length.
fn trials(spec: &ParamSpec) -> Vec<ParamValue> {
    let mut v = vec![spec.default.clone()];
    v.push(match &spec.default {
        ParamValue::Double(_) => ParamValue::Integer(1),
        _ => ParamValue::Double(1.0),
    });
    match spec.range {
        Range::Float { from, to, .. } => match &spec.default {
            ParamValue::Double(_) => {
                v.extend([from, to, from - 1.0, to * 2.0 + 1.0, f64::NAN].map(ParamValue::Double))
            }
            ParamValue::DoubleArray(d) => {
                for x in [from, to * 2.0 + 1.0, f64::INFINITY] {
                    v.push(ParamValue::DoubleArray(vec![x; d.len()]));
                }
            }
            _ => {}
        },
        Range::Integer { from, to, .. } => {
            v.extend([from, to, from - 1, to.saturating_add(1)].map(ParamValue::Integer))
        }
        Range::None => {}
    }
    match &spec.default {
        ParamValue::String(_) => {
            v.push(ParamValue::String("x".repeat(spec.max_len + 1)));
            v.push(ParamValue::String(String::new()));
            v.push(ParamValue::String("not_a_choice".into()));
            v.extend(spec.choices.iter().map(|c| ParamValue::String(c.clone())));
        }
        ParamValue::DoubleArray(d) => {
            v.push(ParamValue::DoubleArray(vec![0.0; d.len() + 1]));
            v.push(ParamValue::DoubleArray(vec![]));
        }
        ParamValue::Bool(b) => v.push(ParamValue::Bool(!b)),
        _ => {}
    }
    v
}

fn node(scene_file: &str, o: &ParamOverride) -> Result<(), String> {
    let ros = RosArgs {
        overrides: vec![
            (
                None,
                ParamOverride {
                    name: "scene".into(),
                    value: ParamValue::String(scene(scene_file).display().to_string()),
                },
            ),
            (None, o.clone()),
        ],
        ..RosArgs::default()
    };
    otm_sim::ros::launch::resolve_params(&ros)
        .map(drop)
        .map_err(|e| e.to_string())
}

fn headless_args(scene_file: &str, overrides: Vec<ParamOverride>) -> HeadlessArgs {
    HeadlessArgs {
        scene: scene(scene_file),
        until: None,
        diagnostics_csv: None,
        final_csv: None,
        report_every: 0,
        bag: None,
        snapshot_every: None,
        max_bag_size: None,
        max_bag_duration: None,
        continue_without_bag: false,
        quiet: true,
        overrides,
    }
}

fn headless(scene_file: &str, o: &ParamOverride) -> Result<(), String> {
    headless::prepare(&headless_args(scene_file, vec![o.clone()]))
        .map(drop)
        .map_err(|e| e.to_string())
}

/// Every declared parameter (but `scene`, which names the file: `--scene` in the headless
/// runner) at every trial value, on a 2-D and a 3-D scene: accepted by both runners or refused
/// by both with the same message. Refusals name the parameter.
#[test]
fn every_parameter_means_the_same_in_both_runners() {
    let mut accepted = 0;
    let mut refused = 0;
    for scene_file in ["disc_2d.yaml", "expanding_sphere_coarse.yaml", "swirl.yaml"] {
        for spec in declarations() {
            if spec.name == "scene" {
                continue;
            }
            for value in trials(&spec) {
                let o = ParamOverride {
                    name: spec.name.clone(),
                    value: value.clone(),
                };
                let (n, h) = (node(scene_file, &o), headless(scene_file, &o));
                assert_eq!(n, h, "{scene_file}: -p {}:={value}", spec.name);
                match n {
                    Ok(()) => accepted += 1,
                    Err(e) => {
                        assert!(e.contains(&spec.name), "{}: {e}", spec.name);
                        refused += 1;
                    }
                }
            }
        }
    }
    // Both outcomes occur (the trials are not all refused, nor all taken).
    assert!(accepted > 100 && refused > 100, "{accepted} / {refused}");
}

/// `scene` selects the file in both runners: the node's `-p scene:=F`, the headless runner's
/// `--scene F`, which refuses a `-p scene` saying so.
#[test]
fn the_scene_parameter_is_the_headless_scene_option() {
    let o = ParamOverride {
        name: "scene".into(),
        value: ParamValue::String(scene("swirl.yaml").display().to_string()),
    };
    assert!(node("disc_2d.yaml", &o).is_ok());
    let e = headless("disc_2d.yaml", &o).unwrap_err();
    assert!(e.contains("--scene"), "{e}");
}

/// A value the solver would refuse for the scene is refused at start-up by both
/// runners, with the solver's reason (a z component on a 2-D scene, a rotation about x in 2-D).
#[test]
fn start_up_values_are_checked_against_the_scene() {
    for (name, value, needle) in [
        (
            "advection.velocity",
            ParamValue::DoubleArray(vec![0.0, 0.0, 1.0]),
            "a 2-D scene takes 2 components",
        ),
        (
            "advection.angular_velocity",
            ParamValue::DoubleArray(vec![1.0, 0.0, 4.0]),
            "z",
        ),
    ] {
        let o = ParamOverride {
            name: name.into(),
            value,
        };
        let e = headless("disc_2d.yaml", &o).unwrap_err();
        assert!(e.contains(needle), "{name}: {e}");
        assert_eq!(node("disc_2d.yaml", &o).unwrap_err(), e);
        // The same values on a 3-D scene are taken.
        assert!(headless("expanding_sphere_coarse.yaml", &o).is_ok());
    }
}

/// Every string parameter has a bound; one byte over it is refused with a
/// message naming the bound, at start-up and at run time, and nothing changes. (On main a 1 MB
/// `frame_id` was taken and carried by every cloud.)
#[test]
fn over_long_strings_are_refused_naming_the_bound() {
    let mut store = ParamStore::new(otm_sim_specs());
    let before = store.clone();
    let strings: Vec<_> = otm_sim_specs()
        .into_iter()
        .filter(|s| matches!(s.default, ParamValue::String(_)))
        .collect();
    assert!(strings.len() >= 8, "{}", strings.len());
    for spec in &strings {
        let long = ParamValue::String("a".repeat(spec.max_len + 1));
        let at_bound = ParamValue::String("a".repeat(spec.max_len));
        let bound = format!("bound of {} bytes", spec.max_len);
        let e = store
            .set_initial(&spec.name, long.clone())
            .expect_err(&spec.name);
        assert!(e.contains(&bound) && e.contains(&spec.name), "{e}");
        if !spec.read_only {
            let r = store.set(&[(spec.name.clone(), Some(long))]);
            let e = r[0].as_ref().expect_err(&spec.name);
            assert!(e.contains(&bound), "{e}");
        }
        // At the bound the length is not the reason (choices may still refuse it).
        if let Err(e) = ParamStore::new(otm_sim_specs()).set_initial(&spec.name, at_bound) {
            assert!(!e.contains("bound"), "{}: {e}", spec.name);
        }
        assert_eq!(store.get(&spec.name), before.get(&spec.name));
    }
    let frame = otm_sim_specs()
        .into_iter()
        .find(|s| s.name == "frame_id")
        .unwrap();
    assert_eq!(frame.max_len, 256);
}

fn run_headless(args: &[&str]) -> std::process::Output {
    support::run_bounded(
        Command::new(support::otm_sim_bin())
            .current_dir(support::root())
            .arg("headless")
            .args(args),
        Duration::from_secs(120),
    )
}

/// The headless runner takes the swirl parameters and `advection.type:=swirl`
/// (main refused them as unknown, and swirl as needing scene keys).
#[test]
fn headless_takes_the_swirl_parameters() {
    let out = run_headless(&[
        "--scene",
        "config/scenes/disc_2d.yaml",
        "--until",
        "0.002",
        "--quiet",
        "--ros-args",
        "-p",
        "advection.type:=swirl",
        "-p",
        "advection.period:=2.0",
        "-p",
        "advection.amplitude:=0.5",
        "-p",
        "advection.scale:=1.0",
        "-p",
        "advection.center:=[0.0, 0.0, 0.0]",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (_, params) = headless::prepare(&headless_args(
        "disc_2d.yaml",
        vec![
            ParamOverride {
                name: "advection.type".into(),
                value: ParamValue::String("swirl".into()),
            },
            ParamOverride {
                name: "advection.period".into(),
                value: ParamValue::Double(2.0),
            },
        ],
    ))
    .unwrap();
    let physics = otm_sim::config::model::Physics::from_store(&params);
    assert_eq!(
        physics.advection,
        otm_sim::config::model::Field::Swirl {
            period: 2.0,
            amplitude: 1.0,
            center: [0.0; 3],
            scale: 1.0
        }
    );
}

/// On a swirl scene, `-p advection.center:=C` re-centres the swirl: with the
/// scene's own centre the run is bitwise the run without the override (main replaced the swirl
/// by a zero rigid field: the MPs stood still).
#[test]
fn headless_center_on_a_swirl_scene_keeps_the_swirl() {
    let dir = std::env::temp_dir().join(format!("otm_params_swirl_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let run = |csv: &std::path::Path, extra: &[&str]| {
        let mut args = vec![
            "--scene",
            "config/scenes/swirl.yaml",
            "--until",
            "0.05",
            "--quiet",
            "--final-csv",
            csv.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let out = run_headless(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::fs::read_to_string(csv).unwrap()
    };
    let plain = run(&dir.join("plain.csv"), &[]);
    let centred = run(
        &dir.join("centred.csv"),
        &["--ros-args", "-p", "advection.center:=[0.5, 0.5, 0.0]"],
    );
    let still = run(
        &dir.join("still.csv"),
        &["--ros-args", "-p", "advection.type:=none"],
    );
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(
        plain, centred,
        "re-centring on its own centre changed the run"
    );
    assert_ne!(plain, still, "the swirl moved nothing in 0.05 s");
}

/// Kappa's declared range [0, 1e3] holds in the headless runner as in the
/// node (main's headless runner had no upper bound).
#[test]
fn kappa_above_its_range_is_refused_by_both_runners() {
    let out = run_headless(&[
        "--scene",
        "config/scenes/disc_2d.yaml",
        "--until",
        "0.0001",
        "--quiet",
        "--ros-args",
        "-p",
        "kappa:=2000.0",
    ]);
    assert!(!out.status.success(), "kappa 2000 was taken");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("kappa") && err.contains("[0, 1000]"), "{err}");
    let o = ParamOverride {
        name: "kappa".into(),
        value: ParamValue::Double(2000.0),
    };
    let e = node("disc_2d.yaml", &o).unwrap_err();
    assert!(err.contains(&e), "node: {e}\nheadless: {err}");
}

/// A value as a YAML scalar of a scene file.
fn yaml_scalar(v: &ParamValue) -> String {
    match v {
        ParamValue::Double(d) if d.is_nan() => ".nan".into(),
        ParamValue::Double(d) if d.is_infinite() => if *d > 0.0 { ".inf" } else { "-.inf" }.into(),
        ParamValue::Double(d) => format!("{d:?}"),
        ParamValue::Integer(i) => i.to_string(),
        ParamValue::Bool(b) => b.to_string(),
        ParamValue::String(s) => serde_json::to_string(s).unwrap(),
        other => panic!("not a scalar: {other:?}"),
    }
}

/// A scene file's `solver:` keys are the `solver.*` parameters, with nothing declared
/// twice: every `solver.*` declaration at every trial value is taken by a scene's `solver:` iff
/// `-p` takes it, with the same reason when refused and the same settings when taken (main
/// declared the keys, their choices and their mapping again in config/scene.rs, and took
/// `dt_factor: 100` that `-p` refuses). A whole number for a double is the double there (YAML
/// `gamma: 2`), where `-p` is typed as ROS 2 types it.
#[test]
fn a_scenes_solver_keys_are_the_declared_parameters() {
    use otm_sim::config::model::{Physics, resolve};
    use otm_sim::config::scene::Scene;
    let path = scene("expanding_sphere_coarse.yaml");
    let base = std::fs::read_to_string(&path).unwrap();
    let plain = Scene::load(&path).unwrap();
    let mut compared = (0, 0);
    for spec in declarations() {
        let Some(key) = spec.name.strip_prefix("solver.") else {
            continue;
        };
        for value in trials(&spec) {
            let text = format!("{base}solver: {{{key}: {}}}\n", yaml_scalar(&value));
            let from_scene = Scene::from_str(&text, path.clone())
                .map_err(|e| e.to_string())
                .and_then(|s| s.physics().map_err(|e| e.to_string()));
            let as_p = match (&spec.default, &value) {
                (ParamValue::Double(_), ParamValue::Integer(i)) => ParamValue::Double(*i as f64),
                _ => value.clone(),
            };
            let o = ParamOverride {
                name: spec.name.clone(),
                value: as_p,
            };
            let from_p = resolve(&plain, &[o])
                .map(|r| Physics::from_store(&r.params))
                .map_err(|e| e.to_string());
            match (&from_scene, &from_p) {
                (Ok(s), Ok(p)) => {
                    assert_eq!(s.solver, p.solver, "{key}: {value}");
                    compared.0 += 1;
                }
                (Err(s), Err(p)) => {
                    // A non-finite number is refused by the scene's YAML reader already (line
                    // and column), before the declaration is asked.
                    let non_finite = matches!(value, ParamValue::Double(d) if !d.is_finite());
                    assert!(
                        s.contains(path.to_str().unwrap())
                            && (s.contains(p.as_str())
                                || non_finite && s.contains("is not a finite number")),
                        "{key}: {value}: scene says {s:?}, -p says {p:?}"
                    );
                    compared.1 += 1;
                }
                _ => panic!("{key}: {value}: scene {from_scene:?}, -p {from_p:?}"),
            }
        }
    }
    assert!(compared.0 > 10 && compared.1 > 10, "{compared:?}");
    // The solver itself takes dt_factor 100 (tests/integration/extremes.rs gives it to the
    // solver directly); the declaration does not, and neither does a scene.
    let text = format!("{base}solver: {{dt_factor: 100.0}}\n");
    let e = Scene::from_str(&text, path.clone())
        .unwrap_err()
        .to_string();
    assert!(
        e.ends_with("solver: parameter 'solver.dt_factor': 100 is outside the range [0.0001, 10]"),
        "{e}"
    );
    let text = format!("{base}solver: {{dt_factr: 0.1}}\n");
    let e = Scene::from_str(&text, path.clone())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("unknown key 'dt_factr'") && e.contains("dt_factor"),
        "{e}"
    );
}
