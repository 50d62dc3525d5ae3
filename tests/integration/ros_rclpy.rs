//! The node against genuine ROS 2: Jazzy's rclpy 7.1.6 on rmw_fastrtps_cpp 8.4.3 (Fast DDS
//! 2.14.5), the PyPI wheels of `tests/ros2/requirements.txt`, with `otm_msgs` (from `msg/`) and
//! `simulation_interfaces` built by the wheels' rosidl toolchain (`tests/ros2/setup.sh`). The
//! peer is `tests/python/rclpy_peer.py`; the same checks against Cyclone DDS are in `ros.rs`.
//! Every DDS test calls `require_isolated_netns()` first and has its own ROS domain (`support::domain`).

use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::process::Stdio;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::ros::circle;
use crate::support::{self, require_isolated_netns};

/// Runs `rclpy_peer.py ARGS` on `domain` and parses its JSON output.
fn rclpy(domain: u16, args: &[&str], limit: Duration) -> Value {
    support::rclpy(domain, args, limit)
}

fn params(domain: u16, ops: Value) -> Vec<Value> {
    let ops = ops.to_string();
    let v = rclpy(
        domain,
        &["params", "--ops", &ops, "--timeout", "40"],
        Duration::from_secs(60),
    );
    v.as_array().expect("a list of results").clone()
}

fn echo(domain: u16, topic: &str, ty: &str, count: usize) -> Vec<Value> {
    let n = count.to_string();
    let v = rclpy(
        domain,
        &[
            "echo",
            "--topic",
            topic,
            "--type",
            ty,
            "--count",
            &n,
            "--timeout",
            "30",
        ],
        Duration::from_secs(45),
    );
    v["messages"].as_array().expect("messages").clone()
}

fn column(cloud: &Value, name: &str) -> Vec<f64> {
    cloud["columns"][name]
        .as_array()
        .unwrap_or_else(|| panic!("no column {name}: {cloud}"))
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

/// The circle of `ros.rs`'s test double at rest (kappa = 0, omega = 0): radius 1, angles
/// i pi/4, z = 0.1 i, density 1 + i, volume 0.5. FLOAT32 on the wire: tolerance 1e-6.
fn assert_circle_at_rest(c: &Value) {
    assert_eq!(c["height"], 1);
    assert_eq!(c["width"], 8);
    assert_eq!(c["point_step"], 24);
    assert_eq!(c["row_step"], 24 * 8);
    assert_eq!(c["is_bigendian"], false);
    assert_eq!(c["frame_id"], "world");
    assert_eq!(
        c["names"],
        serde_json::json!(["x", "y", "z", "density", "volume", "mass"])
    );
    let (x, y, z) = (column(c, "x"), column(c, "y"), column(c, "z"));
    let (d, v, m) = (column(c, "density"), column(c, "volume"), column(c, "mass"));
    for i in 0..8 {
        let a = i as f64 * std::f64::consts::FRAC_PI_4;
        let tol = 1e-6;
        assert!((x[i] - a.cos()).abs() < tol, "x[{i}] = {}", x[i]);
        assert!((y[i] - a.sin()).abs() < tol, "y[{i}] = {}", y[i]);
        assert!((z[i] - 0.1 * i as f64).abs() < tol);
        assert!((d[i] - (1.0 + i as f64)).abs() < tol);
        assert!((v[i] - 0.5).abs() < tol);
        assert!((m[i] - 0.5 * (1.0 + i as f64)).abs() < tol);
    }
}

/// The README's two rclpy snippets ("From rclpy:"), exactly as printed there, run as one
/// script with the genuine rclpy: the set_parameters call prints `True`, then the `~/status`
/// callback prints its line for each message (the script spins forever: it is stopped once
/// three lines arrived).
#[test]
fn readme_rclpy_snippets_run_verbatim() {
    let (domain, _node) = circle(50.0).start_isolated();
    let readme = std::fs::read_to_string(support::root().join("README.md")).unwrap();
    let from = readme
        .find("From rclpy:")
        .expect("README has a 'From rclpy:' section");
    let blocks: Vec<&str> = readme[from..]
        .split("```python\n")
        .skip(1)
        .take(2)
        .map(|b| b.split("```").next().unwrap())
        .collect();
    assert_eq!(blocks.len(), 2, "two python blocks after 'From rclpy:'");
    assert!(blocks[0].contains("SetParameters") && blocks[1].contains("SolverStatus"));
    let script = std::env::temp_dir().join(format!("otm_readme_rclpy_{}.py", std::process::id()));
    std::fs::write(&script, blocks.concat()).unwrap();

    let mut child = support::Guarded(
        support::rclpy_command(domain, &["-u", script.to_str().unwrap()])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn the README script"),
    );
    let (tx, rx) = mpsc::channel();
    let stdout = child.0.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut lines = Vec::new();
    let status_lines = |l: &Vec<String>| l.iter().filter(|s| s.starts_with("t=")).count();
    while status_lines(&lines) < 3 {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(l) => lines.push(l),
            Err(_) => {
                drop(child);
                panic!("the README script printed {lines:?} within 60 s");
            }
        }
    }
    drop(child);
    let _ = std::fs::remove_file(&script);
    assert_eq!(lines[0], "True", "set_parameters result first: {lines:?}");
    // t=0.960 s dt=0.00e+00 s (none) rtf=0.99 at 49.7 Hz, 0 short ticks (the test double
    // reports no dt and no limit; times increase).
    let mut last = -1.0;
    for l in lines.iter().filter(|s| s.starts_with("t=")) {
        assert!(
            l.contains(" s dt=") && l.contains(" rtf=") && l.ends_with(" short ticks"),
            "{l}"
        );
        assert!(l.contains(" s (none) rtf="), "the double's dt limit: {l}");
        let t: f64 = l[2..l.find(' ').unwrap()].parse().unwrap();
        assert!(t > last, "{lines:?}");
        last = t;
    }
    // The set took effect.
    let r = params(domain, serde_json::json!([["get", ["kappa"]]]));
    assert_eq!(r[0], serde_json::json!([0.01]));
}

/// What `ros2 param list/get/set/describe` do, through rclpy's service clients: the checks
/// shared with Cyclone DDS ([`support::check_parameter_services`]), then the lines
/// `ros2 param set` prints.
#[test]
fn parameters_like_ros2_param_from_rclpy() {
    let (domain, _node) = circle(50.0).start_isolated();
    let r = support::check_parameter_services(
        serde_json::json!(["list"]),
        &["use_sim_time"],
        vec![serde_json::json!(["set", [["solver.dt_factor", 20.0]]])],
        |ops| params(domain, ops),
    );
    assert_eq!(r.set[0]["cli"], "Set parameter successful");
    // `ros2 param set /otm_sim kappa 1`: the README's line, from rclpy.
    assert_eq!(
        r.set[1]["cli"],
        "Setting parameter failed: Wrong parameter type, parameter {kappa} is of type {double}, \
         setting it to {integer} is not allowed.",
    );
    assert_eq!(
        r.extra[0][0]["cli"],
        "Setting parameter failed: parameter 'solver.dt_factor': 20 is outside the range \
         [0.0001, 10]"
    );
}

/// `ros2 topic echo` of the cloud and of /diagnostics with rclpy (reliable, volatile, depth 10).
#[test]
fn cloud_and_diagnostics_like_ros2_topic_echo_from_rclpy() {
    let (domain, _node) = circle(50.0).start_isolated();
    let clouds = echo(
        domain,
        "/otm_sim/material_points",
        "sensor_msgs/msg/PointCloud2",
        3,
    );
    let mut last = -1.0;
    for c in &clouds {
        assert_circle_at_rest(c);
        let t = c["stamp"].as_f64().unwrap();
        assert!(t > last, "stamps increase: {t} after {last}");
        last = t;
    }
    let diags = echo(
        domain,
        "/diagnostics",
        "diagnostic_msgs/msg/DiagnosticArray",
        2,
    );
    let all: Vec<&str> = diags
        .iter()
        .flat_map(|d| d["status"].as_object().unwrap().keys())
        .map(|k| k.as_str())
        .collect();
    for want in ["otm_sim: solver", "otm_sim: timing", "otm_sim: publisher"] {
        assert!(all.contains(&want), "{want} missing: {all:?}");
    }
    let solver = diags
        .iter()
        .find_map(|d| d["status"].get("otm_sim: solver"))
        .unwrap();
    assert_eq!(solver["hardware_id"], "/otm_sim");
    assert_eq!(solver["level"], 0, "{solver}");
    assert_eq!(solver["values"]["material points"], "8");
    // The status topic with the rosidl-built otm_msgs type.
    let status = echo(domain, "/otm_sim/status", "otm_msgs/msg/SolverStatus", 2);
    // The test double's summary: 8 points and nodes, mass 18, no advective limit (inf).
    assert_eq!(status[0]["point_count"], 8);
    assert_eq!(status[0]["node_count"], 8);
    assert_eq!(status[0]["total_mass"], 18.0);
    assert_eq!(status[0]["dt_limit_advective"], "inf");
    assert!(status[1]["sim_time"].as_f64() > status[0]["sim_time"].as_f64());
}

/// simulation_interfaces pause, step and reset, and ~/load_scene, called from rclpy with the
/// rosidl-built types, against the real solver.
#[test]
fn simulation_interfaces_and_load_scene_from_rclpy() {
    let (domain, _node) = support::scene_node("expanding_sphere_coarse.yaml")
        .p("real_time_factor:=0.001")
        .p("recording.enabled:=false")
        .start_isolated();
    let disc = support::root().join("config/scenes/disc_2d.yaml");
    let disc = disc.display().to_string();
    let ops = serde_json::json!([
        ["get_state"],
        ["step", 3],
        ["set_state", 2],
        ["get_state"],
        ["step", 3],
        ["reset", 0],
        ["set_state", 1],
        ["get_state"],
        ["load", disc],
        ["load", "/nonexistent/scene.yaml"],
    ])
    .to_string();
    let r = rclpy(
        domain,
        &["control", "--ops", &ops, "--timeout", "90"],
        Duration::from_secs(120),
    );
    assert_eq!(r[0]["state"], 1, "PLAYING: {r}");
    assert_eq!(r[0]["result"], 1);
    assert_eq!(r[1]["result"], 3, "stepping while playing: INCORRECT_STATE");
    assert_eq!(r[2]["result"], 1);
    assert_eq!(r[3]["state"], 2, "PAUSED");
    assert_eq!(r[4]["result"], 1, "3 steps while paused: {r}");
    assert_eq!(r[5]["result"], 1, "reset");
    assert_eq!(r[6]["result"], 1);
    assert_eq!(r[7]["state"], 1);
    assert_eq!(r[8]["success"], true, "{r}");
    let message = r[8]["message"].as_str().unwrap();
    assert!(message.contains("disc_2d.yaml"), "{message}");
    assert_eq!(r[9]["success"], false);
    assert!(
        r[9]["message"]
            .as_str()
            .unwrap()
            .contains("/nonexistent/scene.yaml")
    );
    // The loaded scene is what the node now publishes: a 2-D cloud (z = 0) of as many points
    // as the reply said.
    let status = echo(domain, "/otm_sim/status", "otm_msgs/msg/SolverStatus", 1);
    let n = status[0]["point_count"].as_u64().unwrap();
    assert!(
        message.contains(&format!("{n} material points")),
        "{message}"
    );
    let cloud = echo(
        domain,
        "/otm_sim/material_points",
        "sensor_msgs/msg/PointCloud2",
        1,
    );
    assert_eq!(cloud[0]["width"].as_u64(), Some(n));
    assert!(column(&cloud[0], "z").iter().all(|z| *z == 0.0));
}

/// /parameter_events with rclpy's parameter-events QoS: a set shows as a change of that value.
#[test]
fn parameter_events_from_rclpy() {
    let (domain, _node) = circle(50.0).start_isolated();
    let ev = rclpy(
        domain,
        &["events", "--set", "kappa", "0.25", "--timeout", "40"],
        Duration::from_secs(60),
    );
    let change = ev
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["changed"].get("kappa").is_some())
        .expect("an event changing kappa");
    assert_eq!(change["changed"]["kappa"], 0.25);
    assert_eq!(change["new"], serde_json::json!({}));
}

/// A subscriber that joins after the node has been publishing for a while still gets the cloud
/// and /diagnostics (Fast DDS readers wait for the writer's first heartbeat and ask from there).
#[test]
fn a_late_joining_rclpy_subscriber_gets_the_cloud_and_diagnostics() {
    let (domain, _node) = circle(50.0).start_isolated();
    // The node has been publishing: a first subscriber saw 20 clouds (50 Hz).
    let early = echo(
        domain,
        "/otm_sim/material_points",
        "sensor_msgs/msg/PointCloud2",
        20,
    );
    assert_eq!(early.len(), 20);
    let t_early = early[19]["stamp"].as_f64().unwrap();
    let late = echo(
        domain,
        "/otm_sim/material_points",
        "sensor_msgs/msg/PointCloud2",
        3,
    );
    assert!(
        late[0]["stamp"].as_f64().unwrap() > t_early,
        "the late subscriber gets new clouds"
    );
    assert_circle_at_rest(&late[0]);
    let diags = echo(
        domain,
        "/diagnostics",
        "diagnostic_msgs/msg/DiagnosticArray",
        2,
    );
    assert!(diags[1]["stamp"].as_f64() > diags[0]["stamp"].as_f64());
}

/// `ros2 topic info -v /otm_sim/material_points` from rclpy's graph API: one publisher, the
/// node's (it used to be two: a silent ros2-client publisher kept for ros_discovery_info, and
/// the raw writer that sends). `ros2 node info` lists the cloud among the node's publishers.
#[test]
fn one_publisher_of_each_topic_in_the_rclpy_graph() {
    let (domain, _node) = circle(50.0).start_isolated();
    for topic in [
        "/otm_sim/material_points",
        "/diagnostics",
        "/otm_sim/status",
    ] {
        let g = rclpy(
            domain,
            &["graph", "--topic", topic, "--timeout", "30"],
            Duration::from_secs(45),
        );
        assert_eq!(g["count_publishers"], 1, "{topic}: {g}");
        let p = &g["publishers"][0];
        assert_eq!(p["node_name"], "otm_sim", "{topic}: {g}");
        assert_eq!(p["node_namespace"], "/", "{topic}: {g}");
        let listed = g["node_publishers"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e[0] == topic);
        assert!(listed, "{topic} not among the node's publishers: {g}");
    }
}

/// The default ports of the domain are taken before the node starts (the user-traffic unicast
/// port of every participant id the node could pick, 7411 + 250 d + 2 i, and the user multicast
/// port): the node binds other ports and must announce those in SEDP. Fast DDS readers then
/// acknowledge to the right port: an rclpy subscriber gets /diagnostics and the cloud. Without
/// the fix (vendor/rustdds) the writers announced 7411 + 250 d and nothing arrived.
#[test]
fn default_ports_taken_fast_dds_still_receives() {
    require_isolated_netns();
    let domain = support::domain();
    let base = 7400 + 250 * domain;
    let mut held = Vec::new();
    for port in std::iter::once(base + 1).chain((0..4).map(|i| base + 11 + 2 * i)) {
        held.push(
            UdpSocket::bind(("0.0.0.0", port))
                .unwrap_or_else(|e| panic!("hold UDP port {port}: {e}")),
        );
    }
    let _node = circle(50.0).start(domain);
    let diags = echo(
        domain,
        "/diagnostics",
        "diagnostic_msgs/msg/DiagnosticArray",
        2,
    );
    assert!(
        diags[0]["status"].get("otm_sim: solver").is_some()
            || diags[1]["status"].get("otm_sim: solver").is_some(),
        "{diags:?}"
    );
    let clouds = echo(
        domain,
        "/otm_sim/material_points",
        "sensor_msgs/msg/PointCloud2",
        2,
    );
    assert_circle_at_rest(&clouds[1]);
    drop(held);
}

/// The RIHS01 hashes rosidl generates (the wheels' packages, and otm_msgs built from `msg/`)
/// equal the ones the node computes and records: in the bag's metadata.yaml and MCAP channels.
#[test]
fn rosidl_type_hashes_equal_the_nodes_and_the_bags() {
    let types = [
        "otm_msgs/msg/SolverStatus",
        "sensor_msgs/msg/PointCloud2",
        "diagnostic_msgs/msg/DiagnosticArray",
        "rosgraph_msgs/msg/Clock",
        "rcl_interfaces/msg/ParameterEvent",
        "rcl_interfaces/msg/Log",
        "std_msgs/msg/Header",
        "builtin_interfaces/msg/Time",
    ];
    let mut args = vec!["hashes"];
    args.extend(types);
    let rosidl = rclpy(0, &args, Duration::from_secs(30));
    for t in types {
        assert_eq!(
            rosidl[t].as_str(),
            otm_sim::msgs::type_hash(t),
            "{t}: rosidl vs otm_sim"
        );
    }
    // A bag from the headless runner: its metadata.yaml records each topic's type hash.
    let dir = std::env::temp_dir().join(format!("otm_rclpy_hash_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let bag = dir.join("bag");
    let out = support::run_bounded(
        support::headless("expanding_sphere_coarse.yaml")
            .args(["--until", "0.01", "--quiet", "--bag"])
            .arg(&bag),
        Duration::from_secs(120),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta = std::fs::read_to_string(bag.join("metadata.yaml")).unwrap();
    let mut recorded = Vec::new();
    let mut ty = None;
    for line in meta.lines().map(str::trim) {
        if let Some(t) = line.strip_prefix("type: ") {
            ty = Some(t.trim_matches('"').to_owned());
        } else if let Some(h) = line.strip_prefix("type_description_hash: ") {
            recorded.push((
                ty.take().expect("type before hash"),
                h.trim_matches('"').to_owned(),
            ));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        recorded
            .iter()
            .any(|(t, _)| t == "otm_msgs/msg/SolverStatus"),
        "{recorded:?}"
    );
    for (t, h) in &recorded {
        assert_eq!(
            rosidl[t.as_str()].as_str(),
            Some(h.as_str()),
            "{t} in metadata.yaml"
        );
    }
}

/// Replies far above one datagram reach a Fast DDS (rmw_fastrtps_cpp) client
/// complete: `get_parameters` of 1,500 names (~78 KB, sent as DATA_FRAG submessages with the
/// related-sample-identity inline QoS) and `describe_parameters` of 1,000 names, and the same
/// client's next call is answered. Before the vendored rustdds wrote a DATA_FRAG's inline QoS
/// without speedy's `Option` tag, such replies were malformed, and the node answered the empty
/// response instead (above 60 KB).
#[test]
fn large_replies_reach_fast_dds_clients() {
    let (domain, _node) = circle(50.0).start_isolated();
    let many = vec!["frame_id"; 1500];
    let described = vec!["solver.dt_factor"; 1000];
    let r = params(
        domain,
        serde_json::json!([
            ["get", many],
            ["describe", described],
            ["get", ["frame_id"]]
        ]),
    );
    let got = r[0].as_array().expect("get_parameters values");
    assert_eq!(got.len(), 1500, "{:?}", r[0]);
    assert!(got.iter().all(|v| v == "world"), "{:?}", r[0]);
    let desc = r[1].as_array().expect("descriptors");
    assert_eq!(desc.len(), 1000);
    assert!(
        desc.iter()
            .all(|d| d["name"] == "solver.dt_factor" && d == &desc[0]),
        "{:?}",
        desc[0]
    );
    // The describe reply was above one datagram (so it was fragmented): its three strings per
    // descriptor with their CDR length prefixes are a lower bound of its CDR size.
    let text = |d: &Value, k: &str| d[k].as_str().map_or(0, str::len);
    let lower: usize = desc
        .iter()
        .map(|d| 12 + text(d, "name") + text(d, "description") + text(d, "additional_constraints"))
        .sum();
    assert!(lower > 65_536, "describe reply >= {lower} bytes");
    assert_eq!(r[2], serde_json::json!(["world"]));
}
