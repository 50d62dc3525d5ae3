//! The node's own recording: a node stopped with SIGINT or SIGTERM leaves a complete bag that
//! both independent readers read, with counts that agree across metadata.yaml and the messages;
//! a node killed with SIGKILL leaves an MCAP whose readable prefix the streaming reader
//! recovers; the node's first lines on stderr say where it records.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use super::support::{self, require_isolated_netns};

/// The scene the binary runs here.
fn scene() -> PathBuf {
    support::root().join("config/scenes/expanding_sphere_coarse.yaml")
}

/// The binary on [`scene`], recording under `dir`, with `extra` ROS arguments; its stderr goes
/// to `stderr` (None: discarded).
fn start_node(domain: u16, dir: &Path, extra: &[&str], stderr: Option<&Path>) -> support::Guarded {
    let mut cmd = Command::new(support::otm_sim_bin());
    cmd.arg("--ros-args")
        .arg("-p")
        .arg(format!("scene:={}", scene().display()))
        .args(["-p", "rate_hz:=20.0", "-p", "real_time_factor:=0.01"])
        .arg("-p")
        .arg(format!("recording.directory:={}", dir.display()))
        .args(["-p", "diagnostic_updater.period:=0.2"])
        .args(extra)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stdout(Stdio::null())
        .stderr(match stderr {
            Some(p) => Stdio::from(std::fs::File::create(p).expect("stderr file")),
            None => Stdio::null(),
        });
    support::Guarded(cmd.spawn().expect("spawn otm_sim"))
}

/// The one bag directory the node created under `dir`, once its MCAP has grown past `bytes`.
fn wait_for_bag(dir: &Path, bytes: u64) -> PathBuf {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        if let Some(bag) = std::fs::read_dir(dir)
            .ok()
            .and_then(|mut it| it.next())
            .and_then(|e| e.ok())
            .map(|e| e.path())
        {
            let mcap = bag.join(format!(
                "{}_0.mcap",
                bag.file_name().unwrap().to_str().unwrap()
            ));
            if std::fs::metadata(&mcap).map(|m| m.len()).unwrap_or(0) > bytes {
                return bag;
            }
        }
        assert!(
            Instant::now() < deadline,
            "no bag grew under {}",
            dir.display()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn signal_and_wait(child: &mut support::Guarded, sig: &str) -> std::process::ExitStatus {
    let pid = child.0.id().to_string();
    assert!(
        Command::new("kill")
            .args([sig, &pid])
            .status()
            .unwrap()
            .success()
    );
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Some(s) = child.0.try_wait().unwrap() {
            return s;
        }
        assert!(
            Instant::now() < deadline,
            "otm_sim did not stop within 20 s of {sig}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn read(script: &str, args: &[&str], out: &Path) -> Value {
    let mut full = vec!["--out", out.to_str().unwrap()];
    full.extend_from_slice(args);
    let r = support::run_python(script, &full, Duration::from_secs(120));
    assert!(
        r.status.success(),
        "{script}: {}",
        String::from_utf8_lossy(&r.stderr)
    );
    serde_json::from_slice(&std::fs::read(out).unwrap()).unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("otm_node_bag_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn sigint_and_sigterm_leave_complete_bags() {
    require_isolated_netns();
    for (i, sig) in ["-INT", "-TERM"].iter().enumerate() {
        let dir = scratch(&format!("stop{i}"));
        let mut node = start_node(support::domain(), &dir, &[], None);
        // About 1 s of recording (the first chunk is closed after at most 1 s).
        let bag = wait_for_bag(&dir, 10_000);
        let status = signal_and_wait(&mut node, sig);
        assert!(status.success(), "{sig}: exit {status:?}");
        assert!(
            bag.join("metadata.yaml").exists(),
            "{sig}: no metadata.yaml"
        );

        let rb = read(
            "bag_rosbags.py",
            &[bag.to_str().unwrap()],
            &dir.join("rb.json"),
        );
        let msgs = rb["messages"].as_array().unwrap();
        let meta = &rb["metadata_yaml"]["rosbag2_bagfile_information"];
        assert_eq!(
            meta["message_count"].as_u64().unwrap() as usize,
            msgs.len(),
            "{sig}"
        );
        let topics: Vec<&str> = rb["topics"]
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        for t in [
            "/otm_sim/material_points",
            "/otm_sim/status",
            "/diagnostics",
            "/clock",
        ] {
            assert!(topics.contains(&t), "{sig}: {t} missing from {topics:?}");
        }
        for (topic, info) in rb["topics"].as_object().unwrap() {
            let n = msgs.iter().filter(|m| m["topic"] == topic.as_str()).count() as u64;
            assert_eq!(info["count"].as_u64().unwrap(), n, "{sig}: {topic}");
        }
        let mcap_file = bag.join(format!(
            "{}_0.mcap",
            bag.file_name().unwrap().to_str().unwrap()
        ));
        let mc = read(
            "bag_mcap.py",
            &[mcap_file.to_str().unwrap()],
            &dir.join("mc.json"),
        );
        assert_eq!(
            mc[0]["messages"].as_array().unwrap().len(),
            msgs.len(),
            "{sig}: mcap reader"
        );
        assert!(mc[0]["error"].is_null(), "{sig}: {}", mc[0]["error"]);
    }
}

#[test]
fn sigkill_leaves_a_readable_prefix() {
    require_isolated_netns();
    let dir = scratch("kill");
    let mut node = start_node(support::domain(), &dir, &[], None);
    // Past the first closed chunks: about 2 s of recording.
    let bag = wait_for_bag(&dir, 50_000);
    let _ = signal_and_wait(&mut node, "-KILL");
    assert!(
        !bag.join("metadata.yaml").exists(),
        "SIGKILL cannot write metadata"
    );
    let mcap_file = bag.join(format!(
        "{}_0.mcap",
        bag.file_name().unwrap().to_str().unwrap()
    ));
    let mc = read(
        "bag_mcap.py",
        &["--stream", mcap_file.to_str().unwrap()],
        &dir.join("s.json"),
    );
    let msgs = mc[0]["messages"].as_array().unwrap();
    // Every chunk closed before the kill decodes; the flush interval is 1 s, so at least the
    // clouds of the first second are there.
    let clouds = msgs
        .iter()
        .filter(|m| m["topic"] == "/otm_sim/material_points")
        .count();
    assert!(
        clouds >= 5,
        "{clouds} clouds recovered of a run of > 1 s at 20 Hz"
    );
}

/// The first `n` lines the node `name` logged on stderr (`[LEVEL] [time] [name]: text`), their
/// text only; waits for them (bounded).
fn first_lines(stderr: &Path, name: &str, n: usize) -> Vec<String> {
    let tag = format!("] [{name}]: ");
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let text = std::fs::read_to_string(stderr).unwrap_or_default();
        let lines: Vec<String> = text
            .lines()
            .filter_map(|l| l.split_once(&tag).map(|(_, t)| t.to_owned()))
            .take(n)
            .collect();
        if lines.len() == n {
            return lines;
        }
        assert!(
            Instant::now() < deadline,
            "fewer than {n} lines of {name} within 30 s:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The node's first lines say what a user needs, as `ros2 bag record` does: its full name and
/// DDS domain, the scene file, the bag's path (or that recording is disabled), and the pace; for
/// the default name and for `-r __ns:=/lab -r __node:=sim2` with recording disabled.
#[test]
fn the_first_lines_say_name_domain_scene_and_bag() {
    require_isolated_netns();
    let dir = scratch("first_lines");
    let bags = dir.join("bags");
    let err = dir.join("node.err");
    let domain = support::domain();
    let mut node = start_node(domain, &bags, &[], Some(&err));
    let lines = first_lines(&err, "otm_sim", 4);
    let bag = wait_for_bag(&bags, 0);
    assert!(signal_and_wait(&mut node, "-INT").success());
    assert_eq!(
        lines,
        [
            format!("node /otm_sim started on DDS domain {domain}"),
            format!("scene: {}", scene().display()),
            format!("recording to bag {}", bag.display()),
            "ticking at 20 Hz, real-time factor 0.01".to_owned(),
        ]
    );

    let err = dir.join("lab.err");
    let domain = support::domain();
    let extra = [
        "-r",
        "__ns:=/lab",
        "-r",
        "__node:=sim2",
        "-p",
        "recording.enabled:=false",
    ];
    let mut node = start_node(domain, &bags, &extra, Some(&err));
    let lines = first_lines(&err, "sim2", 3);
    assert!(signal_and_wait(&mut node, "-INT").success());
    assert_eq!(
        lines,
        [
            format!("node /lab/sim2 started on DDS domain {domain}"),
            format!("scene: {}", scene().display()),
            "recording disabled".to_owned(),
        ]
    );
}
