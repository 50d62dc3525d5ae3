//! `otm_sim replay` end to end, against an independent Cyclone DDS subscriber: a bag from the
//! headless runner is republished with the recorded topic names, DDS types and QoS; every cloud and
//! status arrives with the recorded values, in order, spaced by the recorded pace over `--rate`;
//! SIGINT stops it cleanly; a bag of a foreign type is refused before anything is published.
//!
//! The subscriber and the replay start independently, so (topics being volatile, as the live
//! node's) the subscriber may match in the middle of a pass: the main test replays with `--loop`
//! and looks at the first complete pass it received.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use super::support::{self, Guarded, wait_bounded};

const POINTS: &str = "/otm_sim/material_points";
const STATUS: &str = "/otm_sim/status";

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("otm_replay_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// A small bag from the headless runner: 5 snapshots 0.025 s of simulated time apart (the
/// runner stamps them at simulated pace), 4 topics.
fn headless_bag(dir: &Path) -> PathBuf {
    let bag = dir.join("run");
    let out = support::run_bounded(
        support::headless("expanding_sphere_coarse.yaml")
            .args(["--until", "0.1", "--snapshot-every", "0.025", "--quiet"])
            .arg("--bag")
            .arg(&bag),
        Duration::from_secs(60),
    );
    assert!(
        out.status.success(),
        "headless: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    bag
}

/// The bag as rosbags reads it (tests/python/bag_rosbags.py).
fn read_bag(bag: &Path, dir: &Path) -> Value {
    let out_file = dir.join("rosbags.json");
    let out = support::run_python(
        "bag_rosbags.py",
        &["--out", out_file.to_str().unwrap(), bag.to_str().unwrap()],
        Duration::from_secs(60),
    );
    assert!(
        out.status.success(),
        "bag_rosbags.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&std::fs::read(&out_file).unwrap()).expect("rosbags JSON")
}

/// `otm_sim replay` on DDS domain `domain`: each test has its own, since the tests run in
/// parallel in one network namespace (on one domain a subscriber saw another test's replay
/// writer as a second publisher of its topic).
fn replay_cmd(bag: &Path, args: &[&str], stderr: &Path, domain: u16) -> Command {
    let mut cmd = Command::new(support::otm_sim_bin());
    cmd.arg("replay")
        .arg(bag)
        .args(args)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stdout(Stdio::null())
        .stderr(File::create(stderr).expect("stderr file"));
    cmd
}

/// `(log_time, value)` of every recorded message on `topic`, in bag order.
fn recorded(bag: &Value, topic: &str) -> Vec<(u64, Value)> {
    bag["messages"]
        .as_array()
        .expect("messages")
        .iter()
        .filter(|m| m["topic"] == topic)
        .map(|m| (m["log_time"].as_u64().unwrap(), m["value"].clone()))
        .collect()
}

/// `(arrival [s], value)` of every message the subscriber received on `topic`.
fn received(sub: &Value, topic: &str) -> Vec<(f64, Value)> {
    sub["received"][topic]
        .as_array()
        .expect("received")
        .iter()
        .map(|m| (m["t"].as_f64().unwrap(), m["value"].clone()))
        .collect()
}

/// The first complete pass: `want.len()` consecutive received messages starting at one equal to
/// the first recorded message.
fn first_full_pass<'a>(got: &'a [(f64, Value)], want: &[(u64, Value)]) -> &'a [(f64, Value)] {
    let n = want.len();
    let start = got
        .iter()
        .position(|(_, v)| *v == want[0].1)
        .expect("the first recorded message never arrived");
    assert!(
        got.len() >= start + n,
        "a full pass did not arrive: {} messages from the first one on, want {n}",
        got.len() - start
    );
    &got[start..start + n]
}

#[test]
fn replay_republishes_the_recorded_messages_in_order_at_the_recorded_pace() {
    support::require_isolated_netns();
    let dir = scratch("pace");
    // The DDS domain of the replay and its subscriber.
    let domain = support::domain();
    let bag = headless_bag(&dir);
    let recorded_bag = read_bag(&bag, &dir);
    let want_points = recorded(&recorded_bag, POINTS);
    let want_status = recorded(&recorded_bag, STATUS);
    let want_clock = recorded(&recorded_bag, "/clock");
    let n = want_points.len();
    assert_eq!(n, 5, "initial state + 4 snapshots");

    // 2n - 1 messages hold a full pass wherever the subscriber joined.
    let sub_out = dir.join("sub.json");
    let need = format!("{}", 2 * n);
    let mut sub = Guarded(
        Command::new(support::python())
            .arg(support::root().join("tests/python/replay_sub.py"))
            .args(["--out", sub_out.to_str().unwrap(), "--timeout", "20"])
            .arg(format!("{POINTS}={need}"))
            .arg(format!("{STATUS}={need}"))
            .arg("/clock=0")
            .env("ROS_DOMAIN_ID", domain.to_string())
            .stdout(Stdio::null())
            .stderr(File::create(dir.join("sub.err")).unwrap())
            .spawn()
            .expect("spawn replay_sub.py"),
    );
    // 0.25: 0.025 s recorded between snapshots become 0.1 s, well above the scheduling noise
    // of a loaded machine, and distinct from both rate 1 (0.025 s) and a rate ignored.
    let rate = 0.25;
    let replay_err = dir.join("replay.err");
    let mut replay = Guarded(
        replay_cmd(&bag, &["--rate", "0.25", "--loop"], &replay_err, domain)
            .spawn()
            .expect("spawn otm_sim replay"),
    );

    let status = wait_bounded(&mut sub, Duration::from_secs(25), "replay_sub.py");
    let log = || {
        format!(
            "subscriber: {}\nreplay: {}",
            std::fs::read_to_string(dir.join("sub.err")).unwrap_or_default(),
            std::fs::read_to_string(&replay_err).unwrap_or_default()
        )
    };
    assert!(status.success(), "subscriber failed:\n{}", log());
    let sub_json: Value =
        serde_json::from_slice(&std::fs::read(&sub_out).unwrap()).expect("subscriber JSON");

    // SIGINT (by PID) ends the looping replay cleanly and promptly.
    let pid = replay.0.id().to_string();
    let kill = support::run_bounded(
        Command::new("kill").args(["-INT", &pid]),
        Duration::from_secs(5),
    );
    assert!(kill.status.success());
    let status = wait_bounded(&mut replay, Duration::from_secs(5), "replay after SIGINT");
    assert!(status.success(), "replay after SIGINT: {status}\n{}", log());
    let replay_log = std::fs::read_to_string(&replay_err).unwrap();
    assert!(
        replay_log.contains("published") && replay_log.contains(", 0 failed"),
        "{replay_log}"
    );

    // Names, DDS types and QoS as recorded: what the subscriber's discovery saw of the writers.
    for (topic, dds_type) in [
        (POINTS, "sensor_msgs::msg::dds_::PointCloud2_"),
        (STATUS, "otm_msgs::msg::dds_::SolverStatus_"),
        ("/clock", "rosgraph_msgs::msg::dds_::Clock_"),
    ] {
        let pubs = sub_json["publishers"][topic].as_array().unwrap();
        assert_eq!(pubs.len(), 1, "{topic}: one writer: {pubs:?}");
        let p = &pubs[0];
        assert_eq!(p["topic_name"], format!("rt{topic}"));
        assert_eq!(p["type_name"], dds_type);
        // Discovery carries reliability and durability (not history).
        let qos = &recorded_bag["topics"][topic]["qos"][0];
        assert_eq!(p["qos"]["reliability"], qos["reliability"], "{topic}");
        assert_eq!(p["qos"]["durability"], qos["durability"], "{topic}");
    }
    assert_eq!(
        sub_json["publishers"]["/clock"][0]["qos"]["reliability"],
        "best_effort"
    );

    // Every cloud and every status of a pass, with the recorded values, in order. The values are
    // summarised by the same code on both sides (bag_common.summarize): equal means equal
    // FLOAT32 columns, stamps, frame and layout.
    let got_points = received(&sub_json, POINTS);
    let pass = first_full_pass(&got_points, &want_points);
    for (k, ((_, got), (_, want))) in pass.iter().zip(&want_points).enumerate() {
        assert_eq!(got, want, "cloud {k}");
    }
    let got_status = received(&sub_json, STATUS);
    let status_pass = first_full_pass(&got_status, &want_status);
    for (k, ((_, got), (_, want))) in status_pass.iter().zip(&want_status).enumerate() {
        assert_eq!(got, want, "status {k}");
    }
    // /clock is best effort: every clock received is a recorded one.
    let got_clock = received(&sub_json, "/clock");
    assert!(!got_clock.is_empty(), "no /clock received");
    for (_, c) in &got_clock {
        assert!(
            want_clock.iter().any(|(_, w)| w == c),
            "clock {c} not recorded"
        );
    }

    // Pacing: the recorded pace over the rate. Not a timing test: a message may be late (a
    // reliable writer can stall on an acknowledgement on a loaded 2-core machine: one 0.2 s stall
    // seen, after which the next message follows at once), but none may come early. Each arrival
    // is at least half its due time after the first; with no pacing at all (everything at once)
    // or a rate 4 times off this fails, as does the span check below.
    let due = |a: u64, b: u64| (b - a) as f64 * 1e-9 / rate;
    let arrivals: Vec<f64> = pass.iter().map(|p| p.0 - pass[0].0).collect();
    for k in 1..n {
        let want = due(want_points[0].0, want_points[k].0);
        assert!(
            arrivals[k] > 0.5 * want,
            "message {k} at {:.3} s, due at {want:.3} s (arrivals {arrivals:.3?})",
            arrivals[k]
        );
    }
    let span = arrivals[n - 1];
    let want_span = due(want_points[0].0, want_points[n - 1].0);
    assert!(
        span > 0.75 * want_span && span < 2.0 * want_span,
        "pass: {span:.3} s, want {want_span:.3} s (arrivals {arrivals:.3?})"
    );
    eprintln!(
        "replay pace: arrivals {arrivals:.3?} s, due every {:.3} s",
        want_span / (n - 1) as f64
    );
}

#[test]
fn replay_without_loop_plays_once_and_exits() {
    support::require_isolated_netns();
    let dir = scratch("once");
    let bag = headless_bag(&dir);
    let err = dir.join("replay.err");
    let start = Instant::now();
    let mut replay = Guarded(
        replay_cmd(&bag, &["--rate", "5"], &err, support::domain())
            .spawn()
            .expect("spawn otm_sim replay"),
    );
    let status = wait_bounded(&mut replay, Duration::from_secs(15), "replay --rate 5");
    let log = std::fs::read_to_string(&err).unwrap();
    assert!(status.success(), "{log}");
    assert!(
        log.contains("published 20 messages in 1 pass(es), 0 failed"),
        "{log}"
    );
    assert!(start.elapsed() < Duration::from_secs(10), "{log}");
}

#[test]
fn replay_refuses_a_type_it_does_not_know_naming_topic_and_type() {
    // It must fail before opening DDS; the namespace guard is there in case it does not.
    support::require_isolated_netns();
    let dir = scratch("foreign");
    let file = dir.join("foreign.mcap");
    {
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .create(std::io::BufWriter::new(File::create(&file).unwrap()))
            .unwrap();
        let schema = w
            .add_schema("std_msgs/msg/String", "ros2msg", b"string data")
            .unwrap();
        let channel = w
            .add_channel(schema, "/chatter", "cdr", &Default::default())
            .unwrap();
        // CDR of std_msgs/String "hi": header, length 3, "hi\0".
        let data = [0u8, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0];
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: 1,
                log_time: 1,
                publish_time: 1,
            },
            &data,
        )
        .unwrap();
        w.finish().unwrap();
    }
    let out = support::run_bounded(
        Command::new(support::otm_sim_bin())
            .arg("replay")
            .arg(&file),
        Duration::from_secs(10),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("/chatter") && stderr.contains("std_msgs/msg/String"),
        "{stderr}"
    );
    assert!(!stderr.contains("published"), "{stderr}");
}

#[test]
fn replay_stops_cleanly_on_sigterm() {
    support::require_isolated_netns();
    let dir = scratch("sigterm");
    let bag = headless_bag(&dir);
    let err = dir.join("replay.err");
    let mut replay = Guarded(
        replay_cmd(&bag, &["--loop"], &err, support::domain())
            .spawn()
            .expect("spawn otm_sim replay"),
    );
    // Signal once it is publishing (its start-up line is written before the first message).
    let start = Instant::now();
    while !std::fs::read_to_string(&err)
        .unwrap_or_default()
        .contains("looping")
    {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "replay did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let pid = replay.0.id().to_string();
    let kill = support::run_bounded(
        Command::new("kill").args(["-TERM", &pid]),
        Duration::from_secs(5),
    );
    assert!(kill.status.success());
    let status = wait_bounded(&mut replay, Duration::from_secs(5), "replay after SIGTERM");
    let log = std::fs::read_to_string(&err).unwrap();
    assert!(status.success(), "{status}\n{log}");
    assert!(log.contains("published"), "{log}");
}
