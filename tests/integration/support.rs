//! Shared test plumbing: the node every test file starts ([`node`], [`scene_node`],
//! [`RunningNode`]), the DDS domain of each test ([`domain`]), the Python peers ([`peer`],
//! [`rclpy_command`]), the parameter-service checks both peers make ([`check_parameter_services`]),
//! the network-namespace guard and bounded child processes.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU16, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use otm_sim::config::params_file::parse_override;
use otm_sim::config::ros_args::RosArgs;
use otm_sim::ros::node::{self, NodeSetup};
use otm_sim::ros::params::{ParamStore, otm_sim_specs};
use otm_sim::ros::tick_loop::{Simulation, StepReport};
use serde_json::{Value, json};

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The venv Python with the pinned peers (`tests/python/requirements.txt`), set up by
/// `tests/run_all.sh`.
pub fn python() -> PathBuf {
    std::env::var_os("OTM_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target/pyenv/bin/python"))
}

/// The release `otm_sim` binary built by `tests/run_all.sh`.
pub fn otm_sim_bin() -> PathBuf {
    // Integration tests are built in the same profile as the binary.
    PathBuf::from(env!("CARGO_BIN_EXE_otm_sim"))
}

/// `otm_sim headless --scene config/scenes/SCENE`, run from the repository root.
pub fn headless(scene: &str) -> Command {
    let mut cmd = Command::new(otm_sim_bin());
    cmd.current_dir(root())
        .args(["headless", "--scene"])
        .arg(format!("config/scenes/{scene}"));
    cmd
}

/// Panics unless this process runs in a network namespace that holds only loopback.
/// Every test that opens DDS calls this first: discovery multicasts, and it must never reach a
/// real interface.
///
/// Reads `/proc/self/net/dev` (per network namespace); `/sys/class/net` is not: inside
/// `unshare -rn` without a fresh sysfs mount it still lists the host's interfaces.
pub fn require_isolated_netns() {
    let dev = std::fs::read_to_string("/proc/self/net/dev").expect("read /proc/self/net/dev");
    let ifaces: Vec<String> = dev
        .lines()
        .skip(2)
        .filter_map(|l| l.split(':').next().map(|n| n.trim().to_owned()))
        .filter(|n| !n.is_empty())
        .collect();
    assert!(
        ifaces.iter().all(|i| i == "lo"),
        "DDS test outside a loopback-only network namespace (interfaces: {ifaces:?}); \
         run it through tests/run_all.sh"
    );
}

/// A child process that is killed (by its own PID) when dropped.
pub struct Guarded(pub Child);

impl Drop for Guarded {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Waits, bounded in time, for a child to exit; panics naming `what` at the bound (the
/// `Guarded` then kills it by its PID).
pub fn wait_bounded(child: &mut Guarded, limit: Duration, what: &str) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.0.try_wait().expect("try_wait") {
            return status;
        }
        assert!(
            start.elapsed() < limit,
            "{what} did not end within {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `bash -c SCRIPT` in a private user and mount namespace (`unshare -rm`), run from the
/// repository root: the script may mount a small tmpfs (a "full disk") that nothing outside
/// sees and that vanishes with it.
pub fn in_private_mounts(script: &str) -> Command {
    let mut cmd = Command::new("unshare");
    cmd.args(["-rm", "bash", "-c", script]).current_dir(root());
    cmd
}

/// Messages per topic that a bag's metadata.yaml (as the bag readers print it) states.
pub fn metadata_counts(meta: &serde_json::Value) -> std::collections::BTreeMap<String, u64> {
    meta["rosbag2_bagfile_information"]["topics_with_message_count"]
        .as_array()
        .expect("topics_with_message_count")
        .iter()
        .map(|t| {
            (
                t["topic_metadata"]["name"].as_str().unwrap().to_owned(),
                t["message_count"].as_u64().unwrap(),
            )
        })
        .collect()
}

/// Runs a command to completion with a time bound; panics with its output on timeout.
/// stdout and stderr are drained by threads while it runs, so a chatty child never blocks on a
/// full pipe.
pub fn run_bounded(cmd: &mut Command, limit: Duration) -> Output {
    let (out, finished) = run_within(cmd, limit);
    if !finished {
        panic!(
            "{cmd:?} did not finish within {limit:?}\nstdout:\n{}\nstderr:\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    out
}

/// Runs a command with a time bound, killing it (by its own PID) at the bound; returns its
/// output and whether it finished by itself. stdout and stderr are drained by threads while it
/// runs: a child whose output outgrows the pipe buffer (64 KiB) would otherwise block in
/// `write` until the bound (the bench's tick part lost its /diagnostics that way).
pub fn run_within(cmd: &mut Command, limit: Duration) -> (Output, bool) {
    use std::io::Read;
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("spawn {cmd:?}: {e}"));
    let drain = |r: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut buf = Vec::new();
            if let Some(mut r) = r {
                let _ = r.read_to_end(&mut buf);
            }
            buf
        })
    };
    let out = drain(
        child
            .stdout
            .take()
            .map(|s| Box::new(s) as Box<dyn Read + Send>),
    );
    let err = drain(
        child
            .stderr
            .take()
            .map(|s| Box::new(s) as Box<dyn Read + Send>),
    );
    let start = Instant::now();
    let (status, finished) = loop {
        match child.try_wait().expect("try_wait") {
            Some(status) => break (status, true),
            None if start.elapsed() > limit => {
                let _ = child.kill();
                break (child.wait().expect("wait"), false);
            }
            None => std::thread::sleep(Duration::from_millis(20)),
        }
    };
    let output = Output {
        status,
        stdout: out.join().unwrap_or_default(),
        stderr: err.join().unwrap_or_default(),
    };
    (output, finished)
}

/// Runs a Python peer script from `tests/python/` with the venv interpreter, bounded in time.
pub fn run_python(script: &str, args: &[&str], limit: Duration) -> Output {
    let mut cmd = Command::new(python());
    cmd.arg(root().join("tests/python").join(script)).args(args);
    run_bounded(&mut cmd, limit)
}

/// The environment of the genuine ROS 2 peer (rclpy on rmw_fastrtps_cpp from the Jazzy wheels,
/// with otm_msgs and simulation_interfaces built by rosidl): the `KEY=VALUE` lines of
/// `target/rosenv/env` (or `$OTM_ROS_ENV`), written by `tests/ros2/setup.sh`, which
/// `tests/run_all.sh` runs.
pub fn rosenv() -> Vec<(String, String)> {
    let path = std::env::var_os("OTM_ROS_ENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target/rosenv/env"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "the ROS 2 peer's environment {} is missing ({e}); run tests/run_all.sh \
             (it runs tests/ros2/setup.sh)",
            path.display()
        )
    });
    text.lines()
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

/// A command running `args` with the ROS 2 peer's Python (see [`rosenv`]) on DDS `domain`.
pub fn rclpy_command(domain: u16, args: &[&str]) -> Command {
    let env = rosenv();
    let python = env
        .iter()
        .find(|(k, _)| k == "OTM_ROS_PYTHON")
        .map(|(_, v)| v.clone())
        .expect("OTM_ROS_PYTHON in the ROS 2 peer's environment");
    let mut cmd = Command::new(python);
    cmd.args(args)
        .envs(env.iter().filter(|(k, _)| k != "OTM_ROS_PYTHON").cloned())
        .env("ROS_DOMAIN_ID", domain.to_string())
        // Discovery as ROS 2's defaults have it, whatever the caller's shell says.
        .env_remove("ROS_LOCALHOST_ONLY")
        .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE");
    cmd
}

/// The DDS domains the tests use: 1 to 232 (0 is every ROS 2 user's default; above 232 the RTPS
/// ports of the default port mapping pass 65535).
const DOMAINS: (u16, u16) = (1, 232);

/// The next test's place in the domain sequence of this process.
static NEXT_DOMAIN: AtomicU16 = AtomicU16::new(0);

/// A DDS domain of the calling test's own. The tests of one binary run in parallel in one
/// network namespace, where two nodes of one domain would see each other: each call returns
/// another domain (an atomic counter), from a start that depends on the process id, so that a
/// second test process in the same namespace most likely starts elsewhere. Panics when the
/// domains run out rather than hand one out twice.
pub fn domain() -> u16 {
    let (first, last) = DOMAINS;
    let span = u32::from(last - first + 1);
    let n = u32::from(NEXT_DOMAIN.fetch_add(1, Ordering::SeqCst));
    assert!(n < span, "more DDS tests than domains {first}..={last}");
    let start = std::process::id() % span;
    first + ((start + n) % span) as u16
}

/// A test double's step report: time `t` after `steps` steps at `kappa`, `points` material
/// points on as many nodes, in `dimension` dimensions; the rest at the defaults.
pub fn step_report(t: f64, steps: u64, kappa: f64, points: usize, dimension: usize) -> StepReport {
    StepReport {
        time: t,
        step: steps,
        kappa,
        point_count: points,
        node_count: points,
        dimension,
        ..StepReport::default()
    }
}

/// What a [`NodeBuilder`] runs: a test double, or a scene's solver as the binary sets it up.
enum Source {
    Double(Box<dyn Simulation>),
    Scene(PathBuf),
}

/// An in-process node, built the one way every test file builds it: [`node`] for a test double,
/// [`scene_node`] for the binary's set-up; then `-p` and `-r` arguments as on the command line,
/// and [`NodeBuilder::start`] on a [`domain`].
pub struct NodeBuilder {
    source: Source,
    name: String,
    namespace: String,
    /// The ROS arguments after `--ros-args` (`-p NAME:=VALUE`, `-r FROM:=TO`).
    args: Vec<String>,
}

/// A node `/otm_sim` driving the test double `sim` (no scene loader, no recorder), with the
/// declared parameter defaults.
pub fn node(sim: impl Simulation + 'static) -> NodeBuilder {
    NodeBuilder {
        source: Source::Double(Box::new(sim)),
        name: "otm_sim".into(),
        namespace: "/".into(),
        args: Vec::new(),
    }
}

/// The node as the binary sets it up (`ros::launch::prepare`: parameter files, `-p`, `-r`, the
/// scene's solver and the scene loader) on `scene`, a file of `config/scenes/` or a path, at
/// 20 Hz; it records when `recording.enabled` is true (the default), as the binary does.
pub fn scene_node(scene: &str) -> NodeBuilder {
    let path = root().join("config/scenes").join(scene);
    NodeBuilder {
        source: Source::Scene(path),
        name: "otm_sim".into(),
        namespace: "/".into(),
        args: Vec::new(),
    }
    .p("rate_hz:=20.0")
}

impl NodeBuilder {
    /// `-p ASSIGNMENT` (`NAME:=VALUE`), parsed as the command line's; later ones win.
    pub fn p(mut self, assignment: &str) -> Self {
        self.args.extend(["-p".to_owned(), assignment.to_owned()]);
        self
    }

    /// `-r FROM:=TO` (scene nodes: the binary's remapping, `__node` and `__ns` included).
    pub fn r(mut self, remap: &str) -> Self {
        self.args.extend(["-r".to_owned(), remap.to_owned()]);
        self
    }

    /// The node's namespace and name (test doubles).
    pub fn named(mut self, namespace: &str, name: &str) -> Self {
        self.namespace = namespace.into();
        self.name = name.into();
        self
    }

    /// Starts the node on its own thread in DDS `domain`; it stops when the returned handle is
    /// dropped.
    pub fn start(self, domain: u16) -> RunningNode {
        let mut setup = match self.source {
            Source::Double(sim) => {
                let mut params = ParamStore::new(otm_sim_specs());
                let overrides: Vec<_> = self
                    .args
                    .chunks(2)
                    .map(|a| {
                        assert_eq!(a[0], "-p", "a test double takes -p arguments only");
                        parse_override(&a[1]).expect("a -p argument")
                    })
                    .collect();
                let unknown = params
                    .apply_overrides(&overrides)
                    .expect("-p values accepted");
                assert!(unknown.is_empty(), "undeclared parameters {unknown:?}");
                NodeSetup {
                    name: self.name,
                    namespace: self.namespace,
                    domain_id: domain,
                    params,
                    sim,
                    loader: None,
                    tap: None,
                    threads: 1,
                    remaps: vec![],
                }
            }
            Source::Scene(scene) => {
                let args = ["--ros-args".to_owned(), "-p".to_owned()]
                    .into_iter()
                    .chain([format!("scene:={}", scene.display())])
                    .chain(self.args);
                let (ros, _) = RosArgs::split(args).expect("ROS args");
                let mut p = otm_sim::ros::launch::prepare(&ros, None).expect("prepare");
                if p.setup.params.boolean("recording.enabled") {
                    p.setup.tap =
                        otm_sim::app::node_recording::tap_for(&p.setup).expect("recorder");
                }
                p.setup
            }
        };
        setup.domain_id = domain;
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let handle = std::thread::spawn(move || node::run(setup, s));
        RunningNode {
            stop,
            handle: Some(handle),
        }
    }

    /// Checks that this test runs in a loopback-only network namespace
    /// ([`require_isolated_netns`]), then starts the node on a [`domain`] of its own; returns the
    /// domain and the node.
    pub fn start_isolated(self) -> (u16, RunningNode) {
        require_isolated_netns();
        let domain = domain();
        (domain, self.start(domain))
    }
}

/// An in-process node; stopped (the SIGINT path: the shutdown flag) when dropped, and the test
/// fails if the node returned an error.
pub struct RunningNode {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<anyhow::Result<()>>>,
}

impl Drop for RunningNode {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.handle.take() {
            let r = h.join().expect("node thread panicked");
            if !std::thread::panicking() {
                r.expect("node returned an error");
            }
        }
    }
}

/// A command running the Cyclone DDS peer `tests/python/SCRIPT` with `args` on DDS `domain`.
pub fn peer_command(script: &str, domain: u16, args: &[&str]) -> Command {
    let mut cmd = Command::new(python());
    cmd.arg(root().join("tests/python").join(script))
        .args(args)
        .env("ROS_DOMAIN_ID", domain.to_string());
    cmd
}

/// Runs `cmd` (a peer) to completion within `limit` and parses the JSON of its last line;
/// panics with its output if it fails.
pub fn json_of(mut cmd: Command, what: &str, limit: Duration) -> Value {
    let out = run_bounded(&mut cmd, limit);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{what} failed\nstdout:\n{stdout}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let last = stdout.trim().lines().last().unwrap_or_default();
    serde_json::from_str(last).unwrap_or_else(|e| panic!("{what}: bad JSON ({e}): {stdout}"))
}

/// Runs the Cyclone DDS peer `tests/python/SCRIPT ARGS` on `domain` and parses its JSON output.
pub fn peer(script: &str, domain: u16, args: &[&str], limit: Duration) -> Value {
    json_of(
        peer_command(script, domain, args),
        &format!("{script} {args:?}"),
        limit,
    )
}

/// Runs the genuine ROS 2 peer `tests/python/rclpy_peer.py ARGS` on `domain` and parses the JSON
/// of its last line.
pub fn rclpy(domain: u16, args: &[&str], limit: Duration) -> Value {
    let script = root().join("tests/python/rclpy_peer.py");
    let script = script.to_str().expect("UTF-8 path");
    let all: Vec<&str> = std::iter::once(script)
        .chain(args.iter().copied())
        .collect();
    json_of(
        rclpy_command(domain, &all),
        &format!("rclpy_peer.py {args:?}"),
        limit,
    )
}

/// The replies of the parameter-service checks that both peers make on a fresh node of a test
/// double (`parameter_services_from_a_cyclone_client` in ros.rs,
/// `parameters_like_ros2_param_from_rclpy` in ros_rclpy.rs).
pub struct ParameterReplies {
    /// The reply to the peer's own `list` request (the first of the sequence).
    pub list: Value,
    /// The replies to the four sets (kappa 0.01, kappa 1, scene, an undeclared name).
    pub set: Vec<Value>,
    /// The replies to the peer's own requests after the shared ones.
    pub extra: Vec<Value>,
}

/// Sends `list` (the peer's own way of listing every name), the shared get, types, describe,
/// set and set_atomically requests, then `extra`, through `call` (one peer run with a list of
/// operations, see tests/python/ros_peer.py and rclpy_peer.py); checks the answers to the shared
/// requests the same for both peers: the listed names include `names`, values and NOT_SET for
/// an unknown name, the type numbers, the descriptors' units, range and read-only flag, each
/// refused set naming its reason, an atomic set in force at once.
pub fn check_parameter_services(
    list: Value,
    names: &[&str],
    extra: Vec<Value>,
    call: impl FnOnce(Value) -> Vec<Value>,
) -> ParameterReplies {
    let mut ops = vec![
        list,
        json!([
            "get",
            ["kappa", "frame_id", "advection.angular_velocity", "nope"]
        ]),
        json!([
            "types",
            ["kappa", "frame_id", "publish.every_n_ticks", "nope"]
        ]),
        json!(["describe", ["kappa", "scene"]]),
        json!([
            "set",
            [
                ["kappa", 0.01],
                ["kappa", 1],
                ["scene", "x.yaml"],
                ["nope", 1.0]
            ]
        ]),
        json!([
            "set_atomically",
            [["kappa", 0.03], ["advection.center", [1.0, 2.0, 3.0]]]
        ]),
        json!(["get", ["kappa", "advection.center"]]),
    ];
    let shared = ops.len();
    ops.extend(extra);
    let mut r = call(Value::Array(ops));
    assert!(r.len() >= shared, "fewer replies than requests: {r:?}");
    let listed: Vec<&str> = r[0]["names"]
        .as_array()
        .unwrap_or_else(|| panic!("no names listed: {}", r[0]))
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    for n in ["kappa", "advection.type", "rate_hz", "scene"]
        .iter()
        .chain(names)
    {
        assert!(listed.contains(n), "{n} missing from {listed:?}");
    }
    // get: values, NOT_SET (null) for an unknown name.
    assert_eq!(r[1], json!([0.0, "world", [0.0, 0.0, 0.0], null]));
    // types: double 3, string 4, integer 2, not set 0.
    assert_eq!(r[2], json!([3, 4, 2, 0]));
    // describe: units, range, read-only.
    assert!(r[3][0]["description"].as_str().unwrap().contains("m^2/s"));
    assert_eq!(r[3][0]["floating_point_range"][0][0], 0.0);
    assert_eq!(r[3][1]["read_only"], true);
    // set: per parameter, each refusal names its reason.
    let set = r[4].as_array().expect("set replies").clone();
    let reason = |i: usize| set[i]["reason"].as_str().unwrap().to_owned();
    assert_eq!(set[0]["successful"], true);
    assert_eq!(set[1]["successful"], false);
    assert!(
        reason(1).contains("{double}") && reason(1).contains("{integer}"),
        "{}",
        reason(1)
    );
    assert!(reason(2).contains("read-only"), "{}", reason(2));
    assert!(reason(3).contains("not declared"), "{}", reason(3));
    // set_atomically: in force at once.
    assert_eq!(r[5]["successful"], true, "{}", r[5]);
    assert_eq!(r[6], json!([0.03, [1.0, 2.0, 3.0]]));
    let extra = r.split_off(shared);
    ParameterReplies {
        list: r.swap_remove(0),
        set,
        extra,
    }
}
