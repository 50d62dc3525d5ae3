//! The ROS 2 node against independent peers: Eclipse Cyclone DDS's Python binding speaking the
//! rmw_cyclonedds conventions (tests/python/ros_peer.py) and a ros2-client client with
//! `ServiceMapping::Enhanced` (the Fast DDS layout). Every test opens DDS, so each first calls
//! `require_isolated_netns()` and uses its own ROS domain (tests run in parallel).
//!
//! The node runs in-process here, driving a test double with a known closed-form state (points on
//! a circle rotating at `advection.angular_velocity[2]` and spreading as sqrt(1 + 2 kappa t)), so
//! that the published values can be checked exactly; the end-to-end run with the real solver
//! (`ros::solver_run_*`) uses the binary.

use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use otm_sim::ros::params::otm_sim_specs;
use otm_sim::ros::tick_loop::{Physics, SimError, Simulation, Snapshot, StepReport};
use serde_json::Value;

use crate::support::{self, require_isolated_netns};

/// Points on a circle: x_i = r (cos a_i, sin a_i, 0.1 i), a_i = i pi/4 + omega t,
/// r = sqrt(1 + 2 kappa t); density 1 + i, volume 0.5, mass density * volume.
struct Circle {
    t: f64,
    kappa: f64,
    omega: f64,
    steps: u64,
    /// Angle accumulated so far (omega may change while running).
    angle: f64,
    /// Spread accumulated: r^2 - 1 = 2 * integral of kappa dt.
    spread: f64,
}

impl Circle {
    fn new() -> Self {
        Self {
            t: 0.0,
            kappa: 0.0,
            omega: 0.0,
            steps: 0,
            angle: 0.0,
            spread: 0.0,
        }
    }
}

impl Simulation for Circle {
    fn advance(&mut self, duration: f64) -> Result<u32, SimError> {
        self.t += duration;
        self.angle += self.omega * duration;
        self.spread += 2.0 * self.kappa * duration;
        self.steps += 1;
        Ok(1)
    }
    fn summary(&self) -> StepReport {
        StepReport {
            total_mass: 18.0,
            dt_limit_diffusive: 0.01,
            dt_limit_advective: f64::INFINITY,
            dt_limit_displacement: 0.02,
            ..support::step_report(self.t, self.steps, self.kappa, 8, 3)
        }
    }
    fn snapshot(&self) -> Snapshot {
        let r = (1.0 + self.spread).sqrt();
        let points: Vec<[f64; 3]> = (0..8)
            .map(|i| {
                let a = i as f64 * std::f64::consts::FRAC_PI_4 + self.angle;
                [r * a.cos(), r * a.sin(), 0.1 * i as f64]
            })
            .collect();
        let densities: Vec<f64> = (0..8).map(|i| 1.0 + i as f64).collect();
        Snapshot {
            time: self.t,
            masses: densities.iter().map(|d| d * 0.5).collect(),
            volumes: vec![0.5; 8],
            densities,
            nodes: points.clone(),
            points,
        }
    }
    fn apply(&mut self, p: &Physics) -> Result<(), SimError> {
        self.kappa = p.kappa;
        self.omega = match p.advection {
            otm_sim::config::model::Field::Rigid {
                angular_velocity, ..
            } => angular_velocity[2],
            _ => 0.0,
        };
        Ok(())
    }
    fn reset(&mut self) {
        *self = Self {
            kappa: self.kappa,
            omega: self.omega,
            ..Self::new()
        };
    }
}

/// The node driving [`Circle`] at `rate_hz`, its diagnostics every 0.2 s (ros_rclpy.rs runs the
/// same node against rclpy).
pub(crate) fn circle(rate_hz: f64) -> support::NodeBuilder {
    support::node(Circle::new())
        .p(&format!("rate_hz:={rate_hz:?}"))
        .p("diagnostic_updater.period:=0.2")
}

/// Runs `ros_peer.py` in `domain` and parses its JSON output.
fn peer(domain: u16, args: &[&str], limit: Duration) -> Value {
    support::peer("ros_peer.py", domain, args, limit)
}

fn params(domain: u16, node: &str, ops: Value) -> Vec<Value> {
    let ops = ops.to_string();
    let v = peer(
        domain,
        &["params", "--node", node, "--ops", &ops, "--timeout", "40"],
        Duration::from_secs(60),
    );
    v.as_array().expect("a list of results").clone()
}

/// The parameter services from Cyclone DDS: the checks shared with rclpy
/// ([`support::check_parameter_services`]), then listing by prefix, each limit a set names, and
/// an atomic set that is all or nothing.
#[test]
fn parameter_services_from_a_cyclone_client() {
    let (domain, _node) = circle(50.0).start_isolated();
    let r = support::check_parameter_services(
        serde_json::json!(["list", [], 0]),
        &["diagnostic_updater.period"],
        vec![
            serde_json::json!(["list", ["advection"], 0]),
            serde_json::json!([
                "set",
                [
                    ["kappa", -1.0],
                    ["advection.angular_velocity", [0.0, 4.0]],
                    ["rate_hz", f64::NAN.to_string()]
                ]
            ]),
            serde_json::json!([
                "set_atomically",
                [["kappa", 0.02], ["advection.center", [1.0, 2.0]]]
            ]),
            serde_json::json!(["get", ["kappa", "advection.center"]]),
        ],
        |ops| params(domain, "/otm_sim", ops),
    );
    // List: prefixes of the dotted names; by prefix.
    assert!(
        r.list["prefixes"]
            .as_array()
            .unwrap()
            .contains(&"advection".into())
    );
    let x = &r.extra;
    assert_eq!(x[0]["names"].as_array().unwrap().len(), 7);
    // set: per parameter, each rejection names its limit.
    let set = x[1].as_array().unwrap();
    let reason = |i: usize| set[i]["reason"].as_str().unwrap().to_owned();
    assert_eq!(set[0]["successful"], false);
    assert!(reason(0).contains("[0, 1000]"), "{}", reason(0));
    assert!(reason(1).contains("exactly 3"), "{}", reason(1));
    assert!(
        reason(2).contains("{double}"),
        "a string for rate_hz: {}",
        reason(2)
    );
    // set_atomically: all or nothing.
    assert_eq!(x[2]["successful"], false);
    assert!(x[2]["reason"].as_str().unwrap().contains("exactly 3"));
    assert_eq!(x[3], serde_json::json!([0.03, [1.0, 2.0, 3.0]]));
}

#[test]
fn nan_is_rejected() {
    let (domain, _node) = circle(50.0).start_isolated();
    // JSON has no NaN: send the double through a raw ParameterValue with type 3.
    let r = params(
        domain,
        "/otm_sim",
        serde_json::json!([
            ["set", [["kappa", {"type": 3, "double_value": "nan"}]]],
            ["get", ["kappa"]],
        ]),
    );
    // The Python peer turns the string "nan" into float('nan') for double_value.
    assert_eq!(r[0][0]["successful"], false, "{r:?}");
    assert!(r[0][0]["reason"].as_str().unwrap().contains("finite"));
    assert_eq!(r[1], serde_json::json!([0.0]));
}

#[test]
fn diagnostics_like_ros2_topic_echo() {
    let (domain, _node) = circle(50.0).start_isolated();
    let d = peer(
        domain,
        &[
            "diagnostics",
            "--require",
            "otm_sim: solver",
            "otm_sim: timing",
            "otm_sim: publisher",
            "otm_sim: parameters",
            "otm_sim: recorder",
            "--timeout",
            "30",
        ],
        Duration::from_secs(45),
    );
    let solver = &d["otm_sim: solver"];
    assert_eq!(solver["hardware_id"], "/otm_sim");
    assert_eq!(solver["level"], 0, "{solver}");
    assert!(
        solver["message"].as_str().unwrap().contains("diffusive"),
        "{solver}"
    );
    for key in [
        "sim time [s]",
        "dt [s]",
        "dt limit diffusive [s]",
        "kappa [m^2/s]",
        "total mass [kg]",
        "mass drift [1]",
        "mean density [kg/m^3]",
        "occupied volume [m^3]",
        "max node radius [m]",
        "min det F [1]",
        "material points",
    ] {
        assert!(
            solver["values"].get(key).is_some(),
            "{key} missing: {solver}"
        );
    }
    assert_eq!(solver["values"]["material points"], "8");
    let timing = &d["otm_sim: timing"];
    for key in [
        "tick rate requested [Hz]",
        "tick rate achieved [Hz]",
        "real-time factor achieved [1]",
        "step time [ms]",
    ] {
        assert!(
            timing["values"].get(key).is_some(),
            "{key} missing: {timing}"
        );
    }
}

#[test]
fn point_cloud_layout_and_values() {
    let (domain, _node) = circle(50.0).start_isolated();
    let clouds = peer(
        domain,
        &[
            "cloud",
            "--topic",
            "/otm_sim/material_points",
            "--count",
            "3",
            "--timeout",
            "30",
        ],
        Duration::from_secs(45),
    );
    let mut last_stamp = -1.0;
    for c in clouds.as_array().unwrap() {
        assert_eq!(c["height"], 1);
        assert_eq!(c["width"], 8);
        assert_eq!(c["is_bigendian"], false);
        assert_eq!(c["point_step"], 24);
        assert_eq!(c["row_step"], 24 * 8);
        assert_eq!(c["data_len"], 24 * 8);
        assert_eq!(c["frame_id"], "world");
        let fields: Vec<(String, u64, u64, u64)> = c["fields"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| {
                (
                    f[0].as_str().unwrap().to_owned(),
                    f[1].as_u64().unwrap(),
                    f[2].as_u64().unwrap(),
                    f[3].as_u64().unwrap(),
                )
            })
            .collect();
        let want: Vec<(String, u64, u64, u64)> = ["x", "y", "z", "density", "volume", "mass"]
            .iter()
            .enumerate()
            .map(|(i, n)| (n.to_string(), 4 * i as u64, 7, 1))
            .collect();
        assert_eq!(fields, want);
        // kappa = 0 and omega = 0: the circle of radius 1 at angles i pi/4.
        let stamp = c["stamp"].as_f64().unwrap();
        assert!(stamp > last_stamp, "stamps increase with simulation time");
        last_stamp = stamp;
        let col = |n: &str| -> Vec<f64> {
            c["columns"][n]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        };
        for i in 0..8 {
            let a = i as f64 * std::f64::consts::FRAC_PI_4;
            // FLOAT32 on the wire: compare to f32 round-off (relative 6e-8, values <= 8).
            let tol = 1e-6;
            assert!((col("x")[i] - a.cos()).abs() < tol);
            assert!((col("y")[i] - a.sin()).abs() < tol);
            assert!((col("z")[i] - 0.1 * i as f64).abs() < tol);
            assert!((col("density")[i] - (1.0 + i as f64)).abs() < tol);
            assert!((col("volume")[i] - 0.5).abs() < tol);
            assert!((col("mass")[i] - 0.5 * (1.0 + i as f64)).abs() < tol);
        }
    }
}

#[test]
fn changing_kappa_and_angular_velocity_while_running_shows_in_the_cloud() {
    let (domain, _node) = circle(50.0).start_isolated();
    let r = params(
        domain,
        "/otm_sim",
        serde_json::json!([[
            "set_atomically",
            [
                ["kappa", 0.5],
                ["advection.type", "rigid"],
                ["advection.angular_velocity", [0.0, 0.0, 2.0]]
            ]
        ]]),
    );
    assert_eq!(r[0]["successful"], true, "{r:?}");
    let clouds = peer(
        domain,
        &["cloud", "--count", "2", "--timeout", "30"],
        Duration::from_secs(45),
    );
    let c = &clouds[1];
    let x: Vec<f64> = c["columns"]["x"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let y: Vec<f64> = c["columns"]["y"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    // The radius grew (kappa > 0) and the point 0 left the x axis (rotation).
    let r0 = (x[0] * x[0] + y[0] * y[0]).sqrt();
    assert!(
        r0 > 1.0 + 1e-3,
        "radius {r0} did not grow after kappa was set"
    );
    assert!(
        y[0].abs() > 1e-3,
        "point 0 did not rotate: ({}, {})",
        x[0],
        y[0]
    );
}

#[test]
fn control_services() {
    let (domain, _node) = circle(50.0).start_isolated();
    let r = params(
        domain,
        "/otm_sim",
        serde_json::json!([
            ["get_state"],
            ["step", 3],
            ["set_state", 2],
            ["get_state"],
            ["set_state", 2],
            ["step", 3],
            ["reset", 0],
            ["set_state", 1],
            ["get_state"],
        ]),
    );
    assert_eq!(r[0], serde_json::json!({"state": 1, "result": 1}));
    assert_eq!(
        r[1]["result"], 3,
        "stepping while playing is INCORRECT_STATE: {r:?}"
    );
    assert_eq!(r[2]["result"], 1);
    assert_eq!(r[3]["state"], 2);
    assert_eq!(r[4]["result"], 101, "ALREADY_IN_TARGET_STATE");
    assert_eq!(r[5]["result"], 1);
    assert_eq!(r[6]["result"], 1);
    assert_eq!(r[7]["result"], 1);
    assert_eq!(r[8]["state"], 1);
}

#[test]
fn two_nodes_in_one_domain_do_not_cross_talk() {
    require_isolated_netns();
    let domain = support::domain();
    let _a = circle(50.0).start(domain);
    let _b = circle(50.0).named("/lab", "sim2").start(domain);
    let r = params(
        domain,
        "/otm_sim",
        serde_json::json!([["set", [["kappa", 0.25]]], ["get", ["kappa"]]]),
    );
    assert_eq!(r[1], serde_json::json!([0.25]));
    let r = params(domain, "/lab/sim2", serde_json::json!([["get", ["kappa"]]]));
    assert_eq!(
        r[0],
        serde_json::json!([0.0]),
        "the other node's kappa changed"
    );
    let d = peer(
        domain,
        &[
            "diagnostics",
            "--require",
            "sim2: solver",
            "--hardware-id",
            "/lab/sim2",
            "--timeout",
            "30",
        ],
        Duration::from_secs(45),
    );
    assert_eq!(d["sim2: solver"]["values"]["kappa [m^2/s]"], "0.000000e0");
    let c = peer(
        domain,
        &[
            "cloud",
            "--topic",
            "/lab/sim2/material_points",
            "--count",
            "1",
            "--timeout",
            "30",
        ],
        Duration::from_secs(45),
    );
    assert_eq!(c[0]["width"], 8);
}

#[test]
fn malformed_requests_never_crash_the_node_or_change_it() {
    let (domain, _node) = circle(50.0).start_isolated();
    let r = peer(
        domain,
        &["malformed", "--timeout", "60"],
        Duration::from_secs(90),
    );
    assert!(r["sent"].as_u64().unwrap() >= 20);
    assert_eq!(r["after"], serde_json::json!([0.0, "world"]));
}

/// Starts `ros_peer.py events --count N` (the /parameter_events reader) and waits, bounded, for
/// its "ready" line: its reader matched the node's writer (the events are volatile).
fn events_peer(domain: u16, count: u32) -> support::Guarded {
    let mut cmd = Command::new(support::python());
    cmd.arg(support::root().join("tests/python/ros_peer.py"))
        .args(["events", "--count", &count.to_string(), "--timeout", "40"])
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let mut events = support::Guarded(cmd.spawn().expect("spawn events peer"));
    let stderr = events.0.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    let ready_by = Instant::now() + Duration::from_secs(30);
    loop {
        let left = ready_by.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) if line.trim() == "ready" => break,
            Ok(_) => {}
            Err(_) => panic!("events peer not ready within 30 s"),
        }
    }
    events
}

/// Waits (45 s at most) for the events peer to exit successfully; its JSON output.
fn finish_events_peer(mut events: support::Guarded) -> Value {
    let deadline = Instant::now() + Duration::from_secs(45);
    let status = loop {
        if let Some(s) = events.0.try_wait().expect("try_wait") {
            break s;
        }
        assert!(Instant::now() < deadline, "events peer did not finish");
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut out = String::new();
    use std::io::Read;
    events
        .0
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    assert!(status.success(), "events peer: {out}");
    let v: Value = serde_json::from_str(out.trim()).unwrap();
    v
}

#[test]
fn parameter_events_on_change() {
    let (domain, _node) = circle(50.0).start_isolated();
    // Waits (bounded) for the peer's reader to match the node's writers: events are volatile.
    let events = events_peer(domain, 1);
    // Several changes, spread over the time the events reader needs to match.
    let mut ops = Vec::new();
    for i in 1..=10 {
        ops.push(serde_json::json!(["set", [["kappa", 0.001 * i as f64]]]));
        ops.push(serde_json::json!(["get", ["kappa"]]));
    }
    params(domain, "/otm_sim", Value::Array(ops));
    let v = finish_events_peer(events);
    assert!(v[0]["kappa"].as_f64().unwrap() > 0.0, "{v}");
}

#[test]
fn fast_dds_layout_from_a_ros2_client_enhanced_client() {
    use ros2_client::rcl_interfaces::{GetParametersRequest, GetParametersResponse};
    use ros2_client::{
        Context, ContextOptions, Name, NodeName, NodeOptions, ServiceMapping, ServiceTypeName,
    };
    let (domain, _node) = circle(50.0).start_isolated();
    let ctx = Context::with_options(ContextOptions::new().domain_id(domain)).unwrap();
    let mut client_node = ctx
        .new_node(
            NodeName::new("/", "enhanced_client").unwrap(),
            NodeOptions::new(),
        )
        .unwrap();
    let qos = ros2_client::QosProfile::publisher_default()
        .history(ros2_client::qos::History::KeepLast { depth: 10 });
    let client = client_node
        .create_client::<GetParametersRequest, GetParametersResponse>(
            ServiceMapping::Enhanced,
            &Name::new("/otm_sim", "get_parameters").unwrap(),
            &ServiceTypeName::new("rcl_interfaces", "GetParameters"),
            qos.clone(),
            qos,
        )
        .unwrap();
    // Volatile requests sent before discovery are lost: resend until answered (bounded).
    let deadline = Instant::now() + Duration::from_secs(30);
    let values = 'outer: loop {
        assert!(
            Instant::now() < deadline,
            "no Enhanced-layout reply within 30 s"
        );
        let id = client
            .send_request(GetParametersRequest {
                names: vec!["frame_id".into(), "rate_hz".into()],
            })
            .unwrap();
        let wait = Instant::now() + Duration::from_secs(1);
        while Instant::now() < wait {
            if let Ok(Some((rid, resp))) = client.receive_response()
                && rid == id
            {
                break 'outer resp.values;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    };
    let values: Vec<ros2_client::ParameterValue> = values.into_iter().map(Into::into).collect();
    assert_eq!(
        values,
        [
            ros2_client::ParameterValue::String("world".into()),
            ros2_client::ParameterValue::Double(50.0)
        ]
    );
}

/// 8 parameter clients setting and getting concurrently for 30 s get every reply, and the tick
/// rate holds while they do (long: run by the full test command).
#[test]
#[ignore]
fn eight_clients_for_30_s_get_every_reply_and_the_tick_rate_holds() {
    let (domain, _node) = circle(30.0).start_isolated();
    // `ros2 topic echo /diagnostics` for the whole load (every message, with its receive time).
    let collector = std::thread::spawn(move || {
        peer(
            domain,
            &[
                "diagnostics",
                "--require",
                "otm_sim: timing",
                "otm_sim: solver",
                "--collect",
                "40",
                "--timeout",
                "80",
            ],
            Duration::from_secs(120),
        )
    });
    let ops = serde_json::json!([["hammer", 30.0]]).to_string();
    let handles: Vec<_> = (0..8)
        .map(|_| {
            let ops = ops.clone();
            std::thread::spawn(move || {
                peer(
                    domain,
                    &["params", "--ops", &ops, "--timeout", "60"],
                    Duration::from_secs(90),
                )
            })
        })
        .collect();
    let loads: Vec<Value> = handles
        .into_iter()
        .map(|h| h.join().expect("peer thread")[0].clone())
        .collect();
    let counts: Vec<u64> = loads
        .iter()
        .map(|l| l["round_trips"].as_u64().unwrap())
        .collect();
    assert!(
        counts.iter().all(|&n| n > 10),
        "round trips per client: {counts:?}"
    );
    let d = collector.join().expect("diagnostics thread");

    // The interval in which all 8 clients were hammering (CLOCK_MONOTONIC is system-wide).
    let load_start = loads
        .iter()
        .map(|l| f(&l["start"]))
        .fold(f64::MIN, f64::max);
    let load_end = loads.iter().map(|l| f(&l["end"])).fold(f64::MAX, f64::min);
    let num = |v: &Value| -> f64 { v.as_str().unwrap().parse().unwrap() };
    let under_load: Vec<(f64, f64)> = d["samples"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| (load_start..=load_end).contains(&f(&s["recv"])))
        .filter_map(|s| {
            let t = s["status"].get("otm_sim: timing")?;
            Some((f(&s["recv"]), num(&t["tick"])))
        })
        .collect();
    let (Some(&first), Some(&last)) = (under_load.first(), under_load.last()) else {
        panic!("no diagnostics received in [{load_start:.1}, {load_end:.1}]: {d}");
    };
    let span = last.0 - first.0;
    // The collector and the clients start together; 40 s of collection covers most of the 30 s
    // of load.
    assert!(
        span > 20.0,
        "diagnostics under load span only {span:.1} s of [{load_start:.1}, {load_end:.1}]"
    );
    // Ticks per wall second over the whole load, not one 1-s window: receive jitter (< 0.1 s)
    // is < 0.5 % of the span. Ticks are scheduled at fixed wall times, so only ticks that start
    // late (a preempted solver thread on 2 shared cores) lose time: 3 % allows 0.9 s of them.
    let rate = (last.1 - first.1) / span;
    let late = num(&d["last"]["otm_sim: timing"]["values"]["late ticks"]);
    assert!(
        (rate - 30.0).abs() < 0.9,
        "tick rate {rate:.2} Hz over {span:.1} s of load ({late} late ticks); counts {counts:?}"
    );
    eprintln!("tick rate under load: {rate:.3} Hz over {span:.1} s, {late} late ticks");
    // Ticks are never skipped: each advanced exactly 1/30 s, so sim time = ticks / 30.
    let v = &d["last"]["otm_sim: timing"]["values"];
    let ticks = num(&v["tick"]);
    let sim_time = num(&d["last"]["otm_sim: solver"]["values"]["sim time [s]"]);
    // The diagnostic prints 7 significant digits: relative 1e-6 covers its rounding.
    assert!(
        (sim_time - ticks / 30.0).abs() < 1e-6 * sim_time.max(1.0),
        "sim time {sim_time} after {ticks} ticks"
    );
}

/// The binary with the real solver: remapped name, `-p` overrides, a run that changes kappa and
/// the angular velocity while it runs and sees the effect in the cloud, and SIGINT.
#[test]
fn solver_run_binary_changes_physics_while_running_and_stops_on_sigint() {
    require_isolated_netns();
    let domain = support::domain();
    let scene = support::root().join("config/scenes/expanding_sphere_coarse.yaml");
    let mut cmd = Command::new(support::otm_sim_bin());
    cmd.args(["--ros-args", "-r", "__node:=sim_e2e", "-p"])
        .arg(format!("scene:={}", scene.display()))
        .args([
            "-p",
            "rate_hz:=10.0",
            "-p",
            "real_time_factor:=0.01",
            "-p",
            "recording.enabled:=false",
            "-p",
            "diagnostic_updater.period:=0.2",
        ])
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let mut child = support::Guarded(cmd.spawn().expect("spawn otm_sim"));

    let r = params(
        domain,
        "/sim_e2e",
        serde_json::json!([
            ["get", ["kappa", "scene", "rate_hz"]],
            [
                "set_atomically",
                [
                    ["kappa", 0.0],
                    ["advection.type", "rigid"],
                    ["advection.angular_velocity", [0.0, 0.0, 4.0]]
                ]
            ],
        ]),
    );
    // The scene's kappa (1.0) until changed; the -p values.
    assert_eq!(r[0][0], 1.0, "{r:?}");
    assert_eq!(r[0][2], 10.0);
    assert_eq!(r[1]["successful"], true, "{r:?}");

    let out = std::env::temp_dir().join(format!("otm_e2e_clouds_{}.json", std::process::id()));
    let out_s = out.display().to_string();
    peer(
        domain,
        &[
            "cloud",
            "--topic",
            "/sim_e2e/material_points",
            "--count",
            "4",
            "--timeout",
            "60",
            "--out",
            &out_s,
        ],
        Duration::from_secs(90),
    );
    let clouds: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let _ = std::fs::remove_file(&out);
    let (a, b) = (&clouds[2], &clouds[3]);
    let col = |c: &Value, n: &str| -> Vec<f64> {
        c["columns"][n]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    let dt = b["stamp"].as_f64().unwrap() - a["stamp"].as_f64().unwrap();
    assert!(dt > 0.0, "stamps are simulation time and increase");
    let theta = 4.0 * dt;
    let (xa, ya, za) = (col(a, "x"), col(a, "y"), col(a, "z"));
    let (xb, yb, zb) = (col(b, "x"), col(b, "y"), col(b, "z"));
    assert_eq!(xa.len(), xb.len());
    assert!(xa.len() > 100, "{} points", xa.len());
    // kappa = 0 and a rigid rotation at 4 rad/s about z: every point turned by 4 dt exactly
    // (the solver's exact map); FLOAT32 on the wire, |x| < 7: 1e-5 covers f32 round-off.
    let mut moved = 0.0f64;
    for i in 0..xa.len() {
        let (xr, yr) = (
            theta.cos() * xa[i] - theta.sin() * ya[i],
            theta.sin() * xa[i] + theta.cos() * ya[i],
        );
        assert!(
            (xb[i] - xr).abs() < 1e-5 && (yb[i] - yr).abs() < 1e-5 && (zb[i] - za[i]).abs() < 1e-5,
            "point {i}: ({}, {}, {}) -> ({}, {}, {}), expected ({xr}, {yr}, {})",
            xa[i],
            ya[i],
            za[i],
            xb[i],
            yb[i],
            zb[i],
            za[i]
        );
        moved = moved.max((xb[i] - xa[i]).hypot(yb[i] - ya[i]));
    }
    assert!(moved > 1e-3, "nothing rotated (max displacement {moved})");
    let d = peer(
        domain,
        &[
            "diagnostics",
            "--require",
            "sim_e2e: solver",
            "--hardware-id",
            "/sim_e2e",
            "--timeout",
            "30",
        ],
        Duration::from_secs(45),
    );
    assert_eq!(
        d["sim_e2e: solver"]["values"]["kappa [m^2/s]"], "0.000000e0",
        "{d}"
    );

    // SIGINT: a clean exit, bounded.
    let pid = child.0.id().to_string();
    let status = Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .expect("kill");
    assert!(status.success());
    let deadline = Instant::now() + Duration::from_secs(20);
    let exit = loop {
        if let Some(s) = child.0.try_wait().expect("try_wait") {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "otm_sim did not stop within 20 s of SIGINT"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut err = String::new();
    use std::io::Read;
    child
        .0
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(exit.success(), "exit {exit:?}; stderr:\n{err}");
}

/// `count` otm_msgs/SolverStatus messages from `topic` (as received, oldest first).
fn status(domain: u16, topic: &str, count: usize) -> Vec<Value> {
    let n = count.to_string();
    let v = peer(
        domain,
        &["status", "--topic", topic, "--count", &n, "--timeout", "30"],
        Duration::from_secs(45),
    );
    v.as_array().expect("a list of status messages").clone()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The solver.* parameters over DDS with the real solver: descriptors with ranges, a new
/// time-step factor changes the diffusive dt limit the node reports on ~/status by exactly that
/// factor, a rejected value changes nothing, and a preset change sets the finer values.
#[test]
fn solver_parameters_from_a_cyclone_client_change_the_step() {
    let (domain, _node) = support::scene_node("expanding_sphere_coarse.yaml")
        .p("real_time_factor:=0.001")
        .p("recording.enabled:=false")
        .start_isolated();
    let r = params(
        domain,
        "/otm_sim",
        serde_json::json!([
            ["set_state", 2],
            [
                "describe",
                [
                    "solver.dt_factor",
                    "solver.gamma",
                    "solver.threads",
                    "solver.scheme"
                ]
            ],
            ["list", ["solver"], 0],
            ["get", ["solver.dt_factor", "accuracy"]],
        ]),
    );
    assert_eq!(r[0]["result"], 1, "paused: {r:?}");
    let d = &r[1];
    assert_eq!(d[0]["type"], 3);
    assert_eq!(
        d[0]["floating_point_range"][0],
        serde_json::json!([1e-4, 10.0, 0.0])
    );
    assert!(
        d[0]["description"]
            .as_str()
            .unwrap()
            .contains("h_min^2 / kappa"),
        "{d}"
    );
    assert_eq!(
        d[1]["floating_point_range"][0],
        serde_json::json!([0.1, 20.0, 0.0])
    );
    assert_eq!(d[2]["read_only"], true);
    assert_eq!(d[2]["integer_range"][0], serde_json::json!([0, 1024, 0]));
    assert!(
        d[3]["additional_constraints"]
            .as_str()
            .unwrap()
            .contains("lumped_floor"),
        "{d}"
    );
    // list_parameters with prefix "solver": every declared solver.* parameter, no other.
    let declared = otm_sim_specs()
        .iter()
        .filter(|p| p.name.starts_with("solver."))
        .count();
    assert_eq!(
        r[2]["names"].as_array().unwrap().len(),
        declared,
        "{}",
        r[2]
    );
    assert_eq!(r[3], serde_json::json!([0.25, "balanced"]));

    // Paused: the status repeats the last step's report.
    let before = status(domain, "/otm_sim/status", 2);
    let d0 = f(&before[1]["dt_limit_diffusive"]);
    let step0 = before[1]["step"].as_u64().unwrap();
    assert!(d0 > 0.0 && d0.is_finite(), "{before:?}");

    let r = params(
        domain,
        "/otm_sim",
        serde_json::json!([
            ["set", [["solver.dt_factor", 0.125]]],
            ["set", [["solver.dt_factor", -1.0]]],
            ["set", [["solver.dt_factor", 11.0]]],
            ["get", ["solver.dt_factor"]],
            ["step", 1],
        ]),
    );
    assert_eq!(r[0][0]["successful"], true, "{r:?}");
    for i in [1, 2] {
        assert_eq!(r[i][0]["successful"], false, "{r:?}");
        let reason = r[i][0]["reason"].as_str().unwrap();
        assert!(reason.contains("[0.0001, 10]"), "{reason}");
    }
    assert_eq!(
        r[3],
        serde_json::json!([0.125]),
        "the rejected sets left it"
    );
    assert_eq!(r[4]["result"], 1);
    let after = status(domain, "/otm_sim/status", 2);
    let d1 = f(&after[1]["dt_limit_diffusive"]);
    assert!(after[1]["step"].as_u64().unwrap() > step0, "{after:?}");
    // dt_limit = c h_min^2 / kappa: the closest nodes move between the reports (one tick of
    // 5e-5 s each, near t = 0 where the front moves fastest; measured: h_min^2 changed by 2e-3
    // over two ticks), so the ratio is the factors' to 5e-3.
    assert!(
        (d1 / d0 - 0.5).abs() < 5e-3,
        "diffusive dt limit {d0} -> {d1} after dt_factor 0.25 -> 0.125"
    );
    assert!(f(&after[1]["dt"]) <= d1 * (1.0 + 1e-12), "{after:?}");
    // The typed status names the bound that set dt, and dt is that bound (a sphere has no
    // concave wall: its wall limit is inf; nothing was put back on its wall).
    let dt = f(&after[1]["dt"]);
    assert_eq!(after[1]["dt_limit_wall"], "inf", "{after:?}");
    match after[1]["dt_limited_by"].as_str().unwrap() {
        "diffusive" => assert!((dt - d1).abs() <= 1e-12 * d1, "{after:?}"),
        "displacement" => {
            let l = f(&after[1]["dt_limit_displacement"]);
            assert!((dt - l).abs() <= 1e-12 * l, "{after:?}")
        }
        // The step landed on the end of the 5e-5 s tick, below every limit.
        "interval" => assert!(dt < d1, "{after:?}"),
        other => panic!("dt limited by {other}: {after:?}"),
    }
    assert_eq!(after[1]["spill_ratio"], 0.0, "{after:?}");

    // A preset change sets the finer values (and applies them at the next step).
    let r = params(
        domain,
        "/otm_sim",
        serde_json::json!([
            ["set", [["accuracy", "precise"]]],
            [
                "get",
                [
                    "solver.gamma",
                    "solver.scheme",
                    "solver.dt_factor",
                    "solver.mass_floor"
                ]
            ],
            ["step", 1],
        ]),
    );
    assert_eq!(r[0][0]["successful"], true, "{r:?}");
    assert_eq!(r[1], serde_json::json!([1.2, "lumped", 0.25, 0.1]));
    let last = status(domain, "/otm_sim/status", 1);
    assert_eq!(last[0]["accuracy"], "precise");
    // precise's gamma 1.2 changes the support spacing's neighbourhoods, not dt_factor; back at
    // balanced the diffusive limit is dt_factor 0.25's again (1e-2: four ticks of node motion
    // since d0, 2e-3 per two).
    let r = params(
        domain,
        "/otm_sim",
        serde_json::json!([["set", [["accuracy", "balanced"]]], ["step", 1]]),
    );
    assert_eq!(r[0][0]["successful"], true, "{r:?}");
    let last = status(domain, "/otm_sim/status", 1);
    assert_eq!(last[0]["accuracy"], "balanced");
    let d2 = f(&last[0]["dt_limit_diffusive"]);
    assert!((d2 / d0 - 1.0).abs() < 1e-2, "{d0} -> {d2} back at 0.25");
}

/// otm_msgs/srv/LoadScene from the Cyclone peer: a good scene replaces the running one (cloud
/// and ~/status change to it); a missing file and invalid YAML are refused with a message
/// naming the file and the problem, and the simulation goes on unchanged.
#[test]
fn load_scene_over_dds() {
    let (domain, _node) = support::scene_node("expanding_sphere_coarse.yaml")
        .p("real_time_factor:=0.001")
        .p("recording.enabled:=false")
        .start_isolated();
    let s0 = status(domain, "/otm_sim/status", 1);
    let p0 = s0[0]["point_count"].as_u64().unwrap();
    let disc = support::root().join("config/scenes/disc_2d.yaml");
    let disc_s = disc.display().to_string();
    let bad_yaml = std::env::temp_dir().join(format!("otm_bad_scene_{}.yaml", std::process::id()));
    std::fs::write(&bad_yaml, "name: [unclosed\ndimension: 3\n").unwrap();
    let bad_yaml_s = bad_yaml.display().to_string();
    let r = params(
        domain,
        "/otm_sim",
        serde_json::json!([["load", disc_s], ["get", ["scene", "kappa"]],]),
    );
    assert_eq!(r[0]["success"], true, "{r:?}");
    let message = r[0]["message"].as_str().unwrap().to_owned();
    assert!(message.contains("disc_2d.yaml"), "{message}");
    assert_eq!(r[1][0], disc_s);
    let s1 = status(domain, "/otm_sim/status", 2);
    let p1 = s1[1]["point_count"].as_u64().unwrap();
    assert_ne!(p1, p0, "the point count did not change: {s1:?}");
    assert!(
        message.contains(&format!("{p1} material points")),
        "{message} vs {s1:?}"
    );
    let cloud = peer(
        domain,
        &["cloud", "--count", "1", "--timeout", "30"],
        Duration::from_secs(45),
    );
    assert_eq!(cloud[0]["width"].as_u64().unwrap(), p1);
    // A 2-D scene: z = 0.
    assert!(
        cloud[0]["columns"]["z"]
            .as_array()
            .unwrap()
            .iter()
            .all(|z| z.as_f64() == Some(0.0))
    );

    let r = params(
        domain,
        "/otm_sim",
        serde_json::json!([
            ["load", "/nonexistent/scene.yaml"],
            ["load", bad_yaml_s],
            ["get", ["scene"]],
        ]),
    );
    let _ = std::fs::remove_file(&bad_yaml);
    assert_eq!(r[0]["success"], false, "{r:?}");
    let m = r[0]["message"].as_str().unwrap();
    // Outside the allowed scene directories: refused before it is looked up.
    assert!(
        m.contains("/nonexistent/scene.yaml") && m.contains("not a scene file in an allowed"),
        "{m}"
    );
    assert_eq!(r[1]["success"], false, "{r:?}");
    let m = r[1]["message"].as_str().unwrap();
    assert!(m.contains(&bad_yaml_s), "{m}");
    assert_eq!(
        r[2],
        serde_json::json!([disc_s]),
        "the scene parameter is unchanged"
    );
    // Still the loaded scene, still ticking.
    let s2 = status(domain, "/otm_sim/status", 3);
    for s in &s2 {
        assert_eq!(s["point_count"].as_u64().unwrap(), p1);
        assert_eq!(s["paused"], false);
    }
    assert!(f(&s2[2]["sim_time"]) > f(&s2[0]["sim_time"]), "{s2:?}");
}

/// `~/nodes` with the real solver: the PointCloud2 layout (x y z FLOAT32), one point per node of
/// ~/status, every node inside the container (a sphere of radius 7 at the origin).
#[test]
fn nodes_cloud_layout_count_and_container() {
    let (domain, _node) = support::scene_node("expanding_sphere_coarse.yaml")
        .p("publish.nodes:=true")
        .p("recording.enabled:=false")
        .start_isolated();
    let clouds = peer(
        domain,
        &[
            "cloud",
            "--topic",
            "/otm_sim/nodes",
            "--count",
            "2",
            "--timeout",
            "30",
        ],
        Duration::from_secs(45),
    );
    let s = status(domain, "/otm_sim/status", 1);
    let nodes = s[0]["node_count"].as_u64().unwrap();
    assert!(nodes > 100, "{s:?}");
    for c in clouds.as_array().unwrap() {
        assert_eq!(c["height"], 1);
        assert_eq!(c["width"].as_u64().unwrap(), nodes);
        assert_eq!(c["point_step"], 12);
        assert_eq!(c["data_len"].as_u64().unwrap(), 12 * nodes);
        assert_eq!(c["frame_id"], "world");
        assert_eq!(
            c["fields"],
            serde_json::json!([["x", 0, 7, 1], ["y", 4, 7, 1], ["z", 8, 7, 1]])
        );
        let col =
            |n: &str| -> Vec<f64> { c["columns"][n].as_array().unwrap().iter().map(f).collect() };
        let (x, y, z) = (col("x"), col("y"), col("z"));
        for i in 0..x.len() {
            let r = (x[i] * x[i] + y[i] * y[i] + z[i] * z[i]).sqrt();
            // Nodes may sit on the wall; FLOAT32 rounds 7 m to ~4e-7 m.
            assert!(r <= 7.0 + 1e-5, "node {i} at radius {r}");
        }
    }
}

/// `-r` topic remapping: the peer finds the clouds, /diagnostics and ~/status under their new
/// DDS names (`rt/<remapped>`), and nothing under the old ones.
#[test]
fn remapped_topics_over_dds() {
    let (domain, _node) = support::scene_node("expanding_sphere_coarse.yaml")
        .p("recording.enabled:=false")
        .p("diagnostic_updater.period:=0.2")
        .r("~/material_points:=cloud")
        .r("/diagnostics:=/diag")
        .r("otm_sim:~/status:=/sim/status")
        .r("other_node:/clock:=/not_this")
        .start_isolated();
    let c = peer(
        domain,
        &[
            "cloud",
            "--topic",
            "/cloud",
            "--count",
            "1",
            "--timeout",
            "30",
        ],
        Duration::from_secs(45),
    );
    assert!(c[0]["width"].as_u64().unwrap() > 100);
    let d = peer(
        domain,
        &[
            "diagnostics",
            "--topic",
            "/diag",
            "--require",
            "otm_sim: solver",
            "--timeout",
            "30",
        ],
        Duration::from_secs(45),
    );
    assert_eq!(d["otm_sim: solver"]["hardware_id"], "/otm_sim");
    let s = status(domain, "/sim/status", 1);
    assert!(s[0]["point_count"].as_u64().unwrap() > 100);
    let t = peer(
        domain,
        &[
            "topics",
            "--wait",
            "20",
            "--until",
            "rt/cloud",
            "rt/diag",
            "rt/sim/status",
            "rt/clock",
        ],
        Duration::from_secs(30),
    );
    let names: Vec<&str> = t
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    for want in [
        "rt/cloud",
        "rt/diag",
        "rt/sim/status",
        "rt/clock",
        "rt/parameter_events",
    ] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
    for gone in [
        "rt/otm_sim/material_points",
        "rt/diagnostics",
        "rt/otm_sim/status",
        "rt/not_this",
    ] {
        assert!(!names.contains(&gone), "{gone} still offered: {names:?}");
    }
}

/// The node's /rosout goes into its bag: a rejected parameter is logged as WARN (with the
/// reason) on /rosout, and the bag read back holds it as rcl_interfaces/msg/Log.
#[test]
fn rosout_is_recorded_in_the_bag() {
    use otm_sim::msgs::{Log, RosMessage};
    let dir = std::env::temp_dir().join(format!("otm_rosout_bag_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (domain, node) = support::scene_node("expanding_sphere_coarse.yaml")
        .p(&format!("recording.directory:={}", dir.display()))
        .start_isolated();
    let r = params(
        domain,
        "/otm_sim",
        serde_json::json!([["set", [["kappa", -1.0]]], ["get", ["kappa"]]]),
    );
    assert_eq!(r[0][0]["successful"], false);
    drop(node); // SIGINT path: the bag is finished.
    let bags: Vec<_> = std::fs::read_dir(&dir)
        .expect("bag directory")
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(bags.len(), 1, "{bags:?}");
    let reader = otm_sim::recorder::BagReader::open(&bags[0]).expect("bag");
    let logs: Vec<Log> = reader
        .messages()
        .map(|m| m.expect("message"))
        .filter(|m| m.topic == "/rosout")
        .map(|m| {
            assert_eq!(m.type_name, "rcl_interfaces/msg/Log");
            Log::from_cdr(&m.data).expect("Log CDR")
        })
        .collect();
    // An independent reader: rosbags registers rcl_interfaces/msg/Log from the schema in the
    // bag and checks its RIHS01 hash against the channel's topic_type_hash.
    let out = dir.join("rb.json");
    let r = support::run_python(
        "bag_rosbags.py",
        &["--out", out.to_str().unwrap(), bags[0].to_str().unwrap()],
        Duration::from_secs(120),
    );
    assert!(
        r.status.success(),
        "bag_rosbags.py: {}",
        String::from_utf8_lossy(&r.stderr)
    );
    let rb: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let t = &rb["topics"]["/rosout"];
    assert_eq!(t["type"], "rcl_interfaces/msg/Log", "{}", rb["topics"]);
    assert_eq!(t["hash"], rb["hash_checked"]["/rosout"]);
    assert_eq!(t["qos"][0]["durability"], "transient_local", "{t}");
    let warned = rb["messages"].as_array().unwrap().iter().any(|m| {
        m["topic"] == "/rosout"
            && m["value"]["level"] == 30
            && m["value"]["msg"]
                .as_str()
                .unwrap()
                .contains("'kappa' rejected")
    });
    assert!(warned, "rosbags found no WARN on /rosout");
    assert!(
        logs.iter()
            .any(|l| l.level == 20 && l.msg.contains("started") && l.name == "otm_sim"),
        "{logs:?}"
    );
    assert!(
        logs.iter().any(|l| l.level == 30
            && l.msg.contains("'kappa' rejected")
            && l.msg.contains("[0, 1000]")),
        "no WARN for the rejected kappa: {logs:?}"
    );
    assert!(
        logs.iter().any(|l| l.msg.contains("shutting down")),
        "{logs:?}"
    );
}

/// `ros2 node info` takes a node's services from its readers in ros_discovery_info: every
/// service's request reader is listed in the node's entry (found through DDS discovery).
#[test]
fn ros_discovery_info_lists_the_services() {
    let (domain, _node) = circle(50.0).start_isolated();
    let g = peer(
        domain,
        &[
            "graph",
            "--node",
            "otm_sim",
            "--namespace",
            "/",
            "--min-readers",
            "11",
            "--timeout",
            "40",
        ],
        Duration::from_secs(50),
    );
    let readers: Vec<&str> = g["readers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    for s in [
        "describe_parameters",
        "get_parameters",
        "get_parameter_types",
        "list_parameters",
        "set_parameters",
        "set_parameters_atomically",
        "get_simulation_state",
        "set_simulation_state",
        "reset_simulation",
        "step_simulation",
        "load_scene",
    ] {
        let want = format!("rq/otm_sim/{s}Request");
        assert!(
            readers.contains(&want.as_str()),
            "{want} missing: {readers:?}"
        );
    }
    let writers: Vec<&str> = g["writers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    for w in [
        "rt/otm_sim/material_points",
        "rt/diagnostics",
        "rt/rosout",
        "rt/otm_sim/status",
    ] {
        assert!(writers.contains(&w), "{w} missing: {writers:?}");
    }
}

/// A preset change over DDS announces the finer values it set on /parameter_events, in the same
/// event as `accuracy` itself.
#[test]
fn a_preset_change_announces_the_solver_values_on_parameter_events() {
    let (domain, _node) = circle(50.0).start_isolated();
    let events = events_peer(domain, 2);
    // Alternate presets (each change differs in several solver values), spread over the time
    // the events reader needs to match.
    let mut ops = Vec::new();
    for i in 0..10 {
        let preset = if i % 2 == 0 { "precise" } else { "draft" };
        ops.push(serde_json::json!(["set", [["accuracy", preset]]]));
        ops.push(serde_json::json!(["get", ["accuracy"]]));
    }
    params(domain, "/otm_sim", Value::Array(ops));
    let v = finish_events_peer(events);
    for e in v.as_array().unwrap() {
        match e["accuracy"].as_str() {
            // Each event carries what changed: draft and precise share the scheme and the
            // width schedule, so neither appears.
            Some("precise") => {
                assert_eq!(e["solver.gamma"], 1.2, "{e}");
                assert_eq!(e["solver.integration"], "walls", "{e}");
                assert!(e.get("solver.scheme").is_none(), "{e}");
            }
            Some("draft") => {
                assert_eq!(e["solver.gamma"], 1.8, "{e}");
                assert_eq!(e["solver.integration"], "point", "{e}");
                assert_eq!(e["solver.max_displacement"], 1.0, "{e}");
                assert!(e.get("solver.scheme").is_none(), "{e}");
            }
            _ => panic!("an event without accuracy: {e}"),
        }
    }
}

/// A scene the solver cannot run at the requested real-time factor (the medium expanding
/// sphere, 1,259 MPs, kappa = 1, at `real_time_factor` 1000: 50 s of simulated time asked per tick, thousands of steps; its steps
/// of a few ms fit several to a tick, where the fine sphere's 20-50 ms steps on the loaded
/// machine come near the 50 ms period and make single ticks late) keeps
/// the tick rate: ~/status arrives at about `rate_hz`, each tick advances less simulated time
/// than requested, the achieved real-time factor is far below the requested one and the timing
/// status is WARN "solver behind"; shutdown comes within about a tick.
#[test]
fn tick_rate_holds_when_the_solver_cannot_keep_the_real_time_factor() {
    use otm_sim::msgs::SolverStatus;
    use ros2_client::{Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions};
    let rate = 20.0;
    let rtf = 1000.0;
    let (domain, node) = support::scene_node("expanding_sphere_medium.yaml")
        .p("real_time_factor:=1000.0")
        .p("diagnostic_updater.period:=0.2")
        .p("recording.enabled:=false")
        .start_isolated();

    // ~/status as an rclpy subscriber would take it (reliable, keep last 10), received here so
    // that the arrival instants are measured without a process in between.
    let ctx = Context::with_options(ContextOptions::new().domain_id(domain)).unwrap();
    let mut sub_node = ctx
        .new_node(
            NodeName::new("/", "status_rate").unwrap(),
            NodeOptions::new(),
        )
        .unwrap();
    let qos = ros2_client::QosProfile::publisher_default()
        .reliability(ros2_client::qos::Reliability::Reliable {
            when_full: ros2_client::qos::WhenFull::Wait(Duration::from_millis(100)),
        })
        .history(ros2_client::qos::History::KeepLast { depth: 10 });
    let topic = sub_node
        .create_topic(
            &Name::new("/otm_sim", "status").unwrap(),
            MessageTypeName::new("otm_msgs", "SolverStatus"),
            &qos,
        )
        .unwrap();
    let sub = sub_node
        .create_subscription::<SolverStatus>(&topic, None)
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut got: Vec<(Instant, SolverStatus)> = Vec::new();
    let mut first: Option<Instant> = None;
    // 1 s to let the node's 1 s rate window fill, then 3 s measured.
    while Instant::now() < deadline && first.is_none_or(|f| f.elapsed() < Duration::from_secs(4)) {
        match sub.take() {
            Ok(Some((m, _))) => {
                let now = Instant::now();
                first.get_or_insert(now);
                if now.duration_since(first.unwrap()) >= Duration::from_secs(1) {
                    got.push((now, m));
                }
            }
            _ => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    assert!(got.len() > 20, "{} status messages in 3 s", got.len());
    let (t0, s0) = &got[0];
    let (t1, s1) = &got[got.len() - 1];
    let wall = t1.duration_since(*t0).as_secs_f64();
    let arrival_rate = (got.len() - 1) as f64 / wall;
    let sim_rtf = (s1.sim_time - s0.sim_time) / wall;
    // The node reports the rtf over its last second: measure the same span here.
    let (tw, sw) = got
        .iter()
        .find(|(t, _)| t1.duration_since(*t) <= Duration::from_secs(1))
        .unwrap();
    let window_rtf = (s1.sim_time - sw.sim_time) / t1.duration_since(*tw).as_secs_f64();
    eprintln!(
        "~/status at {arrival_rate:.2} Hz (asked {rate}); rtf {sim_rtf:.4} measured over 3 s, \
         {window_rtf:.4} over the last 1 s, {:.4} reported (asked {rtf}); {} substeps in {:.1} ms \
         last tick",
        s1.real_time_factor,
        s1.substeps,
        s1.step_wall_time * 1e3
    );
    // 20 % of 20 Hz: arrivals are measured behind DDS delivery on 2 cores shared with the solver's
    // pool and other builds; the old behaviour (every substep of 50 s of simulated time per tick)
    // ran far under 1 Hz. The achieved rtf measured here is ~20 (steps of ~12 ms): < 0.1 of the
    // requested 1000 leaves a wide margin.
    assert!(
        (arrival_rate - rate).abs() < 0.2 * rate,
        "~/status at {arrival_rate:.2} Hz, asked {rate} Hz"
    );
    assert!(
        sim_rtf > 0.0 && sim_rtf < 0.1 * rtf,
        "achieved real-time factor {sim_rtf}"
    );
    assert!(
        s1.real_time_factor > 0.0 && s1.real_time_factor < 0.1 * rtf,
        "reported rtf {}",
        s1.real_time_factor
    );
    // The reported factor is simulated over wall time across the node's last second: the same
    // span measured at the receiver agrees to 15 % (arrival jitter moves the span's ends by
    // milliseconds; measured: 15.17 reported vs 15.17 received).
    assert!(
        (s1.real_time_factor - window_rtf).abs() < 0.15 * window_rtf,
        "reported rtf {} vs {window_rtf} received over the last second",
        s1.real_time_factor
    );
    // Each tick advanced less than rtf / rate_hz = 50 s: over the run, far less in total.
    let ticks = got.len() as f64;
    assert!(s1.sim_time - s0.sim_time < ticks * rtf / rate);
    // The typed status carries the timing as numbers: the tick rate the node measured holds,
    // and every tick between the two messages was short (each message is one tick).
    assert!(
        (s1.tick_rate - rate).abs() < 0.2 * rate,
        "reported tick rate {} Hz, asked {rate}",
        s1.tick_rate
    );
    assert!(
        s1.short_ticks - s0.short_ticks >= got.len() as u64 - 1,
        "short ticks {} -> {} over {} messages",
        s0.short_ticks,
        s1.short_ticks,
        got.len()
    );

    let d = peer(
        domain,
        &[
            "diagnostics",
            "--require",
            "otm_sim: timing",
            "--timeout",
            "20",
        ],
        Duration::from_secs(30),
    );
    let timing = &d["otm_sim: timing"];
    let v = &timing["values"];
    let num = |k: &str| -> f64 { v[k].as_str().unwrap().parse().unwrap() };
    assert_eq!(timing["level"], 1, "{timing}");
    let msg = timing["message"].as_str().unwrap();
    assert!(msg.starts_with("solver behind: real-time factor "), "{msg}");
    assert!(msg.contains(" of 1000.000; steps of "), "{msg}");
    assert!(num("real-time factor achieved [1]") < 0.1 * rtf, "{timing}");
    assert_eq!(num("real-time factor requested [1]"), rtf);
    assert!(
        (num("tick rate achieved [Hz]") - rate).abs() < 0.2 * rate,
        "{timing}"
    );
    assert!(
        num("sim time advanced last tick [s]") < num("sim time requested per tick [s]"),
        "{timing}"
    );

    // SIGINT path: the shutdown flag; the tick in progress ends within its budget and a step.
    let start = Instant::now();
    drop(node);
    let took = start.elapsed();
    eprintln!("shutdown took {took:?}");
    // 2 s: the node's own teardown (DDS participant, threads) dominates; the old behaviour
    // finished a tick of 50 s of simulated time first (minutes).
    assert!(took < Duration::from_secs(2), "shutdown took {took:?}");
}

/// The angle \[rad\] of the centroid of a cloud's x, y columns about the origin.
fn centroid_angle(cloud: &Value) -> f64 {
    let col = |k: &str| -> Vec<f64> {
        cloud["columns"][k]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    let (x, y) = (col("x"), col("y"));
    let n = x.len() as f64;
    (y.iter().sum::<f64>() / n).atan2(x.iter().sum::<f64>() / n)
}

/// A set is answered with the solver's verdict. On a 2-D scene a z velocity and a
/// rotation about x are refused (`successful: false` with the solver's reason; main answered
/// both successful and only printed the solver's refusal to stderr) and change nothing; sets
/// that are answered successful are in force at the next step, one per family, read back from
/// the node's output: kappa from `~/status`, the advection field from the cloud's rotation
/// rate, `frame_id` and `publish.max_points` from the cloud.
#[test]
fn a_set_is_answered_with_the_solvers_verdict_and_then_in_force() {
    let (domain, _node) = support::scene_node("disc_2d.yaml")
        .p("real_time_factor:=0.001")
        .p("recording.enabled:=false")
        .start_isolated();
    let r = params(
        domain,
        "/otm_sim",
        serde_json::json!([
            [
                "set",
                [
                    ["advection.velocity", [0.0, 0.0, 1.0]],
                    ["advection.angular_velocity", [1.0, 0.0, 4.0]]
                ]
            ],
            [
                "set_atomically",
                [["kappa", 0.02], ["advection.center", [0.0, 0.0, 0.5]]]
            ],
            [
                "get",
                [
                    "advection.velocity",
                    "advection.angular_velocity",
                    "advection.center",
                    "kappa"
                ]
            ],
        ]),
    );
    for (i, needle) in [
        "advection.velocity': a 2-D scene takes 2 components",
        "about z",
    ]
    .iter()
    .enumerate()
    {
        assert_eq!(r[0][i]["successful"], false, "{r:?}");
        let reason = r[0][i]["reason"].as_str().unwrap();
        assert!(reason.contains(needle), "{reason}");
    }
    assert_eq!(r[1]["successful"], false, "{r:?}");
    assert_eq!(
        r[2],
        serde_json::json!([[0.0, 0.0, 0.0], [0.0, 0.0, 4.0], [0.0, 0.0, 0.0], 0.0075]),
        "nothing changed"
    );

    // Taken sets, one per family.
    let r = params(
        domain,
        "/otm_sim",
        serde_json::json!([[
            "set",
            [
                ["kappa", 0.02],
                ["advection.angular_velocity", [0.0, 0.0, 40.0]],
                ["frame_id", "lab"],
                ["publish.max_points", 50]
            ]
        ]]),
    );
    for i in 0..4 {
        assert_eq!(r[0][i]["successful"], true, "{r:?}");
    }
    // The status after the set: a message sent before it may still be in flight, the last of
    // three is after it.
    let s = status(domain, "/otm_sim/status", 3);
    assert_eq!(f(&s[2]["kappa"]), 0.02, "{s:?}");
    let clouds = peer(
        domain,
        &["cloud", "--count", "4", "--timeout", "30"],
        Duration::from_secs(45),
    );
    let (a, b) = (&clouds[2], &clouds[3]);
    for c in [a, b] {
        assert_eq!(c["frame_id"], "lab");
        let w = c["width"].as_u64().unwrap();
        assert!(w > 0 && w <= 50, "width {w}");
    }
    // A rigid rotation about the origin turns the centroid at omega exactly (the solver's
    // rigid map is closed-form); diffusion moves it by ~1e-5 of the turn in a tick at this
    // kappa, and the stamps are at 1 ns: 2 % covers both with room. The scene's omega is 4.
    let dt = f(&b["stamp"]) - f(&a["stamp"]);
    assert!(dt > 0.0, "stamps {} {}", a["stamp"], b["stamp"]);
    let omega = (centroid_angle(b) - centroid_angle(a)) / dt;
    assert!(
        (omega - 40.0).abs() < 0.02 * 40.0,
        "centroid turns at {omega} rad/s"
    );
}

/// What the in-process subscribers of [`node_parameters_are_in_force_at_the_next_tick`] saw.
#[derive(Clone)]
enum Seen {
    Status(Box<otm_sim::msgs::SolverStatus>),
    Cloud(otm_sim::msgs::PointCloud2),
    Nodes(otm_sim::msgs::PointCloud2),
    Diagnostics,
}

/// Subscribers to `~/status`, `~/material_points`, `~/nodes` and `/diagnostics` on their own
/// thread and DDS participant, logging every message with its arrival instant.
struct Wire {
    log: Arc<std::sync::Mutex<Vec<(Instant, Seen)>>>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl Wire {
    fn start(domain: u16) -> Self {
        use otm_sim::msgs::{DiagnosticArray, PointCloud2, SolverStatus};
        use ros2_client::{Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions};
        let log = Arc::new(std::sync::Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (l, s) = (log.clone(), stop.clone());
        let handle = std::thread::spawn(move || {
            let ctx = Context::with_options(ContextOptions::new().domain_id(domain)).unwrap();
            let mut n = ctx
                .new_node(
                    NodeName::new("/", "in_force_wire").unwrap(),
                    NodeOptions::new(),
                )
                .unwrap();
            let qos = ros2_client::QosProfile::publisher_default()
                .reliability(ros2_client::qos::Reliability::Reliable {
                    when_full: ros2_client::qos::WhenFull::Wait(Duration::from_millis(100)),
                })
                .history(ros2_client::qos::History::KeepLast { depth: 10 });
            let topic = |ns: &str, base: &str, pkg: &str, ty: &str| {
                n.create_topic(
                    &Name::new(ns, base).unwrap(),
                    MessageTypeName::new(pkg, ty),
                    &qos,
                )
                .unwrap()
            };
            let t_status = topic("/otm_sim", "status", "otm_msgs", "SolverStatus");
            let t_cloud = topic("/otm_sim", "material_points", "sensor_msgs", "PointCloud2");
            let t_nodes = topic("/otm_sim", "nodes", "sensor_msgs", "PointCloud2");
            let t_diag = topic("/", "diagnostics", "diagnostic_msgs", "DiagnosticArray");
            let status = n
                .create_subscription::<SolverStatus>(&t_status, None)
                .unwrap();
            let cloud = n
                .create_subscription::<PointCloud2>(&t_cloud, None)
                .unwrap();
            let nodes = n
                .create_subscription::<PointCloud2>(&t_nodes, None)
                .unwrap();
            let diag = n
                .create_subscription::<DiagnosticArray>(&t_diag, None)
                .unwrap();
            while !s.load(Ordering::SeqCst) {
                let mut seen = Vec::new();
                while let Ok(Some((m, _))) = status.take() {
                    seen.push(Seen::Status(Box::new(m)));
                }
                while let Ok(Some((m, _))) = cloud.take() {
                    seen.push(Seen::Cloud(m));
                }
                while let Ok(Some((m, _))) = nodes.take() {
                    seen.push(Seen::Nodes(m));
                }
                while let Ok(Some(_)) = diag.take() {
                    seen.push(Seen::Diagnostics);
                }
                if seen.is_empty() {
                    // Nothing arrived: poll again (the arrival instants are within 1 ms).
                    std::thread::sleep(Duration::from_millis(1));
                } else {
                    let now = Instant::now();
                    l.lock().unwrap().extend(seen.into_iter().map(|m| (now, m)));
                }
            }
        });
        Self {
            log,
            stop,
            handle: Some(handle),
        }
    }

    fn seen(&self) -> Vec<(Instant, Seen)> {
        self.log.lock().unwrap().clone()
    }

    /// `~/status` messages that arrived after `t`, with their arrival instants.
    fn statuses_after(&self, t: Instant) -> Vec<(Instant, otm_sim::msgs::SolverStatus)> {
        self.seen()
            .into_iter()
            .filter_map(|(at, m)| match m {
                Seen::Status(s) if at > t => Some((at, *s)),
                _ => None,
            })
            .collect()
    }

    /// Stamps \[s\] of the clouds (`nodes`: of ~/nodes) that arrived after `t`.
    fn clouds_after(&self, t: Instant, nodes: bool) -> Vec<(f64, u32)> {
        self.seen()
            .into_iter()
            .filter_map(|(at, m)| match m {
                Seen::Cloud(c) if !nodes && at > t => Some((c.header.stamp.as_seconds(), c.width)),
                Seen::Nodes(c) if nodes && at > t => Some((c.header.stamp.as_seconds(), c.width)),
                _ => None,
            })
            .collect()
    }

    /// The material-point clouds that arrived after `t`.
    fn point_clouds_after(&self, t: Instant) -> Vec<otm_sim::msgs::PointCloud2> {
        self.seen()
            .into_iter()
            .filter_map(|(at, m)| match m {
                Seen::Cloud(c) if at > t => Some(c),
                _ => None,
            })
            .collect()
    }

    /// Arrival instants of `/diagnostics` messages after `t`.
    fn diagnostics_after(&self, t: Instant) -> Vec<Instant> {
        self.seen()
            .into_iter()
            .filter_map(|(at, m)| matches!(m, Seen::Diagnostics).then_some(at))
            .filter(|at| *at > t)
            .collect()
    }
}

impl Drop for Wire {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// Polls `cond` until it holds; fails naming `what` after `limit`.
fn wait_for(what: &str, limit: Duration, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + limit;
    while !cond() {
        assert!(Instant::now() < deadline, "{what}: not within {limit:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The node's own parameter families (the physics ones are in
/// `a_set_is_answered_with_the_solvers_verdict_and_then_in_force`): a set answered successful
/// is in force at the next tick, seen on the wire. The test double advances exactly
/// `real_time_factor / rate_hz` of simulated time per tick, one step each, so the stamps count
/// ticks exactly:
/// - `rate_hz` 20 -> 50: the simulated time per tick on `~/status` goes from 0.05 s to 0.02 s
///   at one tick, within three messages of the answer, and the messages come faster;
/// - `publish.every_n_ticks` 1 -> 3: the clouds' stamps go from one tick apart to three;
/// - `publish.nodes` false -> true -> false: `~/nodes` appears (8 points, one per node) and
///   then stops while `~/material_points` goes on;
/// - `publish.density_smoothed` false -> true -> false: `~/material_points` gains the field
///   `density_smoothed` after `mass` (the estimator's values) and then loses it;
/// - `diagnostic_updater.period` 0.2 -> 30 -> 0.2 s: no `/diagnostics` for seconds, then one at
///   once (main counted a new period only from the message after next: the 0.2 s set waited
///   for the 30 s one to run out).
#[test]
fn node_parameters_are_in_force_at_the_next_tick() {
    use ros2_client::parameters::{Parameter, ParameterValue};
    use ros2_client::rcl_interfaces::{SetParametersRequest, SetParametersResponse};
    use ros2_client::{
        Context, ContextOptions, Name, NodeName, NodeOptions, ServiceMapping, ServiceTypeName,
    };
    let (domain, _node) = circle(20.0).start_isolated();
    let wire = Wire::start(domain);
    let ctx = Context::with_options(ContextOptions::new().domain_id(domain)).unwrap();
    let mut client_node = ctx
        .new_node(
            NodeName::new("/", "in_force_client").unwrap(),
            NodeOptions::new(),
        )
        .unwrap();
    let qos = ros2_client::QosProfile::publisher_default()
        .history(ros2_client::qos::History::KeepLast { depth: 10 });
    let client = client_node
        .create_client::<SetParametersRequest, SetParametersResponse>(
            ServiceMapping::Enhanced,
            &Name::new("/otm_sim", "set_parameters").unwrap(),
            &ServiceTypeName::new("rcl_interfaces", "SetParameters"),
            qos.clone(),
            qos,
        )
        .unwrap();
    // Sets one parameter, resending until answered (requests sent before discovery are lost;
    // a set is idempotent); returns the instant of the answer.
    let set = |name: &str, value: ParameterValue| -> Instant {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            assert!(Instant::now() < deadline, "no answer to setting {name}");
            let id = client
                .send_request(SetParametersRequest {
                    parameter: vec![
                        Parameter {
                            name: name.into(),
                            value: value.clone(),
                        }
                        .into(),
                    ],
                })
                .unwrap();
            let wait = Instant::now() + Duration::from_secs(1);
            while Instant::now() < wait {
                if let Ok(Some((rid, resp))) = client.receive_response()
                    && rid == id
                {
                    let r = &resp.results[0];
                    assert!(r.successful, "setting {name}: {}", r.reason);
                    return Instant::now();
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    };
    let start = Instant::now();
    wait_for("~/status", Duration::from_secs(30), || {
        wire.statuses_after(start).len() >= 5
    });

    // rate_hz: simulated time per tick (consecutive statuses, per step) 1/20 -> 1/50 s.
    let answered = set("rate_hz", ParameterValue::Double(50.0));
    wait_for(
        "statuses after the rate change",
        Duration::from_secs(20),
        || wire.statuses_after(answered).len() >= 30,
    );
    let all = wire.statuses_after(start);
    let per_tick: Vec<(Instant, f64)> = all
        .windows(2)
        .filter(|w| w[1].1.step > w[0].1.step)
        .map(|w| {
            let (a, b) = (&w[0].1, &w[1].1);
            (w[1].0, (b.sim_time - a.sim_time) / (b.step - a.step) as f64)
        })
        .collect();
    let switch = per_tick
        .iter()
        .position(|(_, dt)| (dt - 0.02).abs() < 1e-9)
        .expect("no tick of 1/50 s");
    for (i, (_, dt)) in per_tick.iter().enumerate() {
        let want = if i < switch { 0.05 } else { 0.02 };
        assert!(
            (dt - want).abs() < 1e-9,
            "tick {i}: {dt} s, expected {want}"
        );
    }
    let after = all.iter().filter(|(at, _)| *at > answered).count();
    let at_switch = per_tick[switch].0;
    let late = all
        .iter()
        .filter(|(at, _)| *at > answered && *at < at_switch)
        .count();
    assert!(
        late < 3,
        "{late} statuses of the old rate after the answer ({after} after)"
    );
    // The wall-clock rate: the last 20 statuses come at more than the old 20 Hz (loosely: DDS
    // delivery on 2 shared cores).
    let last = &all[all.len() - 20..];
    let rate = 19.0 / last[19].0.duration_since(last[0].0).as_secs_f64();
    assert!(rate > 30.0, "~/status at {rate:.1} Hz after rate_hz := 50");

    // publish.every_n_ticks: clouds one tick (0.02 s) apart, then three.
    let answered = set("publish.every_n_ticks", ParameterValue::Integer(3));
    wait_for(
        "clouds after every_n_ticks",
        Duration::from_secs(20),
        || wire.clouds_after(answered, false).len() >= 8,
    );
    let clouds = wire.clouds_after(answered, false);
    let gaps: Vec<f64> = clouds
        .windows(2)
        .map(|w| (w[1].0 - w[0].0) / 0.02)
        .collect();
    // The first clouds after the answer may be of ticks before it (in flight, or queued in
    // the node); from the first gap of 3 ticks on, every gap is 3 ticks (a multiple of 3 should
    // the node drop a tick's output when behind).
    let first3 = gaps
        .iter()
        .position(|g| (g - 3.0).abs() < 1e-6)
        .unwrap_or_else(|| panic!("no gap of 3 ticks: {gaps:?}"));
    assert!(first3 <= 3, "old gaps after the answer: {gaps:?}");
    for (i, g) in gaps.iter().enumerate().skip(first3) {
        let k = g.round();
        assert!(
            (g - k).abs() < 1e-6 && k >= 3.0 && k % 3.0 == 0.0,
            "cloud gap {i}: {g} ticks ({gaps:?})"
        );
    }
    // Before the set, a cloud per tick (0.05 s at 20 Hz; a gap of more should the cloud writer
    // skip one waiting for an acknowledgement).
    let before = wire.clouds_after(start, false);
    let early: Vec<f64> = before
        .windows(2)
        .take(5)
        .map(|w| (w[1].0 - w[0].0) / 0.05)
        .collect();
    assert!(
        early.iter().any(|g| (g - 1.0).abs() < 1e-6),
        "at the start a cloud per tick: {early:?}"
    );

    // publish.nodes: absent, then present (8 nodes), then absent again.
    assert!(
        wire.clouds_after(start, true).is_empty(),
        "~/nodes before it was asked for"
    );
    let answered = set("publish.nodes", ParameterValue::Boolean(true));
    wait_for(
        "~/nodes after publish.nodes := true",
        Duration::from_secs(20),
        || wire.clouds_after(answered, true).len() >= 3,
    );
    assert!(
        wire.clouds_after(answered, true)
            .iter()
            .all(|(_, w)| *w == 8)
    );
    let answered = set("publish.nodes", ParameterValue::Boolean(false));
    wait_for(
        "statuses after publish.nodes := false",
        Duration::from_secs(20),
        || wire.statuses_after(answered).len() >= 15,
    );
    // The third status after the answer is of a tick after it; no ~/nodes from then on, while
    // the material points go on.
    let from = wire.statuses_after(answered)[2].1.header.stamp.as_seconds();
    let nodes_late: Vec<f64> = wire
        .clouds_after(answered, true)
        .into_iter()
        .map(|(t, _)| t)
        .filter(|t| *t >= from)
        .collect();
    assert!(
        nodes_late.is_empty(),
        "~/nodes at {nodes_late:?} after {from}"
    );
    assert!(
        wire.clouds_after(answered, false)
            .iter()
            .any(|(t, _)| *t >= from)
    );

    // publish.density_smoothed: the clouds gain the seventh field after mass, with the
    // estimator's values on the cloud's own columns (f32 positions: to 1e-4), then lose it.
    let names = |c: &otm_sim::msgs::PointCloud2| {
        c.fields.iter().map(|f| f.name.clone()).collect::<Vec<_>>()
    };
    assert!(
        wire.point_clouds_after(start)
            .iter()
            .all(|c| c.fields.len() == 6),
        "density_smoothed before it was asked for"
    );
    let answered = set("publish.density_smoothed", ParameterValue::Boolean(true));
    wait_for(
        "clouds with density_smoothed",
        Duration::from_secs(20),
        || {
            wire.point_clouds_after(answered)
                .iter()
                .filter(|c| c.fields.len() == 7)
                .count()
                >= 3
        },
    );
    let with: Vec<_> = wire
        .point_clouds_after(answered)
        .into_iter()
        .filter(|c| c.fields.len() == 7)
        .collect();
    for c in &with {
        assert_eq!(
            names(c),
            [
                "x",
                "y",
                "z",
                "density",
                "volume",
                "mass",
                "density_smoothed"
            ]
        );
        assert_eq!((c.fields[6].offset, c.point_step), (24, 28));
        let col = |k: usize| -> Vec<f64> {
            c.data
                .chunks_exact(28)
                .map(|r| f64::from(f32::from_le_bytes(r[4 * k..4 * k + 4].try_into().unwrap())))
                .collect()
        };
        let pts: Vec<[f64; 3]> = (0..c.width as usize)
            .map(|i| [col(0)[i], col(1)[i], col(2)[i]])
            .collect();
        let expected = otm_sim::solver::smoothing::smoothed_density_all(&pts, &col(5), &col(4), 40);
        for (g, e) in col(6).iter().zip(&expected) {
            assert!((g - e).abs() <= 1e-4 * e.abs().max(1.0), "{g} vs {e}");
        }
    }
    let answered = set("publish.density_smoothed", ParameterValue::Boolean(false));
    wait_for(
        "statuses after publish.density_smoothed := false",
        Duration::from_secs(20),
        || wire.statuses_after(answered).len() >= 15,
    );
    let from = wire.statuses_after(answered)[2].1.header.stamp.as_seconds();
    let late: Vec<_> = wire
        .point_clouds_after(answered)
        .into_iter()
        .filter(|c| c.header.stamp.as_seconds() >= from)
        .collect();
    assert!(!late.is_empty(), "clouds go on");
    assert!(
        late.iter().all(|c| c.fields.len() == 6),
        "density_smoothed after it was turned off"
    );

    // diagnostic_updater.period: 0.2 s (the harness's), 30 s, back to 0.2 s.
    let d = wire.diagnostics_after(start);
    assert!(d.len() >= 3, "{} /diagnostics", d.len());
    let answered = set("diagnostic_updater.period", ParameterValue::Double(30.0));
    let quiet_from = answered + Duration::from_secs(1);
    let quiet_to = answered + Duration::from_secs(4);
    wait_for(
        "the end of the quiet window",
        Duration::from_secs(10),
        || Instant::now() > quiet_to,
    );
    let in_window = wire
        .diagnostics_after(quiet_from)
        .into_iter()
        .filter(|t| *t < quiet_to)
        .count();
    assert_eq!(in_window, 0, "/diagnostics within 3 s at a period of 30 s");
    let answered = set("diagnostic_updater.period", ParameterValue::Double(0.2));
    wait_for(
        "/diagnostics after period := 0.2",
        Duration::from_secs(10),
        || wire.diagnostics_after(answered).len() >= 3,
    );
    let d = wire.diagnostics_after(answered);
    let first = d[0].duration_since(answered);
    assert!(
        first < Duration::from_millis(1500),
        "first /diagnostics {first:?} after the set"
    );
}
