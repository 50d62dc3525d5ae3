//! The README's shell lines, run as pasted: every line of its ```bash blocks (and any indented
//! command line outside a fence) must be one of [`LINES`], and each is run by bash exactly as
//! written, in a scratch directory that holds the repository's `config/` (the README's commands
//! are run from the repository root).
//!
//! `cargo run --release [-- ARGS]` is run as the binary it builds (`target/release/otm_sim ARGS`,
//! built by `tests/run_all.sh` before the tests): a `cargo` shell function in front of the line
//! execs it, so bash still parses and expands every argument of the line as a terminal would.
//! Any other `cargo` command in a line fails the test.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use crate::support::{self, require_isolated_netns};

/// How a README line is checked.
enum Check {
    /// Runs to completion within `secs`, exits 0 and leaves these paths (relative to the
    /// scratch directory).
    Finishes {
        secs: u64,
        creates: &'static [&'static str],
    },
    /// A node: started, its first line on stderr and the first chunk of its bag awaited (60 s at
    /// most each), then stopped with SIGINT by its PID; it exits 0 and its bag
    /// (`bags/*/metadata.yaml`) lists these topics.
    Node { topics: &'static [&'static str] },
    /// Not run, for the reason given; checked with `bash -n` only.
    NotRun(&'static str),
}

/// Every shell line of the README, in its order, with its check.
const LINES: &[(&str, Check)] = &[
    (
        "cargo run --release",
        Check::Node {
            topics: &[
                "/otm_sim/material_points",
                "/otm_sim/status",
                "/diagnostics",
                "/clock",
            ],
        },
    ),
    (
        "./tests/run_all.sh",
        Check::NotRun("the test command itself: it runs this test"),
    ),
    (
        "cargo run --release -- --ros-args -r '~/material_points:=/cloud' -r /diagnostics:=/diag \
         -r 'otm_sim:~/status:=/sim/status'",
        // The remapped names in the bag: unquoted, bash expands `~/material_points` to
        // `$HOME/material_points` and the cloud stays on /otm_sim/material_points.
        Check::Node {
            topics: &["/cloud", "/diag", "/sim/status", "/clock"],
        },
    ),
    (
        "ros2 param set /otm_sim kappa 0.01",
        Check::NotRun(
            "needs the ros2 CLI (ros2cli is not on PyPI; target/rosenv has rclpy only); \
             tests/integration/ros_rclpy.rs makes the same call from rclpy",
        ),
    ),
    (
        "ros2 topic echo /otm_sim/status",
        Check::NotRun(
            "needs the ros2 CLI (ros2cli is not on PyPI; target/rosenv has rclpy only); \
             the README's rclpy snippet subscribes to the same topic in \
             ros_rclpy::readme_rclpy_snippets_run_verbatim",
        ),
    ),
    (
        "cargo run --release -- headless --scene config/scenes/expanding_sphere_medium.yaml \
         --until 0.5 --bag sphere_bag --diagnostics-csv sphere.csv --final-csv final.csv \
         --ros-args -p kappa:=0.5 -p solver.scheme:=lumped_floor",
        Check::Finishes {
            secs: 120,
            creates: &["sphere_bag/metadata.yaml", "sphere.csv", "final.csv"],
        },
    ),
    (
        // The bag of the line above.
        "cargo run --release -- replay sphere_bag --rate 2.0",
        Check::Finishes {
            secs: 120,
            creates: &[],
        },
    ),
];

/// The README's shell lines: each line of a ```bash / ```sh / ```shell / ```console fence and
/// each line indented by four spaces outside a fence, with `\`-continued lines joined.
fn shell_lines(readme: &str) -> Vec<String> {
    let mut lines = Vec::new();
    let mut fence: Option<bool> = None; // Some(is a shell fence) inside a fence
    let mut pending = String::new();
    for raw in readme.lines() {
        if let Some(info) = raw.trim_start().strip_prefix("```") {
            fence = match fence {
                Some(_) => None,
                None => Some(matches!(info.trim(), "bash" | "sh" | "shell" | "console")),
            };
            continue;
        }
        let line = match fence {
            Some(true) => raw.trim(),
            Some(false) => continue,
            None => match raw.strip_prefix("    ") {
                Some(l) if !l.trim().is_empty() => l.trim(),
                _ => continue,
            },
        };
        if line.is_empty() || (line.starts_with('#') && pending.is_empty()) {
            continue;
        }
        let line = line.strip_prefix("$ ").unwrap_or(line);
        match line.strip_suffix('\\') {
            Some(head) => {
                pending.push_str(head.trim_end());
                pending.push(' ');
            }
            None => {
                pending.push_str(line);
                lines.push(std::mem::take(&mut pending));
            }
        }
    }
    assert!(pending.is_empty(), "README ends inside a continued line");
    lines
}

/// `cargo run --release [-- ARGS]` as the binary it builds; nothing else of cargo.
fn prelude() -> String {
    format!(
        r#"cargo() {{
  if [[ ${{1-}} == run && ${{2-}} == --release ]]; then
    shift 2; [[ ${{1-}} == -- ]] && shift
    exec '{}' "$@"
  fi
  echo "readme test: unexpected cargo command: cargo $*" >&2; return 127
}}
"#,
        support::otm_sim_bin().display()
    )
}

fn bash(line: &str, dir: &Path) -> Command {
    let mut cmd = Command::new("bash");
    cmd.arg("-c")
        .arg(format!("{}{line}", prelude()))
        .current_dir(dir)
        .env("ROS_DOMAIN_ID", support::domain().to_string())
        .stdin(Stdio::null());
    cmd
}

fn bag_metadata(dir: &Path) -> Option<String> {
    let bags = std::fs::read_dir(dir.join("bags")).ok()?;
    let mut found = bags
        .filter_map(Result::ok)
        .map(|e| e.path().join("metadata.yaml"))
        .filter(|p| p.is_file());
    let first = found.next()?;
    assert!(found.next().is_none(), "more than one bag in {dir:?}/bags");
    std::fs::read_to_string(first).ok()
}

/// The size of the largest MCAP file under `dir/bags/*/`.
fn mcap_bytes(dir: &Path) -> u64 {
    let Ok(bags) = std::fs::read_dir(dir.join("bags")) else {
        return 0;
    };
    bags.filter_map(Result::ok)
        .filter_map(|b| std::fs::read_dir(b.path()).ok())
        .flatten()
        .filter_map(Result::ok)
        .filter(|f| f.path().extension().is_some_and(|e| e == "mcap"))
        .filter_map(|f| f.metadata().ok().map(|m| m.len()))
        .max()
        .unwrap_or(0)
}

fn run_node(line: &str, dir: &Path, topics: &[&str]) {
    let _ = std::fs::remove_dir_all(dir.join("bags"));
    let mut child = support::Guarded(
        bash(line, dir)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn bash"),
    );
    let (tx, rx) = mpsc::channel();
    let stderr = child.0.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut all = Vec::new();
        for l in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(l.clone());
            all.push(l);
        }
        all
    });
    let first = rx.recv_timeout(Duration::from_secs(60));
    assert!(first.is_ok(), "`{line}`: no output within 60 s");
    // Stopped once its bag holds a first chunk of messages (the file is more than the MCAP
    // header), so the topics it lists are the ones the node published on.
    let deadline = Instant::now() + Duration::from_secs(60);
    while mcap_bytes(dir) <= 1024 {
        assert!(
            Instant::now() < deadline && child.0.try_wait().expect("try_wait").is_none(),
            "`{line}`: no chunk recorded within 60 s (or the node exited)"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let pid = child.0.id().to_string();
    let kill = support::run_bounded(
        Command::new("kill").args(["-INT", &pid]),
        Duration::from_secs(5),
    );
    assert!(kill.status.success(), "kill -INT {pid}: {kill:?}");
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = child.0.try_wait().expect("try_wait") {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "`{line}`: still running 30 s after SIGINT"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let log = reader.join().unwrap().join("\n");
    assert!(status.success(), "`{line}`: {status} after SIGINT\n{log}");
    let meta = bag_metadata(dir).unwrap_or_else(|| panic!("`{line}`: no bag metadata\n{log}"));
    for t in topics {
        assert!(
            meta.lines().any(|l| l.trim() == format!("name: {t}")),
            "`{line}`: the bag has no topic {t}\n{meta}\n{log}"
        );
    }
}

fn run_to_end(line: &str, dir: &Path, secs: u64, creates: &[&str]) {
    let out = support::run_bounded(&mut bash(line, dir), Duration::from_secs(secs));
    let log = || {
        format!(
            "stdout:\n{}\nstderr:\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    };
    assert!(out.status.success(), "`{line}`: {}\n{}", out.status, log());
    for p in creates {
        assert!(dir.join(p).exists(), "`{line}` left no {p}\n{}", log());
    }
}

/// Every shell line of the README is known here, and each one works as pasted.
#[test]
fn readme_shell_lines_run_as_pasted() {
    require_isolated_netns();
    let readme = std::fs::read_to_string(support::root().join("README.md")).unwrap();
    let found = shell_lines(&readme);
    let known: Vec<&str> = LINES.iter().map(|(l, _)| *l).collect();
    for l in &found {
        assert!(
            known.contains(&l.as_str()),
            "a README shell line this test does not know (add it to readme::LINES with how \
             to check it; output belongs in a ```text block): {l}"
        );
    }
    for l in &known {
        assert!(
            found.iter().any(|f| f == l),
            "readme::LINES has a line the README no longer has: {l}"
        );
    }
    assert_eq!(found.len(), known.len(), "a README line twice: {found:?}");

    let dir: PathBuf = std::env::temp_dir().join(format!("otm_readme_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::os::unix::fs::symlink(support::root().join("config"), dir.join("config")).unwrap();
    for (line, check) in LINES {
        let syntax = support::run_bounded(
            Command::new("bash").args(["-n", "-c", line]),
            Duration::from_secs(10),
        );
        assert!(syntax.status.success(), "bash -n `{line}`: {syntax:?}");
        match check {
            Check::Finishes { secs, creates } => run_to_end(line, &dir, *secs, creates),
            Check::Node { topics } => run_node(line, &dir, topics),
            Check::NotRun(reason) => {
                assert!(!reason.is_empty());
                if let Some(script) = line.strip_prefix("./").and_then(|l| l.split(' ').next()) {
                    let s = support::run_bounded(
                        Command::new("bash")
                            .arg("-n")
                            .arg(support::root().join(script)),
                        Duration::from_secs(10),
                    );
                    assert!(s.status.success(), "bash -n {script}: {s:?}");
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The extractor finds fenced and indented lines, joins continued ones and skips other fences:
/// without it a README line could escape the test above.
#[test]
fn the_readme_extractor_sees_every_kind_of_shell_line() {
    let md = "text\n\n```bash\n# a comment\ncargo run --release -- a \\\n    b\n```\n\n\
              ```python\nprint(1)\n```\n\n    $ otm_sim --help\n\n```text\nout\n```\n";
    assert_eq!(
        shell_lines(md),
        ["cargo run --release -- a b", "otm_sim --help"]
    );
}
