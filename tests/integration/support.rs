//! Shared test plumbing: the Python peers, the network-namespace guard, bounded child processes.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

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
