//! PointCloud2 delivery from the node to a Cyclone DDS subscriber, and the node's tick budget at
//! 1e5 material points and 30 Hz. Writes docs/ros_performance.md.
//!
//! ```text
//! cargo bench --bench ros                      # everything (about 5 minutes)
//! OTM_BENCH_SIZES=1e3,1e5 cargo bench --bench ros -- delivery   # a part, chosen sizes
//! ```
//!
//! It re-executes itself inside a loopback-only network namespace (`unshare -rn`, loopback up
//! with a multicast route), so no DDS packet leaves the machine. The Cyclone DDS peer is
//! `tests/python/cloud_peer.py` with the venv of `tests/run_all.sh` (`target/pyenv`).
//!
//! 1. Delivery: the node itself (`node::run`, in-process) drives a test double whose clouds are
//!    stamped with the wall clock (CLOCK_REALTIME) at snapshot time, at 30 Hz, through the same
//!    code path as the real node (snapshot -> PointCloud2 -> the `~/material_points` writer with
//!    its flow control). A Cyclone subscriber (reliable or best effort; Cyclone's default socket
//!    receive buffer or `SocketReceiveBufferSize` 4 MB) listens for 5 s after its first cloud.
//!    Delivered = clouds received / snapshots taken while it listened; latency = receive time -
//!    stamp; MB/s and rate over the listening window; `RcvbufErrors` from /proc/net/snmp of the
//!    namespace (datagrams the kernel dropped because a socket receive buffer was full).
//!
//!    Part `fastdds` (table 1c): the same with a Fast DDS subscriber (Jazzy rclpy on
//!    rmw_fastrtps_cpp, `tests/python/rclpy_peer.py sub`, the environment of
//!    `tests/ros2/setup.sh`), Fast DDS's default receive buffer or a 4 MB one through its XML
//!    profile.
//! 2. Tick budget: the `otm_sim` binary on benches/ros_1e5.yaml (1.0e5 MPs) at 30 Hz with
//!    recording on, a tuned reliable subscriber, and /diagnostics read for 15 s.

use std::os::unix::process::CommandExt as _;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use otm_sim::config::params_file::ParamValue;
use otm_sim::ros::node::{self, NodeSetup};
use otm_sim::ros::params::{ParamStore, otm_sim_specs};
use otm_sim::ros::tick_loop::{Physics, SimError, Simulation, Snapshot, StepReport};
use serde_json::Value;

// The tests' plumbing: the repository root, the venv Python, bounded child processes.
#[path = "../tests/integration/support.rs"]
mod support;
use support::{python, root};

fn isolated() -> bool {
    std::fs::read_to_string("/proc/self/net/dev").is_ok_and(|dev| {
        dev.lines()
            .skip(2)
            .filter_map(|l| l.split(':').next().map(|n| n.trim().to_owned()))
            .all(|n| n.is_empty() || n == "lo")
    })
}

/// Re-executes this binary inside `unshare -rn` with loopback up and a multicast route.
fn enter_netns() {
    if isolated() {
        return;
    }
    assert!(
        std::env::var_os("OTM_BENCH_IN_NETNS").is_none(),
        "still not in a loopback-only namespace after unshare"
    );
    let exe = std::env::current_exe().expect("current_exe");
    let err = Command::new("unshare")
        .args([
            "-rn",
            "bash",
            "-c",
            "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && exec \"$@\"",
            "bench",
        ])
        .arg(exe)
        .args(std::env::args_os().skip(1))
        .env("OTM_BENCH_IN_NETNS", "1")
        .exec();
    panic!("exec unshare: {err}");
}

fn wall_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// `n` points: x = i % 65536, then 1, 2, 3, 4, 5 (the `index` check of cloud_peer.py); each
/// snapshot is stamped with the wall clock and its stamp recorded.
struct WallGrid {
    n: usize,
    t: f64,
    stamps: Arc<Mutex<Vec<f64>>>,
}

impl Simulation for WallGrid {
    fn advance(&mut self, duration: f64) -> Result<u32, SimError> {
        self.t += duration;
        Ok(1)
    }
    fn summary(&self) -> StepReport {
        StepReport {
            time: self.t,
            point_count: self.n,
            dimension: 3,
            ..StepReport::default()
        }
    }
    fn snapshot(&self) -> Snapshot {
        let now = wall_now();
        if let Ok(mut s) = self.stamps.lock() {
            s.push(now);
        }
        let n = self.n;
        Snapshot {
            time: now,
            points: (0..n).map(|i| [(i % 65536) as f64, 1.0, 2.0]).collect(),
            densities: vec![3.0; n],
            volumes: vec![4.0; n],
            masses: vec![5.0; n],
            nodes: vec![],
        }
    }
    fn apply(&mut self, _: &Physics) -> Result<(), SimError> {
        Ok(())
    }
    fn reset(&mut self) {}
}

fn peer(domain: u16, args: &[&str], limit: Duration) -> Value {
    let (out, _) = support::run_within(
        Command::new(python())
            .arg(root().join("tests/python/cloud_peer.py"))
            .args(args)
            .env("ROS_DOMAIN_ID", domain.to_string()),
        limit,
    );
    let s = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(s.trim()).unwrap_or_else(|_| {
        serde_json::json!({"error": format!("no JSON: {s} {}", String::from_utf8_lossy(&out.stderr))})
    })
}

/// The Fast DDS subscriber (`tests/python/rclpy_peer.py sub`: Jazzy rclpy on rmw_fastrtps_cpp,
/// the environment of `tests/ros2/setup.sh`), same arguments and JSON as `cloud_peer.py sub`.
fn fastdds_peer(domain: u16, args: &[&str], limit: Duration) -> Value {
    let script = root().join("tests/python/rclpy_peer.py");
    let mut all = vec![script.to_str().expect("UTF-8 path")];
    // cloud_peer.py's --check/--timeout spelling: rclpy_peer.py sub always checks the index.
    let mut it = args.iter().copied();
    while let Some(a) = it.next() {
        if a == "--check" {
            it.next();
        } else {
            all.push(a);
        }
    }
    let (out, _) = support::run_within(&mut support::rclpy_command(domain, &all), limit);
    let s = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(s.trim()).unwrap_or_else(|_| {
        serde_json::json!({"error": format!("no JSON: {s} {}", String::from_utf8_lossy(&out.stderr))})
    })
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * p).round() as usize]
}

struct Row {
    points: usize,
    rate: f64,
    plain: bool,
    reliable: bool,
    rcvbuf: &'static str,
    /// The subscriber is Fast DDS (rclpy), not Cyclone.
    fast_dds: bool,
    offered: usize,
    received: usize,
    complete: usize,
    median_ms: f64,
    p95_ms: f64,
    mb_s: f64,
    rate_hz: f64,
    rcvbuf_errors: i64,
    note: String,
}

const RATE_HZ: f64 = 30.0;
const LISTEN_S: f64 = 5.0;

/// One node, one subscriber. `plain`: the writer as the node had it before its flow control
/// (`OTM_CLOUD_WRITER=plain`, see `otm_sim::ros::delivery`).
#[allow(unsafe_code)] // set_var before the node starts
fn delivery_run(
    domain: u16,
    points: usize,
    rate: f64,
    plain: bool,
    reliable: bool,
    rcvbuf: &'static str,
    fast_dds: bool,
) -> Row {
    // SAFETY: no other thread of this process reads the environment now (the previous run's
    // node has been joined; the next one starts below and reads it once, in CloudWriter::new).
    unsafe {
        if plain {
            std::env::set_var(otm_sim::ros::delivery::MODE_VAR, "plain");
        } else {
            std::env::remove_var(otm_sim::ros::delivery::MODE_VAR);
        }
    }
    let stamps = Arc::new(Mutex::new(Vec::new()));
    let mut params = ParamStore::new(otm_sim_specs());
    params
        .set_initial("rate_hz", ParamValue::Double(rate))
        .expect("rate_hz");
    let setup = NodeSetup {
        name: "otm_sim".into(),
        namespace: "/".into(),
        domain_id: domain,
        params,
        sim: Box::new(WallGrid {
            n: points,
            t: 0.0,
            stamps: stamps.clone(),
        }),
        loader: None,
        tap: None,
        threads: 1,
        remaps: Vec::new(),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let node = std::thread::spawn(move || node::run(setup, s));
    let listen = LISTEN_S.to_string();
    let mut args = vec![
        "sub",
        "--rcvbuf",
        rcvbuf,
        "--duration",
        &listen,
        "--timeout",
        "25",
        "--check",
        "index",
        "--depth",
        "2",
    ];
    if !reliable {
        args.push("--best-effort");
    }
    let v = if fast_dds {
        fastdds_peer(domain, &args, Duration::from_secs(40))
    } else {
        peer(domain, &args, Duration::from_secs(40))
    };
    stop.store(true, Ordering::SeqCst);
    let _ = node.join();
    let mut row = Row {
        points,
        rate,
        plain,
        reliable,
        rcvbuf,
        fast_dds,
        offered: 0,
        received: 0,
        complete: 0,
        median_ms: f64::NAN,
        p95_ms: f64::NAN,
        mb_s: 0.0,
        rate_hz: 0.0,
        rcvbuf_errors: 0,
        note: String::new(),
    };
    let k = "RcvbufErrors";
    row.rcvbuf_errors =
        v["udp_after"][k].as_i64().unwrap_or(0) - v["udp_before"][k].as_i64().unwrap_or(0);
    let clouds = v["clouds"].as_array().cloned().unwrap_or_default();
    if let Some(e) = v.get("error") {
        row.note = e.as_str().unwrap_or("").chars().take(80).collect();
    }
    if clouds.is_empty() {
        if row.note.is_empty() {
            row.note = "nothing received".into();
        }
        let listened = v["listened"].as_f64().unwrap_or(0.0);
        let st = stamps.lock().map(|s| s.len()).unwrap_or(0);
        row.offered = ((listened * rate) as usize).min(st);
        return row;
    }
    let f = |c: &Value, k: &str| c[k].as_f64().unwrap_or(f64::NAN);
    let first_stamp = f(&clouds[0], "stamp");
    let end_recv = f(&clouds[0], "recv") + LISTEN_S;
    row.received = clouds.len();
    row.complete = clouds
        .iter()
        .filter(|c| c["mismatches"] == 0 && c["width"] == points)
        .count();
    let last_stamp = clouds
        .iter()
        .map(|c| f(c, "stamp"))
        .fold(first_stamp, f64::max);
    // Snapshots taken from the first received one until the listening ended.
    let mut lat: Vec<f64> = clouds
        .iter()
        .map(|c| (f(c, "recv") - f(c, "stamp")) * 1e3)
        .collect();
    row.median_ms = percentile(&mut lat, 0.5);
    row.p95_ms = percentile(&mut lat, 0.95);
    row.offered = stamps
        .lock()
        .map(|s| {
            s.iter()
                .filter(|t| **t >= first_stamp - 1e-6 && (**t <= end_recv || **t <= last_stamp))
                .count()
        })
        .unwrap_or(0)
        .max(row.received);
    let recv: Vec<f64> = clouds.iter().map(|c| f(c, "recv")).collect();
    let span = recv.last().unwrap() - recv[0];
    if clouds.len() > 1 && span > 0.0 {
        let bytes: f64 = clouds[1..]
            .iter()
            .map(|c| c["data_len"].as_f64().unwrap_or(0.0))
            .sum();
        row.mb_s = bytes / span / 1e6;
        row.rate_hz = (clouds.len() - 1) as f64 / span;
    }
    row
}

fn sizes() -> Vec<usize> {
    std::env::var("OTM_BENCH_SIZES")
        .ok()
        .map(|s| {
            s.split(',')
                .filter_map(|x| x.trim().parse::<f64>().ok())
                .map(|x| x as usize)
                .collect()
        })
        .unwrap_or_else(|| vec![1_000, 10_000, 100_000, 1_000_000])
}

fn delivery_table(rows: &[Row]) -> String {
    let mut t = String::from(
        "| points | cloud [MB] | offered [Hz] | writer | subscriber | receive buffer | delivered | complete | median latency [ms] | p95 latency [ms] | MB/s | rate [Hz] | RcvbufErrors | note |\n\
         |---:|---:|---:|---|---|---|---:|---:|---:|---:|---:|---:|---:|---|\n",
    );
    for r in rows {
        t += &format!(
            "| {:.1e} | {:.3} | {} | {} | {} | {} | {}/{} ({:.0} %) | {} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} |\n",
            r.points as f64,
            24.0 * r.points as f64 / 1e6,
            r.rate,
            if r.plain {
                "plain (before)"
            } else {
                "flow-controlled"
            },
            if r.reliable {
                "reliable"
            } else {
                "best effort"
            },
            match (r.fast_dds, r.rcvbuf == "default") {
                (false, true) => "Cyclone default (1 MiB asked)",
                (false, false) => "4MB (tuned)",
                (true, true) => "Fast DDS default",
                (true, false) => "4MB (XML profile)",
            },
            r.received,
            r.offered,
            if r.offered > 0 {
                100.0 * r.received as f64 / r.offered as f64
            } else {
                0.0
            },
            r.complete,
            r.median_ms,
            r.p95_ms,
            r.mb_s,
            r.rate_hz,
            r.rcvbuf_errors,
            r.note.replace('|', "/")
        );
    }
    t
}

/// Values of one status over the collected /diagnostics messages.
fn series(diags: &[Value], status: &str, key: &str) -> Vec<f64> {
    diags
        .iter()
        .filter_map(|d| d[status]["values"][key].as_str())
        .filter_map(|s| s.parse::<f64>().ok())
        .collect()
}

fn tick_budget(domain: u16) -> Result<String, String> {
    let scene = root().join("benches/ros_1e5.yaml");
    let bags = std::env::temp_dir().join(format!("otm_bench_ros_{}", std::process::id()));
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_otm_sim"));
    cmd.args(["--ros-args", "-p"])
        .arg(format!("scene:={}", scene.display()))
        .args([
            "-p",
            "rate_hz:=30.0",
            "-p",
            "real_time_factor:=1.0",
            "-p",
            "diagnostic_updater.period:=0.5",
            "-p",
            "recording.enabled:=true",
            "-p",
        ])
        .arg(format!("recording.directory:={}", bags.display()))
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stdout(Stdio::null());
    // The node's stderr goes to a file: an undrained pipe would block it once full.
    let log = std::env::temp_dir().join(format!("otm_bench_ros_{}.log", std::process::id()));
    match std::fs::File::create(&log) {
        Ok(f) => cmd.stderr(f),
        Err(_) => cmd.stderr(Stdio::null()),
    };
    let mut child = cmd.spawn().expect("spawn otm_sim");
    let started = Instant::now();
    // A tuned reliable subscriber takes the clouds meanwhile.
    let mut sub = Command::new(python())
        .arg(root().join("tests/python/cloud_peer.py"))
        .args([
            "sub",
            "--rcvbuf",
            "4MB",
            "--duration",
            "40",
            "--timeout",
            "200",
        ])
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn subscriber");
    // Wait for the node's first tick (building the mesh and the first step take a while), then
    // collect 15 s of /diagnostics.
    let diags = peer(
        domain,
        // Building the 1e5-MP scene and its first steps took 185 s in one run: a wide bound.
        &["diag", "--duration", "15", "--timeout", "420"],
        Duration::from_secs(450),
    );
    let startup = started.elapsed().as_secs_f64() - 15.0 - 0.5;
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let deadline = Instant::now() + Duration::from_secs(30);
    while child.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
    let _ = sub.kill();
    let _ = sub.wait();
    let _ = std::fs::remove_dir_all(&bags);
    let node_log = std::fs::read_to_string(&log).unwrap_or_default();
    let _ = std::fs::remove_file(&log);
    let diags: Vec<Value> = match diags.as_array() {
        Some(d) if !d.is_empty() => d.clone(),
        _ => {
            return Err(format!(
                "no /diagnostics received from the node: {diags}\nnode stderr:\n{node_log}"
            ));
        }
    };
    let last = diags.last().unwrap();
    let get = |status: &str, key: &str| {
        last[status]["values"][key]
            .as_str()
            .unwrap_or("?")
            .to_string()
    };
    let mut step = series(&diags, "otm_sim: timing", "step time [ms]");
    let rate = series(&diags, "otm_sim: timing", "tick rate achieved [Hz]");
    let rtf = series(&diags, "otm_sim: timing", "real-time factor achieved [1]");
    let late = series(&diags, "otm_sim: timing", "late ticks");
    let ticks = series(&diags, "otm_sim: timing", "tick");
    let dropped = series(&diags, "otm_sim: timing", "dropped outputs");
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let d = |v: &[f64]| v.last().unwrap_or(&0.0) - v.first().unwrap_or(&0.0);
    let mut t = String::new();
    t += &format!(
        "Scene benches/ros_1e5.yaml: {} material points, {} nodes; 30 Hz requested, real-time \
         factor 1, recording on (zstd), one tuned reliable subscriber. \
         The first tick came about {:.0} s after the start (mesh, first steps, discovery); then \
         15 s of /diagnostics at 2 Hz ({} samples).\n\n",
        get("otm_sim: solver", "material points"),
        get("otm_sim: solver", "nodes"),
        startup,
        diags.len()
    );
    t += "| quantity | value |\n|---|---:|\n";
    t += &format!(
        "| solver step per tick, median / p95 of samples [ms] | {:.1} / {:.1} |\n",
        percentile(&mut step.clone(), 0.5),
        percentile(&mut step, 0.95)
    );
    t += &format!(
        "| substeps per tick (last) | {} |\n",
        get("otm_sim: solver", "substeps per tick")
    );
    for (what, key) in [
        ("cloud build", "cloud build"),
        ("cloud write (publish call)", "cloud write"),
        ("cloud record (hand-off to the recorder)", "cloud record"),
    ] {
        t += &format!(
            "| {what}, mean / max of recent ticks [ms] | {} / {} |\n",
            get("otm_sim: publisher", &format!("{key} mean [ms]")),
            get("otm_sim: publisher", &format!("{key} max [ms]"))
        );
    }
    t += &format!("| tick period budget at 30 Hz [ms] | {:.1} |\n", 1e3 / 30.0);
    t += &format!(
        "| tick rate achieved, mean of samples [Hz] | {:.2} |\n",
        mean(&rate)
    );
    t += &format!(
        "| real-time factor achieved, mean of samples [1] | {:.3} |\n",
        mean(&rtf)
    );
    t += &format!(
        "| ticks per second over the 15 s window [Hz] | {:.2} |\n",
        d(&ticks) / 15.0
    );
    t += &format!(
        "| ticks in the window / late ticks in it / dropped outputs in it | {:.0} / {:.0} / {:.0} |\n",
        d(&ticks),
        d(&late),
        d(&dropped)
    );
    t += &format!(
        "| clouds acknowledged / not acknowledged / skipped (since start) | {} / {} / {} |\n",
        get("otm_sim: publisher", "clouds acknowledged"),
        get("otm_sim: publisher", "clouds not acknowledged"),
        get("otm_sim: publisher", "clouds skipped")
    );
    t += &format!(
        "| last acknowledgement latency [ms] | {} |\n",
        get("otm_sim: publisher", "last acknowledgement latency [ms]")
    );
    t += &format!(
        "| timing status | {} |\n",
        last["otm_sim: timing"]["message"]
            .as_str()
            .unwrap_or("?")
            .replace('|', "/")
    );
    t += &format!(
        "| publisher status | {} |\n",
        last["otm_sim: publisher"]["message"]
            .as_str()
            .unwrap_or("?")
            .replace('|', "/")
    );
    Ok(t)
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_default();
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let rmem = |k: &str| {
        std::fs::read_to_string(format!("/proc/sys/net/core/{k}"))
            .unwrap_or_default()
            .trim()
            .to_string()
    };
    format!(
        "{cpu}, {cores} cores (the `rust` machine kind of /work/.library/env: 2 cores, 24 GiB, \
         shared with other engineers' builds); load average at the start `{}`; \
         net.core.rmem_max {} B, rmem_default {} B; loopback MTU 65536 (RustDDS packs 255 \
         fragments of 256 B into one 64 KiB datagram there).",
        load.trim(),
        rmem("rmem_max"),
        rmem("rmem_default")
    )
}

fn main() {
    // The allocator settings of the `otm_sim` binary (app::allocator): steps measured as run.
    otm_sim::app::allocator::tune();
    enter_netns();
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let want = |part: &str| filter.is_empty() || filter.iter().any(|f| part.contains(f.as_str()));
    let mut doc = String::from("# ROS 2 publishing performance\n\n");
    doc += &format!(
        "Generated by `cargo bench --bench ros` on {} UTC (seconds since the epoch {:.0}).\n\n",
        chrono_like(),
        wall_now()
    );
    let path = root().join("docs/ros_performance.md");
    let previous = std::fs::read_to_string(&path).unwrap_or_default();
    if !filter.is_empty() {
        let earlier = previous
            .lines()
            .find(|l| l.starts_with("Generated by"))
            .unwrap_or("no earlier run");
        doc += &format!(
            "This run measured only the parts matching {filter:?}; the other sections are kept \
             from the file as it was (its line: \"{earlier}\").\n\n"
        );
    }
    doc += &format!("Machine: {}\n\n", machine());
    let mut domain = 70u16;
    if want("delivery") {
        let mut rows = Vec::new();
        for &points in &sizes() {
            for reliable in [true, false] {
                for rcvbuf in ["default", "4MB"] {
                    let r = delivery_run(domain, points, RATE_HZ, false, reliable, rcvbuf, false);
                    domain += 1;
                    eprintln!(
                        "{points} {} {rcvbuf}: {}/{} delivered, {} complete, median {:.1} ms, {:.1} MB/s, {:.1} Hz {}",
                        if reliable { "reliable" } else { "best-effort" },
                        r.received,
                        r.offered,
                        r.complete,
                        r.median_ms,
                        r.mb_s,
                        r.rate_hz,
                        r.note
                    );
                    rows.push(r);
                }
            }
        }
        doc += "## 1. Cloud delivery to a Cyclone DDS subscriber\n\n";
        doc += &format!(
            "The node (in-process, `node::run`) at {RATE_HZ} Hz publishing clouds of 6 FLOAT32 \
             fields (24 B per point); a Cyclone DDS 11.0.1 Python subscriber \
             (`tests/python/cloud_peer.py sub`, keep last 2) listening {LISTEN_S} s after its \
             first cloud. *delivered* = received / snapshots taken while it listened; \
             *complete* = received with every value as sent; latency from the snapshot's \
             wall-clock stamp to the subscriber's take (includes building the cloud, the \
             writer's flow control and the Python take loop).\n\n"
        );
        doc += &delivery_table(&rows);
        doc += "\n";
    }
    if want("fastdds") {
        let mut rows = Vec::new();
        for &points in &sizes() {
            for reliable in [true, false] {
                for rcvbuf in ["default", "4MB"] {
                    let r = delivery_run(domain, points, RATE_HZ, false, reliable, rcvbuf, true);
                    domain += 1;
                    eprintln!(
                        "fastdds {points} {} {rcvbuf}: {}/{} delivered, {} complete, median {:.1} ms, {:.1} MB/s, {:.1} Hz {}",
                        if reliable { "reliable" } else { "best-effort" },
                        r.received,
                        r.offered,
                        r.complete,
                        r.median_ms,
                        r.mb_s,
                        r.rate_hz,
                        r.note
                    );
                    rows.push(r);
                }
            }
        }
        doc += "## 1c. Cloud delivery to a Fast DDS subscriber

";
        doc += &format!(
            "As table 1, with a Fast DDS subscriber: ROS 2 Jazzy rclpy 7.1.6 on rmw_fastrtps_cpp \
             8.4.3 / Fast DDS 2.14.5 (`tests/python/rclpy_peer.py sub`, keep last 2, callback \
             on each cloud), listening {LISTEN_S} s after its first cloud. *4MB (XML profile)*: \
             `FASTRTPS_DEFAULT_PROFILES_FILE` naming a profile whose UDPv4 transport has \
             `receiveBufferSize` 4000000 (docs/large_clouds.md); *Fast DDS default*: no profile.\n\n"
        );
        doc += &delivery_table(&rows);
        doc += "\n";
    }
    if want("writer") {
        let mut rows = Vec::new();
        for &points in &[150_000, 200_000, 300_000] {
            for rcvbuf in ["default", "4MB"] {
                for plain in [true, false] {
                    let r = delivery_run(domain, points, 10.0, plain, true, rcvbuf, false);
                    domain += 1;
                    eprintln!(
                        "writer {points} plain={plain} {rcvbuf}: {}/{} delivered, {:.1} MB/s, {} RcvbufErrors",
                        r.received, r.offered, r.mb_s, r.rcvbuf_errors
                    );
                    rows.push(r);
                }
            }
        }
        doc += "## 1b. What the node's writer changes: big clouds at 10 Hz, reliable\n\n";
        doc += "The sizes where DESIGN.md section 5 saw clouds lost or never arriving, at its 10 Hz. \
                *plain (before)*: the writer as the node had it (`OTM_CLOUD_WRITER=plain`: every \
                cloud written at once, RustDDS's 10 ms repair interval, no resource limit); \
                *flow-controlled*: `otm_sim::ros::delivery::CloudWriter` (at most 2 clouds in flight \
                until acknowledged or past its bound, 1 ms repair interval, at most 4 \
                unacknowledged clouds held).\n\n";
        doc += &delivery_table(&rows);
        doc += "\n";
    }
    if want("tick") {
        // A failed run keeps the section of the previous file (with_sections_not_run).
        match tick_budget(domain + 1) {
            Ok(t) => doc += &format!("## 2. Tick budget at 1e5 material points and 30 Hz\n\n{t}\n"),
            Err(e) => eprintln!("tick budget not measured: {e}"),
        }
    }
    let doc = with_sections_not_run(&doc, &previous);
    write_doc(&path, &doc);
    println!("{doc}");
    eprintln!("wrote {}", path.display());
}

/// The date as `date -u` prints it (no date crate in this project).
fn chrono_like() -> String {
    Command::new("date")
        .args(["-u", "+%Y-%m-%d %H:%M"])
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default()
}

/// The `## ` sections of a generated page (before the [`KEEP`] marker), keyed by their heading
/// line.
fn sections(doc: &str) -> Vec<(String, String)> {
    let generated = doc.find(KEEP).map_or(doc, |i| &doc[..i]);
    let mut out: Vec<(String, String)> = Vec::new();
    for line in generated.split_inclusive('\n') {
        if line.starts_with("## ") {
            out.push((line.trim_end().to_owned(), String::new()));
        }
        if let Some((_, text)) = out.last_mut() {
            text.push_str(line);
        }
    }
    out
}

/// `new` (the header and the sections this run measured) with the sections of `old` that this
/// run did not measure, in `old`'s order: `cargo bench --bench ros -- tick` refreshes section 2
/// and keeps sections 1 and 1b as they were (each with its own heading; the header's date is
/// this run's).
fn with_sections_not_run(new: &str, old: &str) -> String {
    let fresh = sections(new);
    let header_end = new.find("\n## ").map_or(new.len(), |i| i + 1);
    let mut doc = new[..header_end].to_owned();
    let mut used = vec![false; fresh.len()];
    for (heading, text) in sections(old) {
        match fresh.iter().position(|(h, _)| *h == heading) {
            Some(i) => {
                doc.push_str(&fresh[i].1);
                used[i] = true;
            }
            None => {
                doc.push_str(&text);
            }
        }
    }
    for (i, (_, text)) in fresh.iter().enumerate() {
        if !used[i] {
            doc.push_str(text);
        }
    }
    doc
}

/// The marker after which docs/ros_performance.md is hand-written (kept as it is).
const KEEP: &str = "<!-- Written by hand below this line; `cargo bench --bench ros` keeps it. -->";

fn write_doc(path: &Path, doc: &str) {
    let kept = std::fs::read_to_string(path)
        .ok()
        .and_then(|old| old.find(KEEP).map(|i| old[i..].to_string()))
        .unwrap_or_else(|| format!("{KEEP}\n"));
    if let Err(e) = std::fs::write(path, format!("{doc}\n{kept}")) {
        eprintln!("cannot write {}: {e}", path.display());
    }
}
