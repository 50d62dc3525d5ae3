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

#[test]
fn headless_bag_reads_back_and_matches_the_final_state() {
    let dir = scratch("bag");
    let bag = dir.join("run");
    let csv = dir.join("final.csv");
    let out = support::run_bounded(
        Command::new(support::otm_sim_bin())
            .current_dir(support::root())
            .args([
                "headless",
                "--scene",
                "config/scenes/expanding_sphere_coarse.yaml",
            ])
            .args(["--until", "0.1", "--snapshot-every", "0.025", "--quiet"])
            .arg("--bag")
            .arg(&bag)
            .arg("--final-csv")
            .arg(&csv)
            .args(["--ros-args", "-p", "kappa:=0.5", "-p", "accuracy:=draft"]),
        Duration::from_secs(120),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let final_state: Vec<Vec<f64>> = csv::Reader::from_path(&csv)
        .unwrap()
        .records()
        .map(|r| r.unwrap().iter().map(|v| v.parse().unwrap()).collect())
        .collect();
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

#[test]
fn bad_override_is_refused_with_its_name() {
    let out = support::run_bounded(
        Command::new(support::otm_sim_bin())
            .current_dir(support::root())
            .args([
                "headless",
                "--scene",
                "config/scenes/expanding_sphere_coarse.yaml",
            ])
            .args([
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
