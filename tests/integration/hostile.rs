//! The node against hostile and careless peers (Cyclone DDS Python, the rmw_cyclonedds
//! wire layout: tests/python/hostile_peer.py). Every test opens DDS, so each first calls
//! `require_isolated_netns()` and uses its own ROS domain (`support::domain`).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use otm_sim::ros::tick_loop::{Physics, SimError, Simulation, Snapshot, StepReport};
use serde_json::{Value, json};

use crate::support::{self, require_isolated_netns};

/// A simulation whose ticks cost `cost` of wall time each (a model of the solver's work, not a
/// synchronisation), reporting the kappa it was given.
struct Slow {
    t: f64,
    kappa: f64,
    steps: u64,
    cost: Duration,
}

impl Simulation for Slow {
    fn advance(&mut self, duration: f64) -> Result<u32, SimError> {
        std::thread::sleep(self.cost);
        self.t += duration;
        self.steps += 1;
        Ok(1)
    }
    fn summary(&self) -> StepReport {
        support::step_report(self.t, self.steps, self.kappa, 4, 2)
    }
    fn snapshot(&self) -> Snapshot {
        Snapshot {
            time: self.t,
            points: vec![[0.0; 3]; 4],
            nodes: vec![[0.0; 3]; 4],
            densities: vec![1.0; 4],
            volumes: vec![1.0; 4],
            masses: vec![1.0; 4],
        }
    }
    fn apply(&mut self, p: &Physics) -> Result<(), SimError> {
        self.kappa = p.kappa;
        Ok(())
    }
    fn reset(&mut self) {
        self.t = 0.0;
        self.steps = 0;
    }
}

/// The node driving [`Slow`] at 20 Hz, each tick costing `cost`.
fn slow(cost: Duration) -> support::NodeBuilder {
    support::node(Slow {
        t: 0.0,
        kappa: 0.0,
        steps: 0,
        cost,
    })
    .p("rate_hz:=20.0")
}

/// The node as the binary prepares it (scene loader included) on `scene`, paced slowly.
fn prepared(scene: &Path) -> support::NodeBuilder {
    support::scene_node(&scene.display().to_string()).p("real_time_factor:=0.001")
}

fn peer(domain: u16, args: &[&str], limit: Duration) -> Value {
    support::peer("hostile_peer.py", domain, args, limit)
}

/// The replies of a sequence of calls (each must be answered within `timeout` seconds overall).
fn calls(domain: u16, ops: Value, timeout: u64) -> Vec<Value> {
    let ops = ops.to_string();
    let t = timeout.to_string();
    let v = peer(
        domain,
        &["calls", "--ops", &ops, "--timeout", &t],
        Duration::from_secs(timeout + 30),
    );
    v.as_array()
        .expect("a list")
        .iter()
        .map(|r| r["reply"].clone())
        .collect()
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("otm_hostile_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `~/load_scene` of a FIFO, a device, a file over the size limit, a protected
/// file, a non-scene file, and a 70,000-character path: each is answered at once with an error
/// that names the problem and quotes nothing of the file; the node keeps ticking; a real scene
/// in an allowed directory still loads. (On main: the FIFO froze the node, /dev/zero ate
/// memory, /etc/shadow's first lines came back in the message, the long path's reply never
/// arrived.)
#[test]
#[allow(unsafe_code)] // test FFI: mkfifo
fn load_scene_refuses_what_is_not_a_scene_file() {
    require_isolated_netns();
    let domain = support::domain();
    let dir = temp_dir("load");
    let scenes = support::root().join("config/scenes");
    let start = dir.join("start.yaml");
    std::fs::copy(scenes.join("disc_2d.yaml"), &start).unwrap();
    let fifo = dir.join("fifo.yaml");
    let c = std::ffi::CString::new(fifo.as_os_str().as_encoded_bytes()).unwrap();
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let big = dir.join("big.yaml");
    let f = std::fs::File::create(&big).unwrap();
    f.set_len(otm_sim::config::scene_file::MAX_SCENE_BYTES + 1)
        .unwrap();
    let secret = "root:$6$TOPSECRETHASH$x:19000:0:99999:7:::";
    let shadow = dir.join("shadow.yaml");
    std::fs::write(&shadow, format!("{secret}\nbin:*:19000:0:99999:7:::\n")).unwrap();
    let notes = dir.join("notes.txt");
    std::fs::write(&notes, format!("{secret}\n")).unwrap();
    let outside = temp_dir("load_outside").join("elsewhere.yaml");
    std::fs::copy(scenes.join("disc_2d.yaml"), &outside).unwrap();
    let s = |p: &Path| p.display().to_string();

    let _node = prepared(&start).p("recording.enabled:=false").start(domain);
    let r = calls(
        domain,
        json!([
            ["load", s(&fifo)],
            ["load", "/dev/zero"],
            ["load", s(&big)],
            ["load", s(&shadow)],
            ["load", "/etc/shadow"],
            ["load", s(&notes)],
            ["load", s(&outside)],
            ["load", "x*70000"],
            ["get_state"],
            ["load", s(&scenes.join("annulus_2d.yaml"))],
            ["get", ["scene"]],
        ]),
        60,
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(outside.parent().unwrap());
    let msg = |i: usize| -> String {
        assert_eq!(r[i]["success"], false, "{i}: {:?}", r[i]);
        let m = r[i]["message"].as_str().unwrap().to_owned();
        assert!(!m.contains("TOPSECRET") && !m.contains("bin:"), "{i}: {m}");
        m
    };
    assert!(msg(0).contains("a FIFO"), "{}", msg(0));
    assert!(
        msg(1).contains("not a scene file in an allowed"),
        "{}",
        msg(1)
    );
    assert!(msg(2).contains("above the limit"), "{}", msg(2));
    assert!(msg(3).contains("not a valid scene file"), "{}", msg(3));
    for i in [4, 5, 6, 7] {
        assert!(
            msg(i).contains("not a scene file in an allowed"),
            "{}",
            msg(i)
        );
    }
    assert!(msg(7).len() < 2000 && msg(7).contains("70005 characters"));
    assert_eq!(r[8]["result"], 1, "{:?}", r[8]);
    assert_eq!(r[9]["success"], true, "{:?}", r[9]);
    assert!(r[10][0].as_str().unwrap().ends_with("annulus_2d.yaml"));
}

/// A StepSimulation of 2^64 - 1 steps is refused; one of 60 slow ticks (3 s)
/// does not hold up a parameter set, and SetSimulationState(PAUSED) stops it (the step
/// answers OPERATION_FAILED with how far it got); pausing a STOPPED simulation is an
/// INCORRECT_TRANSITION; reset scopes other than ALL are FEATURE_UNSUPPORTED.
#[test]
fn long_steps_do_not_block_and_transitions_follow_simulation_interfaces() {
    let (domain, _node) = slow(Duration::from_millis(50)).start_isolated();
    let r = calls(
        domain,
        json!([
            ["set_state", 2],
            ["step", u64::MAX],
            ["send_step", 60],
            ["set", "kappa", 0.01],
            ["get", ["kappa"]],
            ["set_state", 2],
            ["wait_step"],
            ["step", 2],
            ["reset", 1],
            ["reset", 4],
            ["reset", 255],
            ["reset", 0],
            ["set_state", 0],
            ["set_state", 2],
            ["get_state"],
        ]),
        60,
    );
    assert_eq!(r[0]["result"], 1, "{r:?}");
    assert_eq!(r[1]["result"], 4, "{:?}", r[1]);
    assert!(r[1]["message"].as_str().unwrap().contains("[1, 100000]"));
    assert_eq!(r[3]["successful"], true, "{:?}", r[3]);
    assert_eq!(r[4], json!([0.01]));
    // The pause was taken while the 60 ticks ran; it stopped them.
    assert_eq!(r[5]["result"], 1, "{:?}", r[5]);
    assert_eq!(r[6]["result"], 4, "{:?}", r[6]);
    let m = r[6]["message"].as_str().unwrap();
    let done: u64 = m
        .split(" after ")
        .nth(1)
        .and_then(|x| x.split(' ').next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("{m}"));
    assert!(done < 60 && m.contains("of 60 steps"), "{m}");
    assert_eq!(r[7]["result"], 1, "{:?}", r[7]);
    // FEATURE_UNSUPPORTED = 0.
    assert_eq!(r[8]["result"], 0, "{:?}", r[8]);
    assert_eq!(r[9]["result"], 0, "{:?}", r[9]);
    assert_eq!(r[10]["result"], 1);
    assert_eq!(r[11]["result"], 1);
    assert_eq!(r[12]["result"], 1);
    // INCORRECT_TRANSITION = 103.
    assert_eq!(r[13]["result"], 103, "{:?}", r[13]);
    assert_eq!(r[14]["state"], 0);
}

/// A reply of ~78 KB (get_parameters of 1,500 names) arrives, and the same client's
/// next call too (on main neither did: Cyclone dropped the fragmented reply as malformed).
#[test]
fn large_replies_arrive() {
    let (domain, _node) = slow(Duration::ZERO).start_isolated();
    let r = calls(
        domain,
        json!([
            ["get_many", 1500],
            ["get_many", 4000],
            ["get", ["frame_id"]]
        ]),
        60,
    );
    assert_eq!(r[0]["count"], 1500, "{:?}", r[0]);
    assert_eq!(r[0]["distinct"], json!(["world"]));
    assert_eq!(r[1]["count"], 4000);
    assert_eq!(r[2], json!(["world"]));
}

/// Five late subscribers of /rosout (transient local), one after the other, each get
/// every line the node logged (on main the 4th and 5th got only the last one: ros2-client's
/// writer kept one line).
#[test]
fn late_rosout_subscribers_get_the_history() {
    let (domain, _node) = slow(Duration::ZERO).start_isolated();
    // 8 rejected sets: 8 WARN lines (within the rate limit's burst), after the start line.
    let sets: Vec<Value> = (0..8)
        .map(|i| json!(["set", "kappa", -1.0 - i as f64]))
        .collect();
    let r = calls(domain, Value::Array(sets), 30);
    assert!(r.iter().all(|x| x["successful"] == false));
    let subs = peer(
        domain,
        &[
            "rosout",
            "--subscribers",
            "5",
            "--min",
            "9",
            "--timeout",
            "60",
        ],
        Duration::from_secs(90),
    );
    for (i, s) in subs.as_array().unwrap().iter().enumerate() {
        assert!(
            s["count"].as_u64().unwrap() >= 9,
            "subscriber {i}: {s} (all: {subs})"
        );
        assert!(s["first"][0].as_str().unwrap().contains("started"), "{s}");
    }
}

/// A node whose recording directory cannot be created refuses to
/// start, naming the directory (it ran on without a bag, which a restart loop never noticed);
/// tests/integration/robust.rs runs the binary for its exit status. A recorder that fails later
/// (a full disk) is still reported at once on /rosout (robust.rs, the node on a full tmpfs).
#[test]
fn a_recorder_that_cannot_record_says_so_at_once() {
    let dir = temp_dir("readonly");
    // A regular file where the directory should be: no user (not even root) can create a
    // directory under it.
    let blocker = dir.join("not_a_dir");
    std::fs::write(&blocker, "x").unwrap();
    let scene = support::root().join("config/scenes/disc_2d.yaml");
    let args = [
        "--ros-args".to_string(),
        "-p".into(),
        format!("scene:={}", scene.display()),
        "-p".into(),
        "recording.enabled:=true".into(),
        "-p".into(),
        format!("recording.directory:={}", blocker.join("bags").display()),
    ];
    let (ros, _) = otm_sim::config::ros_args::RosArgs::split(args).expect("ROS args");
    let p = otm_sim::ros::launch::prepare(&ros, None).expect("prepare");
    let e = otm_sim::app::node_recording::tap_for(&p.setup)
        .err()
        .expect("the recorder is refused");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        e.to_string().starts_with(&format!(
            "cannot create the bag directory {}: ",
            blocker.join("bags").display()
        )),
        "{e}"
    );
}

/// A headless bag written into a "full disk" (RLIMIT_FSIZE of 2 MB with SIGXFSZ
/// ignored, so writes past it fail with EFBIG as on a full file system) ends as a readable bag:
/// the MCAP is cut back to its last closed chunk, the messages written since are appended as
/// far as they fit, and it is ended with a footer; metadata.yaml counts exactly the messages in
/// it; no temporary file is left. (On main the MCAP had no
/// footer: the reader failed on the torn chunk.)
#[test]
#[allow(unsafe_code)] // test FFI: setrlimit in pre_exec
fn a_bag_on_a_full_disk_stays_readable() {
    use std::os::unix::process::CommandExt;
    let dir = temp_dir("fulldisk");
    let bag = dir.join("bag");
    let mut cmd = Command::new(support::otm_sim_bin());
    cmd.args(["headless", "--scene"])
        .arg(support::root().join("config/scenes/disc_2d.yaml"))
        .args([
            "--until",
            "20",
            "--snapshot-every",
            "0.01",
            "--quiet",
            "--bag",
        ])
        .arg(&bag);
    unsafe {
        cmd.pre_exec(|| {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            let lim = libc::rlimit {
                rlim_cur: 2_000_000,
                rlim_max: 2_000_000,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = support::run_bounded(&mut cmd, Duration::from_secs(300));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("File too large"), "{stderr}");
    let names: Vec<String> = std::fs::read_dir(&bag)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.contains(&"metadata.yaml".to_string()), "{names:?}");
    assert!(!names.iter().any(|n| n.ends_with(".tmp")), "{names:?}");
    let mcap = bag.join("bag_0.mcap");
    let script = "import sys, re\nfrom mcap.reader import make_reader\n\
        n = sum(1 for _ in make_reader(open(sys.argv[1], 'rb')).iter_messages())\n\
        meta = open(sys.argv[2]).read()\n\
        print(n, re.search(r'message_count: (\\d+)', meta).group(1))\n";
    let r = support::run_bounded(
        Command::new(support::python())
            .args(["-c", script])
            .arg(&mcap)
            .arg(bag.join("metadata.yaml")),
        Duration::from_secs(120),
    );
    let stdout = String::from_utf8_lossy(&r.stdout).into_owned();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        r.status.success(),
        "the bag does not read: {}",
        String::from_utf8_lossy(&r.stderr)
    );
    let v: Vec<&str> = stdout.split_whitespace().collect();
    assert_eq!(v.len(), 2, "{stdout}");
    assert_eq!(v[0], v[1], "messages in the MCAP vs metadata.yaml");
}
