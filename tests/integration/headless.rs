//! The headless runner end to end: a scene with `-p` overrides, run by the binary, recorded to a
//! bag that the independent readers (rosbags, mcap + mcap-ros2-support) read back; the last
//! recorded cloud equals the final state the runner wrote as CSV.

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use serde_json::Value;

use super::support;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("otm_headless_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// Reads the bag with one of the readers: rosbags takes the bag directory, mcap the file.
fn read_bag(script: &str, bag: &std::path::Path, dir: &std::path::Path) -> Value {
    let out_file = dir.join(format!("{script}.json"));
    let target = if script == "bag_mcap.py" {
        bag.join(format!(
            "{}_0.mcap",
            bag.file_name().unwrap().to_str().unwrap()
        ))
    } else {
        bag.to_path_buf()
    };
    let out = support::run_python(
        script,
        &[
            "--out",
            out_file.to_str().unwrap(),
            target.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert!(
        out.status.success(),
        "{script} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&std::fs::read(&out_file).unwrap()).expect("JSON");
    // bag_mcap.py prints one result per file.
    if let Value::Array(mut files) = v {
        files.remove(0)
    } else {
        v
    }
}

/// The rows of a successful run's `--final-csv`.
fn final_state(out: &std::process::Output, csv: &std::path::Path) -> Vec<Vec<f64>> {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    csv::Reader::from_path(csv)
        .unwrap()
        .records()
        .map(|r| r.unwrap().iter().map(|v| v.parse().unwrap()).collect())
        .collect()
}

#[test]
fn headless_bag_reads_back_and_matches_the_final_state() {
    let dir = scratch("bag");
    let bag = dir.join("run");
    let csv = dir.join("final.csv");
    let out = support::run_bounded(
        support::headless("expanding_sphere_coarse.yaml")
            .args(["--until", "0.1", "--snapshot-every", "0.025", "--quiet"])
            .arg("--bag")
            .arg(&bag)
            .arg("--final-csv")
            .arg(&csv)
            .args(["--ros-args", "-p", "kappa:=0.5", "-p", "accuracy:=draft"]),
        Duration::from_secs(120),
    );
    let final_state = final_state(&out, &csv);
    for script in ["bag_rosbags.py", "bag_mcap.py"] {
        let v = read_bag(script, &bag, &dir);
        let msgs = v["messages"].as_array().expect("messages");
        let clouds: Vec<&Value> = msgs
            .iter()
            .filter(|m| m["topic"] == "/otm_sim/material_points")
            .collect();
        // Initial state + one snapshot every 0.025 s up to 0.1 s.
        assert_eq!(clouds.len(), 5, "{script}");
        let last = &clouds[4]["value"];
        assert_eq!(
            last["stamp"],
            serde_json::json!([0, 100_000_000]),
            "{script}"
        );
        // publish.density_smoothed is off by default: the six fields only.
        assert_eq!(last["columns"].as_object().unwrap().len(), 6, "{script}");
        assert_eq!(last["point_step"], 24, "{script}");
        for (k, name) in ["x", "y", "z", "density", "volume", "mass"]
            .iter()
            .enumerate()
        {
            let col = last["columns"][*name].as_array().unwrap();
            assert_eq!(col.len(), final_state.len());
            for (g, row) in col.iter().zip(&final_state) {
                // The cloud carries FLOAT32; the CSV the f64 state printed with {:e} (exact).
                assert_eq!(
                    g.as_f64().unwrap(),
                    f64::from(row[k] as f32),
                    "{script} {name}"
                );
            }
        }
        let status: Vec<&Value> = msgs
            .iter()
            .filter(|m| m["topic"] == "/otm_sim/status")
            .collect();
        assert_eq!(status.len(), 5);
        assert_eq!(
            status[4]["value"]["kappa"], 0.5,
            "the -p override reached the solver"
        );
        assert_eq!(status[4]["value"]["accuracy"], "draft");
        assert_eq!(
            msgs.len(),
            20,
            "{script}: clock, status, diagnostics and cloud x 5"
        );
    }
}

/// `-p publish.density_smoothed:=true` puts the seventh field `density_smoothed` (after `mass`,
/// offset 24) into every recorded cloud, read back by both readers; the last cloud's values are
/// the estimator's on the final state (`--final-csv`, printed exactly), as FLOAT32.
#[test]
fn headless_bag_carries_density_smoothed_when_asked() {
    let dir = scratch("smoothed");
    let bag = dir.join("run");
    let csv = dir.join("final.csv");
    let out = support::run_bounded(
        support::headless("expanding_sphere_coarse.yaml")
            .args(["--until", "0.05", "--snapshot-every", "0.05", "--quiet"])
            .arg("--bag")
            .arg(&bag)
            .arg("--final-csv")
            .arg(&csv)
            .args([
                "--ros-args",
                "-p",
                "publish.density_smoothed:=true",
                "-p",
                "publish.density_smoothed_neighbors:=30",
            ]),
        Duration::from_secs(120),
    );
    let state = final_state(&out, &csv);
    let points: Vec<[f64; 3]> = state.iter().map(|r| [r[0], r[1], r[2]]).collect();
    let col = |k: usize| state.iter().map(|r| r[k]).collect::<Vec<f64>>();
    let expected = otm_sim::solver::smoothing::smoothed_density_all(&points, &col(5), &col(4), 30);
    // The fit differs from m / v (else the field would say nothing).
    assert!(
        expected
            .iter()
            .zip(col(3))
            .any(|(s, r)| (s - r).abs() > 1e-3 * r)
    );
    for script in ["bag_rosbags.py", "bag_mcap.py"] {
        let v = read_bag(script, &bag, &dir);
        let clouds: Vec<&Value> = v["messages"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|m| m["topic"] == "/otm_sim/material_points")
            .collect();
        assert_eq!(clouds.len(), 2, "{script}: initial and final");
        for c in &clouds {
            assert_eq!(c["value"]["point_step"], 28, "{script}");
            assert_eq!(c["value"]["columns"].as_object().unwrap().len(), 7);
        }
        let got = clouds[1]["value"]["columns"]["density_smoothed"]
            .as_array()
            .expect("density_smoothed");
        assert_eq!(got.len(), expected.len());
        for (p, (g, e)) in got.iter().zip(&expected).enumerate() {
            assert_eq!(g.as_f64().unwrap(), f64::from(*e as f32), "{script} MP {p}");
        }
    }
}

#[test]
fn bad_override_is_refused_with_its_name() {
    let out = support::run_bounded(
        support::headless("expanding_sphere_coarse.yaml").args([
            "--until",
            "0.1",
            "--quiet",
            "--ros-args",
            "-p",
            "kappa:=-1.0",
        ]),
        Duration::from_secs(60),
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    // The declared range, as the node says it.
    assert!(err.contains("kappa") && err.contains("[0, 1000]"), "{err}");
}

#[test]
fn bad_scene_names_file_key_and_limit() {
    let dir = scratch("scene");
    let cases = [
        ("gamma: 0.0", "solver", "gamma"),
        ("unknown_key: 1", "unknown", "unknown_key"),
        ("initial_radius_zero", "initial.radius", "> 0"),
    ];
    for (i, (edit, key, detail)) in cases.iter().enumerate() {
        let base = std::fs::read_to_string(
            support::root().join("config/scenes/expanding_sphere_coarse.yaml"),
        )
        .unwrap();
        let text = match *edit {
            "initial_radius_zero" => base.replace("  radius: 1.0", "  radius: 0.0"),
            "gamma: 0.0" => format!("{base}solver: {{gamma: 0.0}}\n"),
            other => format!("{base}{other}\n"),
        };
        let path = dir.join(format!("bad{i}.yaml"));
        std::fs::write(&path, text).unwrap();
        let out = support::run_bounded(
            Command::new(support::otm_sim_bin())
                .args(["headless", "--scene"])
                .arg(&path)
                .args(["--until", "0.1", "--quiet"]),
            Duration::from_secs(60),
        );
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(path.to_str().unwrap()) && err.contains(key) && err.contains(detail),
            "case {edit}: {err}"
        );
    }
}

/// Runs the headless binary on `scene` with `args`; returns its output.
fn headless(scene: &str, args: &[&str], dir: &std::path::Path) -> std::process::Output {
    let _ = dir;
    support::run_bounded(
        Command::new(support::otm_sim_bin())
            .current_dir(support::root())
            .args(["headless", "--scene", scene, "--quiet"])
            .args(args),
        Duration::from_secs(300),
    )
}

/// The clouds (stamp, columns) and the status steps of a bag, in order.
fn clouds_and_steps(v: &Value) -> (Vec<Value>, Vec<Value>) {
    let msgs = v["messages"].as_array().expect("messages");
    let of = |topic: &str| -> Vec<Value> {
        msgs.iter()
            .filter(|m| m["topic"] == topic)
            .map(|m| m["value"].clone())
            .collect()
    };
    (
        of("/otm_sim/material_points"),
        of("/otm_sim/status")
            .iter()
            .map(|s| serde_json::json!([s["sim_time"], s["step"]]))
            .collect(),
    )
}

/// Results do not depend on how often a run is sampled. Four snapshot
/// settings (none, 0.025 s, 0.01 s, 1e10 s) give the same final state byte for byte (the CSV
/// prints every f64 exactly), and two bags sample the same state at the step end they have in
/// common (the first at or after 0.05 s, a multiple of both intervals). On main the runner
/// ended a step on every snapshot time, and these states differed.
#[test]
fn sampling_does_not_change_the_results() {
    let dir = scratch("sampling");
    let scene = "config/scenes/expanding_sphere_coarse.yaml";
    let common = [
        "--until",
        "0.1",
        "--ros-args",
        "-p",
        "kappa:=0.5",
        "-p",
        "accuracy:=draft",
    ];
    let mut finals = Vec::new();
    for (name, every) in [
        ("none", None),
        ("a", Some("0.025")),
        ("b", Some("0.01")),
        ("c", Some("1e10")),
    ] {
        let csv = dir.join(format!("{name}.csv"));
        let bag = dir.join(name);
        let mut args: Vec<&str> = vec!["--final-csv", csv.to_str().unwrap()];
        if let Some(e) = every {
            args.extend(["--snapshot-every", e, "--bag", bag.to_str().unwrap()]);
        }
        // The options before --ros-args.
        let mut all = args.clone();
        all.extend(common);
        let out = headless(scene, &all, &dir);
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        finals.push((name, std::fs::read(&csv).unwrap()));
    }
    for (name, f) in &finals[1..] {
        assert!(
            *f == finals[0].1,
            "final state with snapshots '{name}' differs"
        );
    }
    let (a_clouds, a_steps) = clouds_and_steps(&read_bag("bag_mcap.py", &dir.join("a"), &dir));
    let (b_clouds, b_steps) = clouds_and_steps(&read_bag("bag_mcap.py", &dir.join("b"), &dir));
    // Sampling times are step ends: the first at or after each multiple of the interval.
    let first_at_or_after = |steps: &[Value], t: f64| {
        steps
            .iter()
            .position(|s| s[0].as_f64().unwrap() >= t - 1e-12)
            .unwrap()
    };
    let ia = first_at_or_after(&a_steps, 0.05);
    let ib = first_at_or_after(&b_steps, 0.05);
    assert_eq!(
        a_steps[ia], b_steps[ib],
        "the common sample is the same step"
    );
    assert!(a_steps[ia][0].as_f64().unwrap() < 0.1, "{:?}", a_steps[ia]);
    assert_eq!(a_clouds[ia], b_clouds[ib], "the state at the common sample");
    // b samples at least as often as a, and both end on the final state.
    assert!(
        b_clouds.len() >= a_clouds.len(),
        "{} {}",
        b_clouds.len(),
        a_clouds.len()
    );
    assert_eq!(a_clouds.last(), b_clouds.last());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A headless bag written into a full file system (a 2 MiB tmpfs mounted in
/// a user + mount namespace) ends readable by rosbags and mcap with every message that fits:
/// the MCAP holds what was written up to the failure, not only the chunks before the last
/// flush, the tmpfs has no room left for another cloud, metadata.yaml counts exactly what the
/// MCAP holds, no temporary file is left, the error names the file and the errno, and with
/// `--continue-without-bag` the simulation went on to its end (its final state equals a run
/// without a bag; without the flag it stops at once: robust.rs).
#[test]
fn a_headless_bag_on_a_full_tmpfs_keeps_everything_that_fits() {
    let dir = scratch("tmpfs");
    std::fs::create_dir_all(dir.join("full")).unwrap();
    let scene = "config/scenes/disc_2d.yaml";
    let run = ["--until", "8", "--snapshot-every", "1e-6"];
    let reference = dir.join("reference.csv");
    let mut args = vec!["--final-csv", reference.to_str().unwrap()];
    args.extend(run);
    let out = headless(scene, &args, &dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let bag = dir.join("full/bag");
    let copy = dir.join("bag");
    let csv = dir.join("final.csv");
    // Inside the namespace: mount, run (its status printed), report the free space, copy the
    // bag out of the tmpfs (which vanishes with the namespace).
    let script = format!(
        "mount -t tmpfs -o size=2m tmpfs '{full}'; \
         '{bin}' headless --scene {scene} --quiet {run} --final-csv '{csv}' --bag '{bag}' \
         --continue-without-bag; \
         echo RC=$?; echo FREE=$(stat -f -c '%a*%S' '{full}' | bc); ls -a '{bag}'; \
         cp -r '{bag}' '{copy}'",
        full = dir.join("full").display(),
        bin = support::otm_sim_bin().display(),
        run = run.join(" "),
        csv = csv.display(),
        bag = bag.display(),
        copy = copy.display(),
    );
    let out = support::run_bounded(
        &mut support::in_private_mounts(&script),
        Duration::from_secs(300),
    );
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        stdout.contains("RC=1"),
        "the failure is the run's status\n{stdout}\n{stderr}"
    );
    let mcap = bag.join("bag_0.mcap");
    assert!(
        stderr.contains(&format!(
            "{}: No space left on device (os error 28)",
            mcap.display()
        )),
        "{stderr}"
    );
    assert!(!stdout.contains(".tmp"), "{stdout}");
    // The simulation went on to its end: the same final state as without a bag.
    assert!(std::fs::read(&csv).unwrap() == std::fs::read(&reference).unwrap());

    // The MCAP read as a stream (it has no summary: a footer without one), to its end.
    let out_file = dir.join("stream.json");
    let out = support::run_python(
        "bag_mcap.py",
        &[
            "--out",
            out_file.to_str().unwrap(),
            "--stream",
            copy.join("bag_0.mcap").to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&std::fs::read(&out_file).unwrap()).unwrap();
    let by_mcap = v[0].clone();
    assert!(by_mcap["error"].is_null(), "{}", by_mcap["error"]);
    let by_rosbags = read_bag("bag_rosbags.py", &copy, &dir);
    let (clouds, steps) = clouds_and_steps(&by_mcap);
    let (r_clouds, r_steps) = clouds_and_steps(&by_rosbags);
    assert_eq!(steps, r_steps);
    assert_eq!(clouds.len(), r_clouds.len());
    let in_mcap = by_mcap["messages"].as_array().unwrap().len() as u64;
    let counted = by_rosbags["metadata_yaml"]["rosbag2_bagfile_information"]["message_count"]
        .as_u64()
        .unwrap();
    assert_eq!(in_mcap, counted, "metadata.yaml counts what the MCAP holds");
    // Every snapshot in order from the start (the runner records one per step here).
    for (k, s) in steps.iter().enumerate() {
        assert_eq!(s[1].as_u64().unwrap(), k as u64, "{steps:?}");
    }
    // Everything up to the failure: the tmpfs has less room left than one more snapshot's
    // cloud (the last cloud's size) plus the 4 KiB the writer gives back per metadata.yaml
    // retry and a page of rounding each for the MCAP and metadata.yaml.
    let free: u64 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("FREE="))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("{stdout}"));
    let cloud_bytes = 24 * clouds.last().unwrap()["width"].as_u64().unwrap();
    assert!(
        free < cloud_bytes + 3 * 4096,
        "{free} bytes left, a cloud is {cloud_bytes}: more would have fit"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
