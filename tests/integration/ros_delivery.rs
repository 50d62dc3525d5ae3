//! Delivery of big point clouds to Cyclone DDS subscribers (tests/python/cloud_peer.py), and
//! subscribers that vanish or are too slow. Every test opens DDS: each first calls
//! `require_isolated_netns()` and uses its own ROS domain (`support::domain`).
//!
//! The node runs in-process driving a test double whose cloud has a known value pattern
//! (`Grid`: point i at x = i % 1000, y = i / 1000, z = 0.5, density 1 + i % 7, volume 0.25,
//! mass density / 4, all exact in FLOAT32), so a received cloud is checked value by value.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use otm_sim::ros::tick_loop::{Physics, SimError, Simulation, Snapshot, StepReport};
use serde_json::Value;

use crate::support::{self, Guarded, require_isolated_netns};

/// `n` points in the `Grid` pattern; time advances as asked.
struct Grid {
    n: usize,
    t: f64,
    steps: u64,
}

impl Simulation for Grid {
    fn advance(&mut self, duration: f64) -> Result<u32, SimError> {
        self.t += duration;
        self.steps += 1;
        Ok(1)
    }
    fn summary(&self) -> StepReport {
        support::step_report(self.t, self.steps, 0.0, self.n, 3)
    }
    fn snapshot(&self) -> Snapshot {
        let points: Vec<[f64; 3]> = (0..self.n)
            .map(|i| [(i % 1000) as f64, (i / 1000) as f64, 0.5])
            .collect();
        let densities: Vec<f64> = (0..self.n).map(|i| 1.0 + (i % 7) as f64).collect();
        Snapshot {
            time: self.t,
            masses: densities.iter().map(|d| d * 0.25).collect(),
            volumes: vec![0.25; self.n],
            densities,
            nodes: vec![],
            points,
        }
    }
    fn apply(&mut self, _: &Physics) -> Result<(), SimError> {
        Ok(())
    }
    fn reset(&mut self) {
        self.t = 0.0;
        self.steps = 0;
    }
}

/// The node driving `points` points of [`Grid`] at `rate_hz`, its diagnostics every 0.2 s.
fn grid(points: usize, rate_hz: f64) -> support::NodeBuilder {
    support::node(Grid {
        n: points,
        t: 0.0,
        steps: 0,
    })
    .p(&format!("rate_hz:={rate_hz:?}"))
    .p("diagnostic_updater.period:=0.2")
}

fn peer_cmd(domain: u16, args: &[&str]) -> Command {
    support::peer_command("cloud_peer.py", domain, args)
}

/// Runs cloud_peer.py to completion (bounded) and parses its JSON; panics on failure.
fn peer(domain: u16, args: &[&str], limit: Duration) -> Value {
    support::peer("cloud_peer.py", domain, args, limit)
}

/// A subscriber running in the background; `wait_for(line)` blocks (bounded) until it printed
/// that line on stderr ("ready": matched, "first": first cloud in).
struct Background {
    child: Guarded,
    lines: mpsc::Receiver<String>,
}

impl Background {
    fn spawn(domain: u16, args: &[&str]) -> Self {
        let mut cmd = peer_cmd(domain, args);
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
        let mut child = cmd.spawn().expect("spawn cloud_peer.py");
        let stderr = child.stderr.take().expect("piped stderr");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            child: Guarded(child),
            lines,
        }
    }

    fn wait_for(&self, want: &str, limit: Duration) {
        let deadline = Instant::now() + limit;
        let mut seen = Vec::new();
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(l) if l.trim() == want => return,
                Ok(l) => seen.push(l),
                Err(_) => break,
            }
        }
        panic!("subscriber did not print {want:?} within {limit:?}; stderr: {seen:?}");
    }
}

/// The span of `/clock` samples `[[wall_monotonic, sim_time], ...]`: (wall seconds, sim seconds
/// advanced, samples per wall second, largest wall gap between samples).
fn clock_span(clock: &Value) -> (f64, f64, f64, f64) {
    let s: Vec<(f64, f64)> = clock["samples"]
        .as_array()
        .expect("samples")
        .iter()
        .map(|p| (p[0].as_f64().unwrap(), p[1].as_f64().unwrap()))
        .collect();
    assert!(s.len() >= 2, "{clock}");
    let wall = s[s.len() - 1].0 - s[0].0;
    let sim = s[s.len() - 1].1 - s[0].1;
    let gap = s.windows(2).map(|w| w[1].0 - w[0].0).fold(0.0, f64::max);
    (wall, sim, (s.len() - 1) as f64 / wall, gap)
}

/// /clock keeps coming at the tick rate and simulated time keeps advancing in real time
/// (real_time_factor 1) while `domain`'s subscriber misbehaves.
fn assert_the_solver_keeps_ticking(domain: u16, rate_hz: f64) {
    let clock = peer(
        domain,
        &["clock", "--duration", "3", "--timeout", "20"],
        Duration::from_secs(30),
    );
    let (wall, sim, rate, gap) = clock_span(&clock);
    // Two cores shared with other work: allow 1/3 below the rate and a 0.5 s hiccup, far from
    // what a blocked node shows (no /clock at all for the acknowledgement bound of >= 1 s, or
    // the 50 ms of a blocking write in every tick, which halves a 30 Hz rate).
    assert!(
        rate > 0.66 * rate_hz,
        "/clock at {rate:.1} Hz of {rate_hz} over {wall:.2} s"
    );
    assert!(gap < 0.5, "/clock paused for {gap:.3} s");
    // Simulated time advances with wall time (real-time factor 1), within the same slack.
    assert!(
        sim > 0.66 * wall,
        "sim time advanced {sim:.3} s in {wall:.3} s of wall time"
    );
}

/// A reliable subscriber with a 64 kB receive buffer cannot take a 7.2 MB cloud: the node says
/// so on /diagnostics (the publisher status goes WARN naming the unacknowledged clouds).
/// The first "otm_sim: publisher" WARN (level 1) that says clouds are not acknowledged by the
/// one reliable subscriber, as read by a Cyclone /diagnostics reader (`timeout` s at most).
fn unacknowledged_warning(domain: u16, timeout: u64) -> Value {
    publisher_status(
        domain,
        1,
        "not acknowledged by 1 reliable subscriber",
        timeout,
    )
}

/// The first "otm_sim: publisher" status at `level` whose message contains `contains`, as read
/// by a Cyclone /diagnostics reader (`timeout` s at most).
fn publisher_status(domain: u16, level: u8, contains: &str, timeout: u64) -> Value {
    let (level, t) = (level.to_string(), timeout.to_string());
    peer(
        domain,
        &[
            "diag",
            "--name",
            "otm_sim: publisher",
            "--level",
            &level,
            "--contains",
            contains,
            "--timeout",
            &t,
        ],
        Duration::from_secs(timeout + 10),
    )
}

/// `cloud_peer.py sub ARGS` (`args` split at spaces) in the background, once it printed `wait`
/// on stderr (within `limit_s` seconds).
fn subscriber(domain: u16, args: &str, wait: &str, limit_s: u64) -> Background {
    let all: Vec<&str> = std::iter::once("sub").chain(args.split(' ')).collect();
    let sub = Background::spawn(domain, &all);
    sub.wait_for(wait, Duration::from_secs(limit_s));
    sub
}

#[test]
fn a_reliable_subscriber_with_a_tiny_buffer_makes_the_publisher_warn() {
    let (domain, _node) = grid(300_000, 5.0).start_isolated();
    let _sub = subscriber(
        domain,
        "--rcvbuf 64kB --duration 40 --timeout 50",
        "ready",
        20,
    );
    let d = unacknowledged_warning(domain, 30);
    let msg = d["message"].as_str().unwrap();
    assert!(msg.starts_with("material_points: "), "{d}");
    assert!(msg.contains(" of the last "), "{d}");
    assert_eq!(d["values"]["reliable subscribers"], "1", "{d}");
    assert_eq!(d["values"]["last cloud points"], "300000", "{d}");
}

/// With the receive buffer the README advises (Cyclone `SocketReceiveBufferSize` 4 MB), a
/// 4.8 MB cloud (2e5 points) arrives complete, every value as sent, and the publisher status
/// is OK with the subscriber acknowledging.
#[test]
fn a_tuned_subscriber_gets_big_clouds_complete_and_the_status_is_ok() {
    let points = 200_000;
    let (domain, _node) = grid(points, 5.0).start_isolated();
    let sub = subscriber(
        domain,
        "--rcvbuf 4MB --check grid --duration 6 --timeout 40",
        "first",
        30,
    );
    let d = publisher_status(domain, 0, "acknowledged by 1 reliable subscriber", 20);
    assert_eq!(d["values"]["last cloud points"], points.to_string(), "{d}");
    let Background { child, .. } = sub;
    let mut child = child;
    let out = {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if child.0.try_wait().expect("try_wait").is_some() {
                break;
            }
            assert!(Instant::now() < deadline, "subscriber did not finish");
            std::thread::sleep(Duration::from_millis(50));
        }
        let mut s = String::new();
        use std::io::Read;
        child
            .0
            .stdout
            .take()
            .unwrap()
            .read_to_string(&mut s)
            .unwrap();
        s
    };
    let v: Value = serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out}"));
    let clouds = v["clouds"].as_array().expect("clouds");
    // 6 s at 5 Hz: 30 offered; at least 10 complete ones (a third, for a loaded machine).
    assert!(clouds.len() >= 10, "{} clouds in 6 s", clouds.len());
    for c in clouds {
        assert_eq!(c["width"], points, "{c}");
        assert_eq!(c["data_len"], 24 * points, "{c}");
        assert_eq!(c["mismatches"], 0, "{c}");
    }
}

/// A reliable subscriber SIGKILLed mid-stream (it stays matched until its lease expires) never
/// blocks the solver or the node: /clock keeps its rate, and the publisher says the clouds are
/// not acknowledged.
#[test]
fn a_subscriber_killed_mid_stream_never_blocks_the_solver() {
    let rate = 30.0;
    let (domain, _node) = grid(100_000, rate).start_isolated();
    let mut sub = subscriber(domain, "--duration 60 --timeout 60", "first", 30);
    // SIGKILL by its PID (std's Child::kill): no goodbye on the wire.
    sub.child.0.kill().expect("kill the subscriber");
    let _ = sub.child.0.wait();
    // While the dead reader is still matched (until its lease expires): the publisher warns,
    // and meanwhile /clock keeps its rate.
    let warn = warn_seen_meanwhile(domain);
    assert_the_solver_keeps_ticking(domain, rate);
    warn.join().expect("diag thread");
}

/// Waits (in a thread, bounded) for the publisher status to go WARN with "not acknowledged by 1
/// reliable subscriber" (clouds unacknowledged within their bound, or not written because the
/// earlier ones are still unacknowledged).
fn warn_seen_meanwhile(domain: u16) -> JoinHandle<()> {
    std::thread::spawn(move || {
        unacknowledged_warning(domain, 20);
    })
}

/// A reliable KEEP_ALL subscriber with room for 2 samples that never takes stops acknowledging:
/// the node keeps ticking and publishing at its rate, and says the subscriber is behind.
#[test]
fn a_subscriber_that_never_takes_never_blocks_the_solver() {
    let rate = 30.0;
    let (domain, _node) = grid(100_000, rate).start_isolated();
    let _sub = subscriber(
        domain,
        "--keep-all --max-samples 2 --never-take --duration 40 --timeout 50",
        "ready",
        30,
    );
    let warn = warn_seen_meanwhile(domain);
    assert_the_solver_keeps_ticking(domain, rate);
    warn.join().expect("diag thread");
}

/// Runs `ros_peer.py params` (the rmw_cyclonedds request/reply layout) and returns its results.
fn param_ops(domain: u16, ops: Value) -> Vec<Value> {
    let mut cmd = Command::new(support::python());
    cmd.arg(support::root().join("tests/python/ros_peer.py"))
        .args([
            "params",
            "--node",
            "/otm_sim",
            "--ops",
            &ops.to_string(),
            "--timeout",
            "40",
        ])
        .env("ROS_DOMAIN_ID", domain.to_string());
    let out = support::run_bounded(&mut cmd, Duration::from_secs(60));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "ros_peer.py params failed\nstdout:\n{stdout}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value =
        serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("bad JSON ({e}): {stdout}"));
    v.as_array().expect("a list of results").clone()
}

/// Waits (bounded) for a background subscriber to exit and parses its JSON.
fn finished(sub: Background, limit: Duration) -> Value {
    let Background { mut child, .. } = sub;
    let deadline = Instant::now() + limit;
    while child.0.try_wait().expect("try_wait").is_none() {
        assert!(Instant::now() < deadline, "subscriber did not finish");
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut s = String::new();
    use std::io::Read;
    child
        .0
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut s)
        .unwrap();
    serde_json::from_str(s.trim()).unwrap_or_else(|e| panic!("{e}: {s}"))
}

/// `-p publish.max_points:=20000` with 3e5 MPs: a stock Cyclone subscriber (default socket
/// receive buffer, which cannot take the 7.2 MB full cloud) gets 20000-point clouds whose rows
/// are exactly MPs 0, 15, 30, ... of the full state (k = ceil(300000 / 20000) = 15; checked
/// value by value against the test double's grid), and /diagnostics says the cloud is a subset.
#[test]
fn max_points_on_the_command_line_publishes_every_kth_mp() {
    require_isolated_netns();
    let domain = support::domain();
    let (points, max) = (300_000, 20_000);
    let _node = grid(points, 5.0)
        .p("publish.max_points:=20000")
        .start(domain);
    let sub = subscriber(
        domain,
        "--check grid --grid-total 300000 --count 10 --timeout 60",
        "first",
        30,
    );
    let d = publisher_status(domain, 0, "acknowledged by 1 reliable subscriber", 20);
    let v = &d["values"];
    assert_eq!(v["points published"], max.to_string(), "{d}");
    assert_eq!(v["points in the simulation"], points.to_string(), "{d}");
    assert_eq!(v["decimation stride"], "15", "{d}");
    assert_eq!(v["max points"], "20000", "{d}");
    let msg = d["message"].as_str().unwrap();
    assert!(
        msg.contains("every 15-th material point (20000 of 300000, publish.max_points 20000)"),
        "{d}"
    );
    let out = finished(sub, Duration::from_secs(40));
    let clouds = out["clouds"].as_array().expect("clouds");
    assert!(clouds.len() >= 10, "{out}");
    for c in clouds {
        assert_eq!(c["width"], max, "{c}");
        assert_eq!(c["data_len"], 24 * max, "{c}");
        assert_eq!(c["mismatches"], 0, "{c}");
    }
}

/// A reliable subscriber with a 64 kB receive buffer cannot take 3e5-point clouds (7.2 MB): the
/// publisher WARNs naming both remedies. Invalid values of publish.max_points (-1, a double, a
/// string) are rejected over the parameter service naming the limit and change nothing; setting
/// it to 2000 at run time makes the later clouds 2000 points wide (every 150th MP, values
/// checked), the subscriber acknowledges them and the status returns to OK.
///
/// Run alone: once in four runs of the whole suite in parallel on 2 cores (23 Dec 2026) the
/// writer, reset after 1 s of failing writes to the stalled subscriber, was not matched to it
/// again within the 30 s bound (`reliable subscribers` 0, `writer resets` 1); alone it passes
/// in 11-13 s.
#[test]
#[ignore = "DDS timing under load: run alone (tests/run_all.sh runs ignored tests one at a time)"]
fn lowering_max_points_at_run_time_gets_a_tiny_buffer_subscriber_its_clouds() {
    let (domain, _node) = grid(300_000, 5.0).start_isolated();
    let sub = subscriber(
        domain,
        "--rcvbuf 64kB --check grid --grid-total 300000 --count 40 --count-width 2000 --timeout 120",
        "ready",
        20,
    );
    let warn = unacknowledged_warning(domain, 30);
    let msg = warn["message"].as_str().unwrap();
    for fix in [
        "raise the subscriber's socket receive buffer",
        "SocketReceiveBufferSize",
        "net.core.rmem_max",
        "publish.max_points",
    ] {
        assert!(msg.contains(fix), "{fix}: {warn}");
    }
    assert_eq!(warn["values"]["decimation stride"], "1", "{warn}");
    assert_eq!(warn["values"]["points published"], "300000", "{warn}");

    let r = param_ops(
        domain,
        serde_json::json!([
            ["set", [["publish.max_points", -1]]],
            ["set", [["publish.max_points", 2000.0]]],
            ["set", [["publish.max_points", "many"]]],
            ["get", ["publish.max_points"]],
            ["describe", ["publish.max_points"]],
            ["set", [["publish.max_points", 2000]]],
        ]),
    );
    let reason = |i: usize| {
        assert_eq!(r[i][0]["successful"], false, "{}", r[i]);
        r[i][0]["reason"].as_str().unwrap().to_owned()
    };
    assert!(reason(0).contains("[0, 1000000000]"), "{}", reason(0));
    assert!(
        reason(1).contains("{integer}") && reason(1).contains("{double}"),
        "{}",
        reason(1)
    );
    assert!(
        reason(2).contains("{integer}") && reason(2).contains("{string}"),
        "{}",
        reason(2)
    );
    assert_eq!(
        r[3],
        serde_json::json!([0]),
        "rejected sets changed the value"
    );
    let desc = &r[4][0];
    assert_eq!(desc["type"], 2, "{desc}");
    assert_eq!(
        desc["integer_range"],
        serde_json::json!([[0, 1_000_000_000, 0]]),
        "{desc}"
    );
    assert!(
        desc["description"].as_str().unwrap().contains("[points]"),
        "{desc}"
    );
    assert_eq!(r[5][0]["successful"], true, "{}", r[5]);

    // The status turns OK once the last 10 clouds are acknowledged (2 s at 5 Hz).
    let ok = peer(
        domain,
        &[
            "diag",
            "--name",
            "otm_sim: publisher",
            "--level",
            "0",
            "--contains",
            "acknowledged by 1 reliable subscriber",
            "--timeout",
            "30",
        ],
        Duration::from_secs(40),
    );
    assert_eq!(ok["values"]["points published"], "2000", "{ok}");
    assert_eq!(ok["values"]["decimation stride"], "150", "{ok}");

    let out = finished(sub, Duration::from_secs(60));
    let clouds = out["clouds"].as_array().expect("clouds");
    let small: Vec<&Value> = clouds.iter().filter(|c| c["width"] == 2000).collect();
    assert!(small.len() >= 40, "{} small clouds", small.len());
    let first_small = clouds.iter().position(|c| c["width"] == 2000).unwrap();
    for (i, c) in clouds.iter().enumerate() {
        // Full clouds only before the change (a 7.2 MB one may get through by repairs), and
        // every cloud's rows as they should be.
        let want = if i < first_small { 300_000 } else { 2000 };
        assert_eq!(c["width"], want, "cloud {i}: {c}");
        assert_eq!(c["mismatches"], 0, "cloud {i}: {c}");
    }
}
