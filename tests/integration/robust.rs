//! Nothing lost, nothing silent: runs and recordings under interruption, restarts, full disks,
//! splitting, a replay to a subscriber that is already waiting, and what the binary says when it
//! refuses something (docs/recording.md states what a user can rely on; these tests hold it).
//!
//! Every test that opens DDS checks first that it runs in a loopback-only network namespace
//! (tests/run_all.sh); the full-disk ones mount their own small tmpfs in a private mount
//! namespace (`unshare -rm`).

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::Value;

use super::support::{self, Guarded, require_isolated_netns, wait_bounded};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("otm_robust_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// Lines of a child's stream, as they come (a thread reads them).
fn lines_of(r: impl Read + Send + 'static) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(r).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// Waits (bounded) for a line that contains `needle`; returns every line seen until then.
fn wait_for_line(rx: &mpsc::Receiver<String>, needle: &str, limit: Duration) -> Vec<String> {
    let deadline = Instant::now() + limit;
    let mut seen = Vec::new();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) => {
                let hit = line.contains(needle);
                seen.push(line);
                if hit {
                    return seen;
                }
            }
            Err(_) => panic!("no line with {needle:?} within {limit:?}; got:\n{seen:#?}"),
        }
    }
}

/// The rest of the lines once the child has ended (bounded).
fn drain(rx: &mpsc::Receiver<String>) -> Vec<String> {
    let mut out = Vec::new();
    while let Ok(line) = rx.recv_timeout(Duration::from_secs(5)) {
        out.push(line);
    }
    out
}

/// Sends `sig` to our own child, by its PID (kill(1): no FFI in the tests).
fn signal(child: &Guarded, sig: i32) {
    let pid = child.0.id().to_string();
    let status = Command::new("kill")
        .args(["-s", &sig.to_string(), &pid])
        .status()
        .expect("run kill");
    assert!(status.success(), "kill -s {sig} {pid}");
}

/// The bag as rosbags reads it (a directory, split or not).
fn rosbags(bag: &Path, dir: &Path) -> Value {
    let out_file = dir.join(format!(
        "rosbags_{}.json",
        bag.file_name().unwrap().to_string_lossy()
    ));
    let out = support::run_python(
        "bag_rosbags.py",
        &["--out", out_file.to_str().unwrap(), bag.to_str().unwrap()],
        Duration::from_secs(120),
    );
    assert!(
        out.status.success(),
        "bag_rosbags.py {}: {}",
        bag.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&std::fs::read(&out_file).unwrap()).expect("rosbags JSON")
}

/// Messages per topic that rosbags decoded from the files.
fn decoded_counts(v: &Value) -> BTreeMap<String, u64> {
    let mut out = BTreeMap::new();
    for m in v["messages"].as_array().expect("messages") {
        *out.entry(m["topic"].as_str().unwrap().to_owned())
            .or_default() += 1;
    }
    out
}

fn headless_cmd(args: &[&str]) -> Command {
    let mut cmd = Command::new(support::otm_sim_bin());
    cmd.current_dir(support::root()).arg("headless").args(args);
    cmd
}

/// Ctrl-C (SIGINT) and SIGTERM in a headless run: the bag is finished at the last
/// completed step (readable, metadata.yaml counting what the MCAP holds, the last cloud that
/// step's state), the diagnostics CSV has whole rows for every completed step, the final CSV is
/// written, stderr says so, and the status is 130 (SIGINT) / 143 (SIGTERM), as shells report.
/// The test waits for the runner's 40th report line before it signals.
#[test]
fn headless_interrupted_keeps_the_bag_and_the_csvs() {
    for (sig, code, name) in [
        (libc::SIGINT, 130, "SIGINT"),
        (libc::SIGTERM, 143, "SIGTERM"),
    ] {
        let dir = scratch(&format!("interrupt_{name}"));
        let (bag, diag, fin) = (dir.join("b"), dir.join("d.csv"), dir.join("f.csv"));
        let mut cmd = headless_cmd(&[
            "--scene",
            "config/scenes/bucket.yaml",
            "--until",
            "40",
            "--quiet",
            "--report-every",
            "1",
        ]);
        cmd.arg("--bag")
            .arg(&bag)
            .arg("--diagnostics-csv")
            .arg(&diag)
            .arg("--final-csv")
            .arg(&fin)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = Guarded(cmd.spawn().expect("spawn headless"));
        let out = lines_of(child.0.stdout.take().unwrap());
        let err = lines_of(child.0.stderr.take().unwrap());
        wait_for_line(&out, "step=40 ", Duration::from_secs(120));
        signal(&child, sig);
        let status = wait_bounded(&mut child, Duration::from_secs(60), "interrupted headless");
        let stderr = drain(&err).join("\n");
        assert_eq!(status.code(), Some(code), "{name}: {status}\n{stderr}");
        let said = format!("otm_sim: interrupted by {name} at t = ");
        assert!(stderr.contains(&said), "{stderr}");
        assert!(
            stderr.contains("stopped after that step; the bag is finished with ")
                && stderr.contains("the CSVs hold every completed step"),
            "{stderr}"
        );
        assert!(!stderr.contains("otm_sim: error"), "{stderr}");
        // The step it stopped at, from its message: `(step N)`.
        let step: u64 = stderr
            .split("(step ")
            .nth(1)
            .and_then(|s| s.split(')').next())
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("{stderr}"));
        assert!(step >= 40, "{step}");
        // Whole rows: the header, the initial state, one per completed step.
        let text = std::fs::read_to_string(&diag).unwrap();
        let rows: Vec<&str> = text.lines().collect();
        assert_eq!(rows.len() as u64, step + 2, "{name}");
        let columns = rows[0].split(',').count();
        assert!(columns >= 32, "{name}: {columns} columns");
        assert!(
            rows.iter().all(|r| r.split(',').count() == columns),
            "{name}"
        );
        assert!(rows.last().unwrap().split(',').nth(1) == Some(&step.to_string()[..]));
        // The final CSV: the state of that step, every MP.
        let final_rows = std::fs::read_to_string(&fin).unwrap().lines().count();
        assert!(final_rows > 1000, "{final_rows}");
        // The bag: finished, metadata.yaml present and true; its last status is that step.
        assert!(bag.join("metadata.yaml").exists());
        let v = rosbags(&bag, &dir);
        assert_eq!(
            decoded_counts(&v),
            support::metadata_counts(&v["metadata_yaml"]),
            "{name}"
        );
        let last_step = v["messages"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|m| m["topic"] == "/otm_sim/status")
            .filter_map(|m| m["value"]["step"].as_u64())
            .next_back();
        assert_eq!(
            last_step,
            Some(step),
            "{name}: the bag ends at the last step"
        );
        let clouds = v["messages"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|m| m["topic"] == "/otm_sim/material_points")
            .count();
        assert!(clouds >= 2, "{clouds}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// Every output path is checked before the first step (a missing directory refused at
/// once, with the path and the option named), not after the whole run.
#[test]
fn headless_outputs_are_checked_before_the_first_step() {
    let dir = scratch("outputs");
    for flag in ["--final-csv", "--diagnostics-csv"] {
        let start = Instant::now();
        let out = support::run_bounded(
            &mut headless_cmd(&[
                "--scene",
                "config/scenes/bucket.yaml",
                "--until",
                "1000",
                "--quiet",
                flag,
                "/nonexistent/dir/f.csv",
            ]),
            Duration::from_secs(60),
        );
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert_eq!(
            stderr.trim(),
            format!(
                "otm_sim: error: {flag} /nonexistent/dir/f.csv: the directory /nonexistent/dir \
                 does not exist"
            )
        );
        // No step ran: no report line, and far less time than 1000 s of bucket takes.
        assert!(
            out.stdout.is_empty(),
            "{}",
            String::from_utf8_lossy(&out.stdout)
        );
        assert!(start.elapsed() < Duration::from_secs(30));
    }
    // A directory where a file is wanted.
    let out = support::run_bounded(
        headless_cmd(&[
            "--scene",
            "config/scenes/bucket.yaml",
            "--until",
            "1",
            "--quiet",
        ])
        .arg("--final-csv")
        .arg(&dir),
        Duration::from_secs(60),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!(
            "--final-csv {}: is a directory, not a file",
            dir.display()
        )),
        "{stderr}"
    );
    assert!(out.stdout.is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The messages, in our words, once, with the file.
#[test]
fn refusals_are_in_our_words_once_with_the_file() {
    let dir = scratch("messages");
    let stderr_of = |args: &[&str]| {
        let out = support::run_bounded(&mut headless_cmd(args), Duration::from_secs(60));
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    // Doubled OS errors: a missing file, a directory, a device.
    for (path, why) in [
        (
            "/nonexistent/s.yaml",
            "No such file or directory (os error 2)",
        ),
        ("/tmp", "a directory (only regular files are read)"),
        (
            "/dev/null",
            "a character device (only regular files are read)",
        ),
    ] {
        let e = stderr_of(&["--scene", path, "--until", "1"]);
        assert_eq!(
            e.trim(),
            format!("otm_sim: error: {path}: cannot read: {why}")
        );
    }
    // The YAML library's policy words, translated, with the file, line and column.
    let dup = dir.join("dup.yaml");
    std::fs::write(&dup, "kappa: 1\nkappa: 2\n").unwrap();
    let e = stderr_of(&["--scene", dup.to_str().unwrap(), "--until", "1"]);
    assert!(
        e.starts_with(&format!(
            "otm_sim: error: {}: error: line 2 column 1: duplicate key 'kappa'\n",
            dup.display()
        )),
        "{e}"
    );
    assert!(e.contains(&format!("--> {}:2:1", dup.display())), "{e}");
    assert!(
        !e.contains("DuplicateKeyPolicy") && !e.contains("<input>"),
        "{e}"
    );
    let nan = dir.join("nan.yaml");
    std::fs::write(&nan, "otm_sim:\n  ros__parameters:\n    kappa: .nan\n").unwrap();
    let e = stderr_of(&[
        "--scene",
        "config/scenes/bucket.yaml",
        "--until",
        "0",
        "--ros-args",
        "--params-file",
        nan.to_str().unwrap(),
    ]);
    assert!(
        e.starts_with(&format!(
            "otm_sim: error: parameter file {}: invalid YAML: error: line 3 column 12: '.nan' is \
             not a finite number\n",
            nan.display()
        )),
        "{e}"
    );
    assert!(
        !e.contains("configured policy") && !e.contains("non-finite float"),
        "{e}"
    );
    // A scene's advection.center: the scene file and the key, not "parameter".
    let swirl = std::fs::read_to_string(support::root().join("config/scenes/swirl.yaml"))
        .unwrap()
        .replace("center: [0.5, 0.5]", "center: [0.5, 0.5, 1.0]");
    let bad = dir.join("swirl3.yaml");
    std::fs::write(&bad, swirl).unwrap();
    let e = stderr_of(&["--scene", bad.to_str().unwrap(), "--until", "1"]);
    assert_eq!(
        e.trim(),
        format!(
            "otm_sim: error: {}: advection.center: a 2-D scene takes 2 components, got [0.5, \
             0.5, 1.0]",
            bad.display()
        )
    );
    // --until below its lower bound, printed plainly.
    let e = stderr_of(&["--scene", "config/scenes/bucket.yaml", "--until", "-1"]);
    assert_eq!(
        e.trim(),
        "otm_sim: error: --until must be >= 0 (seconds of simulated time), got -1"
    );
    // --help: no command runs the node; option help without literal `\[s\]`.
    let help = support::run_bounded(
        Command::new(support::otm_sim_bin()).arg("--help"),
        Duration::from_secs(10),
    );
    let help = String::from_utf8_lossy(&help.stdout).into_owned();
    assert!(
        help.contains("Without a command, otm_sim runs the ROS 2 node"),
        "{help}"
    );
    assert!(help.contains("otm_sim [--ros-args ...]"), "{help}");
    for sub in ["headless", "replay"] {
        let h = support::run_bounded(
            Command::new(support::otm_sim_bin()).args([sub, "--help"]),
            Duration::from_secs(10),
        );
        let h = String::from_utf8_lossy(&h.stdout).into_owned();
        assert!(!h.contains("\\["), "{sub}: {h}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--params-file` named on the command line reads a pipe (`<(...)`) and `/dev/stdin`,
/// as rcl does; the value in it takes effect (here: refused with its name, which proves it was
/// read).
#[test]
fn params_files_on_the_command_line_may_be_pipes() {
    let body = "otm_sim:\n  ros__parameters:\n    kappa: -3.0\n";
    // /dev/stdin, a pipe.
    let mut child = headless_cmd(&[
        "--scene",
        "config/scenes/bucket.yaml",
        "--until",
        "0",
        "--quiet",
        "--ros-args",
        "--params-file",
        "/dev/stdin",
    ])
    .stdin(Stdio::piped())
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .expect("spawn");
    {
        use std::io::Write;
        let mut stdin = child.stdin.take().unwrap();
        stdin.write_all(body.as_bytes()).unwrap();
    }
    let mut child = Guarded(child);
    let status = wait_bounded(&mut child, Duration::from_secs(60), "headless");
    let mut err = String::new();
    child
        .0
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(err.contains("'kappa'") && !err.contains("FIFO"), "{err}");
    // Bash's process substitution `<(...)`: /dev/fd/N, a pipe.
    let script = format!(
        "exec '{}' headless --scene config/scenes/bucket.yaml --until 0 --quiet --ros-args \
         --params-file <(printf 'otm_sim:\\n  ros__parameters:\\n    kappa: 0.25\\n')",
        support::otm_sim_bin().display()
    );
    let out = support::run_bounded(
        Command::new("bash")
            .args(["-c", &script])
            .current_dir(support::root()),
        Duration::from_secs(60),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Headless, on a full disk (a 300 KiB tmpfs in a private mount namespace) the run
/// stops at once with a failed status naming the file and ENOSPC, and the bag holds what
/// metadata.yaml counts.
#[test]
fn headless_on_a_full_disk_stops_at_once_and_the_bag_tells_the_truth() {
    let dir = scratch("fulldisk");
    std::fs::create_dir_all(dir.join("full")).unwrap();
    let bag = dir.join("full/b");
    let copy = dir.join("b");
    let script = format!(
        "set -e; mount -t tmpfs -o size=300k tmpfs '{full}'; set +e; \
         '{bin}' headless --scene config/scenes/bucket.yaml --until 40 --quiet --report-every 1 \
         --bag '{bag}'; echo RC=$?; cp -r '{bag}' '{copy}'",
        full = dir.join("full").display(),
        bin = support::otm_sim_bin().display(),
        bag = bag.display(),
        copy = copy.display(),
    );
    let out = support::run_bounded(
        &mut support::in_private_mounts(&script),
        Duration::from_secs(300),
    );
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(stdout.contains("RC=1"), "{stdout}\n{stderr}");
    assert!(
        stderr.contains("otm_sim: error: the recording failed at t = ")
            && stderr.contains(&format!(
                "cannot write {}: No space left on device (os error 28); the run stopped there",
                bag.join("b_0.mcap").display()
            )),
        "{stderr}"
    );
    // At once: far from the 1195 steps to 40 s (a few snapshots fill 300 KiB).
    let steps = stdout.lines().filter(|l| l.starts_with("t=")).count();
    assert!(steps < 300, "{steps} report lines: it did not stop at once");
    let v = rosbags(&copy, &dir);
    let held = decoded_counts(&v);
    assert_eq!(
        held,
        support::metadata_counts(&v["metadata_yaml"]),
        "metadata.yaml counts what the MCAP holds"
    );
    assert!(held.values().all(|&n| n >= 1), "{held:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The node on `domain` recording under `dir`, stderr piped.
fn node_cmd(domain: u16, dir: &Path, extra: &[&str]) -> Command {
    let scene = support::root().join("config/scenes/expanding_sphere_coarse.yaml");
    let mut cmd = Command::new(support::otm_sim_bin());
    cmd.current_dir(support::root())
        .arg("--ros-args")
        .arg("-p")
        .arg(format!("scene:={}", scene.display()))
        .args(["-p", "rate_hz:=20.0", "-p", "real_time_factor:=0.01"])
        .arg("-p")
        .arg(format!("recording.directory:={}", dir.display()))
        .args(extra)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    cmd
}

/// The node: a bag name already taken (a restart within the same second) gets the
/// suffix `_1`, never a run without the bag; a recording directory that cannot be made stops
/// the node at once with a failed status.
#[test]
fn node_bags_are_unique_and_a_missing_bag_is_loud() {
    require_isolated_netns();
    let dir = scratch("unique");
    // Every name the node could pick in the next minute is taken (not empty: a bag there).
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs();
    for s in now..now + 60 {
        let name = Command::new("date")
            .args(["-u", "+%Y_%m_%d-%H_%M_%S", "-d", &format!("@{s}")])
            .output()
            .unwrap();
        let name = String::from_utf8(name.stdout).unwrap();
        let taken = dir.join(format!("otm_sim_{}", name.trim()));
        std::fs::create_dir_all(&taken).unwrap();
        std::fs::write(taken.join("metadata.yaml"), "taken\n").unwrap();
    }
    let domain = support::domain();
    let mut node = Guarded(node_cmd(domain, &dir, &[]).spawn().expect("spawn node"));
    let err = lines_of(node.0.stderr.take().unwrap());
    wait_for_line(
        &err,
        &format!("started on DDS domain {domain}"),
        Duration::from_secs(60),
    );
    signal(&node, libc::SIGINT);
    let status = wait_bounded(&mut node, Duration::from_secs(30), "node after SIGINT");
    let log = drain(&err).join("\n");
    assert!(status.success(), "{status}\n{log}");
    let suffixed: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().ends_with("_1"))
        .collect();
    assert_eq!(suffixed.len(), 1, "{log}");
    let v = rosbags(&suffixed[0], &dir);
    assert_eq!(
        decoded_counts(&v),
        support::metadata_counts(&v["metadata_yaml"])
    );
    assert!(decoded_counts(&v)["/rosout"] >= 1);

    // A directory that cannot be made (under a regular file): refused before the node runs.
    let blocker = dir.join("a_file");
    std::fs::write(&blocker, "x").unwrap();
    let mut cmd = node_cmd(support::domain(), &blocker.join("bags"), &[]);
    let out = support::run_bounded(&mut cmd, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "otm_sim: error: cannot create the bag directory {}",
            blocker.join("bags").display()
        )),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The node: a full disk is reported at once, the bag keeps what metadata.yaml counts,
/// and the node's exit status says the recording failed.
#[test]
fn node_on_a_full_disk_exits_failed_with_a_true_bag() {
    require_isolated_netns();
    let dir = scratch("nodefull");
    std::fs::create_dir_all(dir.join("full")).unwrap();
    let scene = support::root().join("config/scenes/bucket.yaml");
    // The node runs until its recorder reports the failure (a line on stderr), then SIGINT.
    let script = format!(
        "set -e; mount -t tmpfs -o size=300k tmpfs '{full}'; set +e; \
         '{bin}' --ros-args -p scene:={scene} -p recording.directory:='{full}' 2>'{log}' & \
         pid=$!; for i in $(seq 600); do grep -q 'recorder stopped' '{log}' && break; \
         kill -0 $pid 2>/dev/null || break; sleep 0.1; done; kill -INT $pid; wait $pid; \
         echo RC=$?; cp -r '{full}'/otm_sim_* '{dir}/'",
        full = dir.join("full").display(),
        bin = support::otm_sim_bin().display(),
        scene = scene.display(),
        log = dir.join("node.log").display(),
        dir = dir.display(),
    );
    let out = support::run_bounded(
        support::in_private_mounts(&script).env("ROS_DOMAIN_ID", support::domain().to_string()),
        Duration::from_secs(120),
    );
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let log = std::fs::read_to_string(dir.join("node.log")).unwrap_or_default();
    assert!(
        log.contains("[ERROR]") && log.contains("No space left on device (os error 28)"),
        "{log}"
    );
    assert!(stdout.contains("RC=1"), "{stdout}\n{log}");
    assert!(
        log.contains("otm_sim: error: the recording failed: "),
        "{log}"
    );
    let bag = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("otm_sim_")
        })
        .unwrap_or_else(|| panic!("no bag copied\n{stdout}\n{log}"));
    let v = rosbags(&bag, &dir);
    assert_eq!(
        decoded_counts(&v),
        support::metadata_counts(&v["metadata_yaml"]),
        "metadata.yaml counts what the MCAP holds"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A maximum bag size and duration split the bag into `<name>_0.mcap`, `<name>_1.mcap`,
/// ..., every file a complete MCAP (indexed read with its summary), all listed in
/// metadata.yaml's `relative_file_paths` and `files`, the whole read back by rosbags; the
/// headless flag and the `recording.*` parameter alike.
#[test]
fn bags_split_by_size_and_duration_read_back_whole() {
    let dir = scratch("split");
    for (name, args) in [
        ("by_size", vec!["--max-bag-size", "300000"]),
        (
            "by_duration",
            vec!["--ros-args", "-p", "recording.max_bag_duration:=1"],
        ),
    ] {
        let bag = dir.join(name);
        let mut cmd = headless_cmd(&[
            "--scene",
            "config/scenes/bucket.yaml",
            "--until",
            "4",
            "--quiet",
        ]);
        cmd.arg("--bag").arg(&bag);
        // The flag before --ros-args (which takes the rest).
        cmd.args(&args);
        let out = support::run_bounded(&mut cmd, Duration::from_secs(120));
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v = rosbags(&bag, &dir);
        let info = &v["metadata_yaml"]["rosbag2_bagfile_information"];
        let paths: Vec<String> = info["relative_file_paths"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p.as_str().unwrap().to_owned())
            .collect();
        let expected: Vec<String> = (0..paths.len())
            .map(|k| format!("{name}_{k}.mcap"))
            .collect();
        assert_eq!(paths, expected);
        // 4 s of log time split at 1 s: 4 or 5 files; 101 clouds of ~50 KB at 300 kB: many.
        assert!(paths.len() >= 4, "{name}: {paths:?}");
        let mut on_disk: Vec<String> = std::fs::read_dir(&bag)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".mcap"))
            .collect();
        on_disk.sort();
        let mut listed = paths.clone();
        listed.sort();
        assert_eq!(on_disk, listed);
        let files = info["files"].as_array().unwrap();
        assert_eq!(files.len(), paths.len());
        // Every file complete: the indexed reader (summary, statistics) reads it whole.
        let targets: Vec<String> = paths
            .iter()
            .map(|p| bag.join(p).display().to_string())
            .collect();
        let out_file = dir.join(format!("{name}_mcap.json"));
        let mut margs = vec!["--out", out_file.to_str().unwrap()];
        margs.extend(targets.iter().map(String::as_str));
        let out = support::run_python("bag_mcap.py", &margs, Duration::from_secs(300));
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let per_file: Value = serde_json::from_slice(&std::fs::read(&out_file).unwrap()).unwrap();
        let mut total = 0;
        for (k, f) in per_file.as_array().unwrap().iter().enumerate() {
            let n = f["messages"].as_array().unwrap().len() as u64;
            assert_eq!(
                Some(n),
                f["summary_message_count"].as_u64(),
                "{name} file {k}"
            );
            assert_eq!(
                Some(n),
                files[k]["message_count"].as_u64(),
                "{name} file {k}"
            );
            total += n;
        }
        assert_eq!(Some(total), info["message_count"].as_u64());
        assert_eq!(total, v["messages"].as_array().unwrap().len() as u64);
        assert_eq!(
            decoded_counts(&v),
            support::metadata_counts(&v["metadata_yaml"])
        );
        if name == "by_size" {
            for p in &paths {
                let len = std::fs::metadata(bag.join(p)).unwrap().len();
                assert!(len <= 300_000 + 100_000, "{p}: {len} bytes");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A reliable subscriber that is waiting before `otm_sim replay` starts gets every
/// message of the bag (replay waits for discovery), and replay reports 0 unconfirmed.
#[test]
fn replay_waits_for_a_subscriber_that_is_already_there() {
    require_isolated_netns();
    let dir = scratch("replay_wait");
    let bag = dir.join("run");
    let out = support::run_bounded(
        headless_cmd(&[
            "--scene",
            "config/scenes/expanding_sphere_coarse.yaml",
            "--until",
            "0.1",
            "--snapshot-every",
            "0.005",
            "--quiet",
        ])
        .arg("--bag")
        .arg(&bag),
        Duration::from_secs(60),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = rosbags(&bag, &dir);
    let counts = decoded_counts(&v);
    let points = counts["/otm_sim/material_points"];
    let status = counts["/otm_sim/status"];
    let sub_out = dir.join("sub.json");
    let domain = support::domain().to_string();
    let mut sub = Guarded(
        Command::new(support::python())
            .arg(support::root().join("tests/python/replay_sub.py"))
            .args(["--out", sub_out.to_str().unwrap(), "--timeout", "60"])
            .arg(format!("/otm_sim/material_points={points}"))
            .arg(format!("/otm_sim/status={status}"))
            .arg("/clock=0")
            .arg("/diagnostics=0")
            .env("ROS_DOMAIN_ID", &domain)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn replay_sub.py"),
    );
    // Replay waits (up to 60 s here) until every topic has a reader: the subscriber's start-up
    // time does not matter.
    let out = support::run_bounded(
        Command::new(support::otm_sim_bin())
            .arg("replay")
            .arg(&bag)
            .args(["--wait-for-readers", "60", "--delay", "0.2"])
            .env("ROS_DOMAIN_ID", &domain),
        Duration::from_secs(120),
    );
    let replay_log = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{replay_log}");
    let st = wait_bounded(&mut sub, Duration::from_secs(60), "replay_sub.py");
    let mut sub_err = String::new();
    let _ = sub.0.stderr.take().unwrap().read_to_string(&mut sub_err);
    assert!(st.success(), "subscriber: {sub_err}\nreplay: {replay_log}");
    let got: Value = serde_json::from_slice(&std::fs::read(&sub_out).unwrap()).unwrap();
    assert_eq!(
        got["received"]["/otm_sim/material_points"]
            .as_array()
            .unwrap()
            .len() as u64,
        points,
        "{replay_log}"
    );
    assert_eq!(
        got["received"]["/otm_sim/status"].as_array().unwrap().len() as u64,
        status
    );
    assert!(
        replay_log.contains(", 0 failed, 0 unconfirmed"),
        "{replay_log}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A `-r` rule that matches none of the node's names (bash's expansion of an unquoted
/// `~/material_points:=/cloud`) is warned about on stderr and on /rosout (the bag records it).
#[test]
fn a_remap_rule_that_matches_nothing_is_warned_about() {
    require_isolated_netns();
    let dir = scratch("remap");
    let mut node = Guarded(
        node_cmd(
            support::domain(),
            &dir,
            &["-r", "/root/material_points:=/cloud"],
        )
        .spawn()
        .expect("spawn node"),
    );
    let err = lines_of(node.0.stderr.take().unwrap());
    let seen = wait_for_line(&err, "matches none", Duration::from_secs(60));
    signal(&node, libc::SIGINT);
    let status = wait_bounded(&mut node, Duration::from_secs(30), "node after SIGINT");
    assert!(status.success());
    let line = seen.last().unwrap();
    assert!(line.starts_with("[WARN]"), "{line}");
    assert!(
        line.contains(
            "remap rule /root/material_points:=/cloud matches none of this node's names \
             (/otm_sim/material_points, "
        ) && line.contains("it has no effect"),
        "{line}"
    );
    let bag = std::fs::read_dir(&dir)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let v = rosbags(&bag, &dir);
    let warned = v["messages"].as_array().unwrap().iter().any(|m| {
        m["topic"] == "/rosout"
            && m["value"]["level"] == 30
            && m["value"]["msg"]
                .as_str()
                .is_some_and(|s| s.contains("matches none of this node's names"))
    });
    assert!(warned, "no WARN on /rosout");
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIGINT as early as the node's process can be observed (right after spawn, then a
/// few milliseconds later, in a bounded loop) leaves either no bag or a finished, readable one,
/// never a 0-byte or unreadable MCAP.
#[test]
fn an_early_signal_leaves_no_broken_bag() {
    require_isolated_netns();
    let dir = scratch("early");
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut bags = 0;
    for k in 0..25u64 {
        if Instant::now() > deadline {
            break;
        }
        let sub = dir.join(format!("try{k}"));
        std::fs::create_dir_all(&sub).unwrap();
        let mut cmd = node_cmd(support::domain(), &sub, &[]);
        cmd.stderr(Stdio::null());
        let mut node = Guarded(cmd.spawn().expect("spawn node"));
        // 0, 4, 8, ... ms after spawn: the variation of the try, not a synchronisation.
        let at = Instant::now() + Duration::from_millis(4 * k);
        while Instant::now() < at {
            std::hint::spin_loop();
        }
        signal(&node, libc::SIGINT);
        wait_bounded(
            &mut node,
            Duration::from_secs(30),
            "node after an early SIGINT",
        );
        for bag in std::fs::read_dir(&sub).unwrap() {
            let bag = bag.unwrap().path();
            bags += 1;
            let name = bag.file_name().unwrap().to_string_lossy().into_owned();
            let mcap = bag.join(format!("{name}_0.mcap"));
            let len = std::fs::metadata(&mcap).map(|m| m.len()).unwrap_or(0);
            assert!(len > 8, "try {k}: {} has {len} bytes", mcap.display());
            assert!(
                bag.join("metadata.yaml").exists(),
                "try {k}: no metadata.yaml"
            );
            let reader =
                otm_sim::recorder::BagReader::open(&bag).unwrap_or_else(|e| panic!("try {k}: {e}"));
            for m in reader.messages() {
                m.unwrap_or_else(|e| panic!("try {k}: {e}"));
            }
        }
    }
    assert!(bags > 0, "no try reached the bag");
    let _ = std::fs::remove_dir_all(&dir);
}
