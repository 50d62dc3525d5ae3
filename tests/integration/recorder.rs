//! The recorder against two independent readers: rosbags (AnyReader over the bag directory, which
//! registers the embedded definitions and checks their RIHS01 hashes) and mcap +
//! mcap-ros2-support (indexed, and streaming without a footer as after a crash).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use otm_sim::msgs::{
    Clock, DiagnosticArray, DiagnosticStatus, Header, KeyValue, Log, Parameter, ParameterEvent,
    ParameterValue, PointCloud2, RosMessage, SolverStatus, Time, diagnostic_level, log_level,
};
use otm_sim::recorder::{
    BagConfig, BagReader, Preset, QosProfile, Recorder, RecorderState, Stamps,
};
use serde_json::Value;

use crate::support;

/// A fresh, empty scratch directory for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("otm_recorder_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

fn python_json(script: &str, args: &[&str]) -> Value {
    // The result goes through a file: run_bounded does not drain the pipes while it waits.
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let out_file =
        std::env::temp_dir().join(format!("otm_recorder_py_{}_{n}.json", std::process::id()));
    let out_arg = out_file.to_string_lossy().into_owned();
    let mut full = vec!["--out", out_arg.as_str()];
    full.extend_from_slice(args);
    let out = support::run_python(script, &full, Duration::from_secs(120));
    assert!(
        out.status.success(),
        "{script} {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read(&out_file).expect("python output file");
    let _ = std::fs::remove_file(&out_file);
    serde_json::from_slice(&text).unwrap_or_else(|e| panic!("{script}: bad JSON ({e})"))
}

/// A cloud of `n` points with the six node fields, values from a known formula.
fn cloud(n: usize, k: usize, t: f64) -> (PointCloud2, Vec<(&'static str, Vec<f64>)>) {
    let names = ["x", "y", "z", "density", "volume", "mass"];
    let cols: Vec<(&'static str, Vec<f64>)> = names
        .iter()
        .enumerate()
        .map(|(c, name)| {
            let v = (0..n)
                .map(|i| {
                    (i as f64 * 0.37 + c as f64) * if c % 2 == 0 { 1.0 } else { -1.0 }
                        + k as f64 / 3.0
                })
                .collect();
            (*name, v)
        })
        .collect();
    let refs: Vec<(&str, &[f64])> = cols.iter().map(|(n, v)| (*n, v.as_slice())).collect();
    let msg = PointCloud2::from_columns(
        Header {
            stamp: Time::from_seconds(t),
            frame_id: "world".into(),
        },
        &refs,
    )
    .expect("cloud");
    (msg, cols)
}

fn status(t: f64, step: u64) -> SolverStatus {
    SolverStatus {
        header: Header {
            stamp: Time::from_seconds(t),
            frame_id: "world".into(),
        },
        sim_time: t,
        step,
        dt: 1e-3,
        dt_limit_diffusive: 2e-3,
        dt_limit_advective: f64::INFINITY,
        substeps: 3,
        kappa: 0.005,
        node_count: 100,
        point_count: 400,
        under_resolved: step % 2 == 1,
        dt_limited_by: "diffusive".into(),
        late_ticks: step,
        accuracy: "default".into(),
        ..SolverStatus::default()
    }
}

struct Expected {
    counts: BTreeMap<String, u64>,
    clouds: Vec<Vec<(&'static str, Vec<f64>)>>,
}

const CLOUD: &str = "/otm_sim/material_points";

/// Writes one message of every type (several of some) with simulated stamps.
fn write_every_type(recorder: &Recorder) -> Expected {
    let points = recorder.add_topic::<PointCloud2>(CLOUD, QosProfile::reliable(1));
    let diag = recorder.add_topic::<DiagnosticArray>("/diagnostics", QosProfile::reliable(10));
    let clock = recorder.add_topic::<Clock>("/clock", QosProfile::best_effort(1));
    let params = recorder.add_topic::<ParameterEvent>(
        "/parameter_events",
        QosProfile::reliable(1000).transient_local(),
    );
    let rosout = recorder.add_topic::<Log>("/rosout", QosProfile::reliable(1000).transient_local());
    let status_topic =
        recorder.add_topic::<SolverStatus>("/otm_sim/status", QosProfile::reliable(10));
    let mut clouds = Vec::new();
    for k in 0..3 {
        let t = 0.1 * (k + 1) as f64;
        let (msg, cols) = cloud(50, k, t);
        assert!(recorder.record(&points, &msg, Stamps::simulated(t)));
        clouds.push(cols);
        assert!(recorder.record(&status_topic, &status(t, k as u64), Stamps::simulated(t)));
    }
    for k in 0..5u32 {
        let t = 0.05 * f64::from(k);
        let msg = Clock {
            clock: Time::from_seconds(t),
        };
        assert!(recorder.record(&clock, &msg, Stamps::simulated(t)));
    }
    for (k, level) in [diagnostic_level::OK, diagnostic_level::WARN]
        .into_iter()
        .enumerate()
    {
        let msg = DiagnosticArray {
            header: Header::default(),
            status: vec![DiagnosticStatus {
                level,
                name: "otm_sim: solver".into(),
                message: "under-resolved".into(),
                hardware_id: "otm_sim".into(),
                values: vec![KeyValue {
                    key: "dt [s]".into(),
                    value: "0.001".into(),
                }],
            }],
        };
        assert!(recorder.record(&diag, &msg, Stamps::simulated(0.2 + k as f64)));
    }
    let event = ParameterEvent {
        stamp: Time::from_seconds(0.15),
        node: "/otm_sim".into(),
        changed_parameters: vec![Parameter {
            name: "kappa".into(),
            value: ParameterValue::double(0.0075),
        }],
        ..ParameterEvent::default()
    };
    assert!(recorder.record(&params, &event, Stamps::simulated(0.15)));
    for (k, text) in ["started", "kappa changed"].iter().enumerate() {
        let msg = Log {
            stamp: Time::from_seconds(0.01 * k as f64),
            level: log_level::INFO,
            name: "otm_sim".into(),
            msg: (*text).into(),
            file: "node.rs".into(),
            function: "run".into(),
            line: 42 + k as u32,
        };
        assert!(recorder.record(&rosout, &msg, Stamps::simulated(0.01 * k as f64)));
    }
    let counts = [
        (CLOUD, 3),
        ("/diagnostics", 2),
        ("/clock", 5),
        ("/parameter_events", 1),
        ("/rosout", 2),
        ("/otm_sim/status", 3),
    ]
    .into_iter()
    .map(|(t, n)| (t.to_owned(), n))
    .collect();
    Expected { counts, clouds }
}

/// The decoded columns of a cloud equal what was written, after the f32 conversion the message
/// format implies (exact: f32 -> JSON -> f64 is lossless).
fn assert_cloud(value: &Value, cols: &[(&str, Vec<f64>)]) {
    assert_eq!(value["height"], 1);
    assert_eq!(value["is_bigendian"], false);
    assert_eq!(value["point_step"], 24);
    assert_eq!(value["frame_id"], "world");
    for (name, want) in cols {
        let got = value["columns"][*name].as_array().expect("column");
        assert_eq!(got.len(), want.len(), "column {name}");
        for (g, w) in got.iter().zip(want) {
            assert_eq!(g.as_f64().unwrap(), f64::from(*w as f32), "column {name}");
        }
    }
}

#[test]
fn every_type_reads_back_with_both_readers() {
    let root = scratch("every_type");
    let dir = root.join("bag");
    let mut config = BagConfig::new(&dir);
    // Values that need YAML quoting: the hand-written metadata.yaml must escape them.
    let custom = [
        ("scene", "config/scenes/bucket.yaml"),
        ("note", "kappa: 0.005 # m^2/s, \"quoted\""),
        ("empty", ""),
        ("yes", "true"),
    ];
    for (k, v) in custom {
        config.custom_data.insert(k.into(), v.into());
    }
    let recorder = Recorder::start(config);
    let expected = write_every_type(&recorder);
    let total: u64 = expected.counts.values().sum();
    let summary = recorder.finish().expect("finish");
    assert_eq!(summary.message_count, total);
    assert!(matches!(recorder.status().state, RecorderState::Finished));

    // rosbags: hashes accepted, every message decoded, counts from metadata.yaml.
    let rb = python_json("bag_rosbags.py", &[dir.to_str().unwrap()]);
    assert_eq!(rb["message_count"], total);
    assert_eq!(rb["messages"].as_array().unwrap().len() as u64, total);
    let hashes: BTreeMap<&str, &str> = [
        (CLOUD, PointCloud2::type_hash()),
        ("/diagnostics", DiagnosticArray::type_hash()),
        ("/clock", Clock::type_hash()),
        ("/parameter_events", ParameterEvent::type_hash()),
        ("/rosout", Log::type_hash()),
        ("/otm_sim/status", SolverStatus::type_hash()),
    ]
    .into();
    for (topic, n) in &expected.counts {
        let t = &rb["topics"][topic.as_str()];
        assert_eq!(t["count"], *n, "{topic}");
        assert_eq!(t["hash"], hashes[topic.as_str()], "{topic}");
        // rosbags recomputed the hash from the embedded definition and agreed.
        assert_eq!(rb["hash_checked"][topic.as_str()], hashes[topic.as_str()]);
    }
    assert_eq!(
        rb["topics"]["/clock"]["qos"][0]["reliability"],
        "best_effort"
    );
    assert_eq!(
        rb["topics"]["/rosout"]["qos"][0]["durability"],
        "transient_local"
    );
    let meta = &rb["metadata_yaml"]["rosbag2_bagfile_information"];
    assert_eq!(meta["version"], 9);
    assert_eq!(meta["storage_identifier"], "mcap");
    assert_eq!(meta["ros_distro"], "jazzy");
    for (k, v) in custom {
        assert_eq!(meta["custom_data"][k], v, "custom_data {k}");
    }
    assert_eq!(meta["message_count"], total);
    assert_eq!(meta["relative_file_paths"][0], "bag_0.mcap");
    assert_eq!(meta["files"][0]["message_count"], total);
    assert_eq!(meta["starting_time"]["nanoseconds_since_epoch"], 0);
    // Latest log time: diagnostics at 1.2 s.
    assert_eq!(meta["duration"]["nanoseconds"], 1_200_000_000u64);
    assert_eq!(
        support::metadata_counts(&rb["metadata_yaml"]),
        expected.counts
    );
    let rb_clouds: Vec<&Value> = rb["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["topic"] == CLOUD)
        .collect();
    for (m, cols) in rb_clouds.iter().zip(&expected.clouds) {
        assert_cloud(&m["value"], cols);
    }
    let st: Vec<&Value> = rb["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["topic"] == "/otm_sim/status")
        .collect();
    assert_eq!(st[1]["value"]["under_resolved"], true);
    assert_eq!(st[2]["value"]["accuracy"], "default");
    // A string and a counter after it: the fields decode in the .msg's order.
    assert_eq!(st[2]["value"]["dt_limited_by"], "diffusive");
    assert_eq!(st[2]["value"]["late_ticks"], 2);

    // mcap + mcap-ros2-support: profile, schemas, channels, summary, metadata record.
    let file = dir.join("bag_0.mcap");
    let mc = python_json("bag_mcap.py", &[file.to_str().unwrap()]);
    let mc = &mc[0];
    assert_eq!(mc["profile"], "ros2");
    assert_eq!(mc["chunk_compression"][0], "lz4");
    assert_eq!(mc["summary_message_count"], total);
    for (topic, n) in &expected.counts {
        assert_eq!(mc["summary_counts"][topic.as_str()], *n, "{topic}");
        let ch = &mc["channels"][topic.as_str()];
        assert_eq!(ch["encoding"], "cdr");
        assert_eq!(ch["metadata"]["topic_type_hash"], hashes[topic.as_str()]);
        let qos = ch["metadata"]["offered_qos_profiles"].as_str().unwrap();
        assert!(qos.starts_with("- history: keep_last\n  depth: "), "{qos}");
        assert!(
            qos.contains("\n  avoid_ros_namespace_conventions: false"),
            "{qos}"
        );
    }
    let schema = &mc["schemas"]["sensor_msgs/msg/PointCloud2"];
    assert_eq!(schema["encoding"], "ros2msg");
    assert_eq!(schema["data"], PointCloud2::schema_text());
    assert_eq!(
        mc["schemas"].as_object().unwrap().len(),
        6,
        "one schema per type"
    );
    let serialized = mc["metadata"]["rosbag2"]["serialized_metadata"]
        .as_str()
        .expect("rosbag2 metadata record");
    assert!(serialized.starts_with("version: 9\nstorage_identifier: mcap\n"));
    let msgs = mc["messages"].as_array().unwrap();
    assert_eq!(msgs.len() as u64, total);
    for m in msgs {
        assert_eq!(
            m["header"],
            serde_json::json!([0, 1, 0, 0]),
            "CDR_LE header"
        );
        assert_eq!(m["log_time"], m["publish_time"], "simulated stamps");
    }
    let mc_clouds: Vec<&Value> = msgs.iter().filter(|m| m["topic"] == CLOUD).collect();
    assert_eq!(mc_clouds.len(), 3);
    for (m, cols) in mc_clouds.iter().zip(&expected.clouds) {
        assert_cloud(&m["value"], cols);
    }

    // Our own reader agrees and its CDR decodes back to the types.
    let reader = BagReader::open(&dir).expect("open");
    let ours: Vec<_> = reader.messages().collect::<Result<_, _>>().expect("read");
    assert_eq!(ours.len() as u64, total);
    let first_cloud = ours.iter().find(|m| m.topic == CLOUD).unwrap();
    let decoded = PointCloud2::from_cdr(&first_cloud.data).expect("decode");
    assert_eq!(decoded.width, 50);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn split_by_size_reads_as_one_bag() {
    let root = scratch("split");
    let dir = root.join("split_bag");
    // 20 clouds of 1000 points (24 kB each) against a 100 kB limit.
    let config = BagConfig::new(&dir)
        .preset(Preset::ZstdFast)
        .max_file_size(Some(100_000));
    let recorder = Recorder::start(config);
    let points = recorder.add_topic::<PointCloud2>(CLOUD, QosProfile::reliable(1));
    let clock = recorder.add_topic::<Clock>("/clock", QosProfile::best_effort(1));
    let mut written = Vec::new();
    for k in 0..20 {
        let t = 0.1 * k as f64;
        let (msg, cols) = cloud(1000, k, t);
        assert!(recorder.record(&points, &msg, Stamps::simulated(t)));
        assert!(recorder.record(
            &clock,
            &Clock {
                clock: Time::from_seconds(t)
            },
            Stamps::simulated(t)
        ));
        written.push(cols);
    }
    let summary = recorder.finish().expect("finish");
    // 480 kB of clouds (zstd takes little off random floats) in files of about 100 kB.
    assert!(
        (4..=8).contains(&summary.files.len()),
        "{} files",
        summary.files.len()
    );
    let names: Vec<String> = (0..summary.files.len())
        .map(|i| format!("split_bag_{i}.mcap"))
        .collect();
    for name in &names {
        assert!(dir.join(name).is_file(), "{name}");
    }
    assert!(!dir.join(format!("split_bag_{}.mcap", names.len())).exists());
    for name in &names[..names.len() - 1] {
        // Split once the limit is reached: a file ends at most one message (24 kB) and the
        // file's own records past 100 kB.
        let len = std::fs::metadata(dir.join(name)).unwrap().len();
        assert!((60_000..140_000).contains(&len), "{name}: {len} bytes");
    }

    let rb = python_json("bag_rosbags.py", &[dir.to_str().unwrap()]);
    assert_eq!(rb["message_count"], 40);
    let meta = &rb["metadata_yaml"]["rosbag2_bagfile_information"];
    let listed: Vec<&str> = meta["relative_file_paths"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(listed, names);
    let rb_clouds: Vec<&Value> = rb["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["topic"] == CLOUD)
        .collect();
    assert_eq!(rb_clouds.len(), 20);
    for (m, cols) in rb_clouds.iter().zip(&written) {
        assert_cloud(&m["value"], cols);
    }

    let paths: Vec<String> = names
        .iter()
        .map(|n| dir.join(n).to_string_lossy().into_owned())
        .collect();
    let args: Vec<&str> = paths.iter().map(String::as_str).collect();
    let mc = python_json("bag_mcap.py", &args);
    let files = meta["files"].as_array().unwrap();
    let mut total = 0;
    for (i, f) in mc.as_array().unwrap().iter().enumerate() {
        // Every file is a complete MCAP with both channels; its count matches metadata.yaml.
        assert_eq!(f["channels"].as_object().unwrap().len(), 2, "file {i}");
        assert_eq!(
            f["summary_message_count"], files[i]["message_count"],
            "file {i}"
        );
        assert_eq!(files[i]["path"], names[i].as_str());
        total += f["messages"].as_array().unwrap().len();
        assert_eq!(f["chunk_compression"][0], "zstd");
    }
    assert_eq!(total, 40);
    let _ = std::fs::remove_dir_all(&root);
}

/// The child side of [`killed_recorder_leaves_readable_chunks`]: records until killed.
#[test]
fn crash_child() {
    let Some(dir) = std::env::var_os("OTM_RECORDER_CRASH_DIR") else {
        return; // only runs as the child of the crash test
    };
    let dir = PathBuf::from(dir);
    let recorder = Recorder::start(BagConfig::new(dir.join("bag")));
    let topic = recorder.add_topic::<PointCloud2>(CLOUD, QosProfile::reliable(1));
    std::fs::write(dir.join("started"), b"1").expect("marker");
    let start = Instant::now();
    let mut k = 0usize;
    // Bounded: the parent kills us after a few seconds; never outlive it by much.
    while start.elapsed() < Duration::from_secs(60) {
        let x = [k as f64; 4];
        let msg = PointCloud2::from_columns(Header::default(), &[("x", &x[..])]).unwrap();
        recorder.record(&topic, &msg, Stamps::live(k as f64));
        k += 1;
        // 200 Hz: the pace of the experiment, not a synchronisation.
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn killed_recorder_leaves_readable_chunks() {
    let root = scratch("crash");
    let mut cmd = Command::new(std::env::current_exe().expect("test binary"));
    cmd.args([
        "--exact",
        "recorder::crash_child",
        "--nocapture",
        "--test-threads=1",
    ])
    .env("OTM_RECORDER_CRASH_DIR", &root)
    .stdout(Stdio::null())
    .stderr(Stdio::null());
    let mut child = support::Guarded(cmd.spawn().expect("spawn child"));
    let deadline = Instant::now() + Duration::from_secs(30);
    while !root.join("started").exists() {
        assert!(Instant::now() < deadline, "child never started");
        assert!(child.0.try_wait().unwrap().is_none(), "child exited early");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Let it record for 3 s (the length of the experiment), then SIGKILL.
    std::thread::sleep(Duration::from_secs(3));
    let kill_time = Stamps::wall_now();
    child.0.kill().expect("SIGKILL");
    let _ = child.0.wait();
    let file = root.join("bag/bag_0.mcap");
    assert!(file.is_file());
    assert!(
        !root.join("bag/metadata.yaml").exists(),
        "killed before finish()"
    );

    let out = python_json("bag_mcap.py", &["--stream", file.to_str().unwrap()]);
    let msgs = out[0]["messages"].as_array().unwrap();
    assert!(!msgs.is_empty(), "nothing recovered: {}", out[0]["error"]);
    // Recovered messages are a prefix: indices 0, 1, 2, ... without a gap.
    for (i, m) in msgs.iter().enumerate() {
        assert_eq!(m["value"]["columns"]["x"][0].as_f64().unwrap(), i as f64);
    }
    // Everything recorded more than ~1 s before the kill is there. Tolerance 1.5 s: the 1 s
    // flush interval plus scheduling slack on a loaded 2-core machine.
    let last = msgs.last().unwrap()["log_time"].as_u64().unwrap();
    eprintln!(
        "crash: {} messages recovered, the last {} ms before the kill",
        msgs.len(),
        kill_time.saturating_sub(last) / 1_000_000
    );
    assert!(
        last + 1_500_000_000 >= kill_time,
        "last recovered message {} ms before the kill",
        (kill_time - last) / 1_000_000
    );
    // Our reader recovers the same prefix, then reports the damage.
    let reader = BagReader::open(&root.join("bag")).unwrap();
    let ours: Vec<_> = reader.messages().take_while(Result::is_ok).collect();
    assert_eq!(ours.len(), msgs.len());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn path_under_a_file_is_an_error_state() {
    let root = scratch("under_file");
    let file = root.join("not_a_dir");
    std::fs::write(&file, b"x").unwrap();
    let dir = file.join("bag");
    let recorder = Recorder::start(BagConfig::new(&dir));
    let RecorderState::Failed(reason) = recorder.status().state else {
        panic!("expected a failure, got {:?}", recorder.status());
    };
    assert!(reason.contains(&dir.display().to_string()), "{reason}");
    assert!(reason.contains("Not a directory"), "{reason}");
    let topic = recorder.add_topic::<Clock>("/clock", QosProfile::best_effort(1));
    assert!(!recorder.record(&topic, &Clock::default(), Stamps::simulated(0.0)));
    assert_eq!(recorder.status().dropped, 1);
    let diag = recorder.status().to_diagnostic("otm_sim");
    assert_eq!(diag.level, diagnostic_level::ERROR);
    assert!(recorder.finish().is_err());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn existing_bag_is_not_overwritten() {
    let root = scratch("exists");
    let dir = root.join("bag");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("keep"), b"x").unwrap();
    let recorder = Recorder::start(BagConfig::new(&dir));
    assert!(
        matches!(recorder.status().state, RecorderState::Failed(r) if r.contains("already exists"))
    );
    assert_eq!(std::fs::read(dir.join("keep")).unwrap(), b"x");
    let _ = std::fs::remove_dir_all(&root);
}

/// The child side of [`full_disk_and_read_only_mount`], run inside `unshare -rm` with a 1 MiB
/// tmpfs at `$DIR/full` and a read-only tmpfs at `$DIR/ro`. Prints one JSON line.
#[test]
fn fault_child() {
    let Some(dir) = std::env::var_os("OTM_RECORDER_FAULT_DIR") else {
        return; // only runs as the child of the fault test
    };
    let dir = PathBuf::from(dir);
    let mut report = serde_json::Map::new();

    // Full disk: 64 kB clouds at 50 Hz into 1 MiB.
    let mut config = BagConfig::new(dir.join("full/bag")).preset(Preset::None);
    config.flush_interval = Duration::from_millis(200);
    let recorder = Recorder::start(config);
    let topic = recorder.add_topic::<PointCloud2>(CLOUD, QosProfile::reliable(1));
    let start = Instant::now();
    let mut k = 0usize;
    while !matches!(recorder.status().state, RecorderState::Failed(_))
        && start.elapsed() < Duration::from_secs(20)
    {
        let x: Vec<f64> = (0..2700).map(|i| (k * 10_000 + i) as f64).collect();
        let refs: Vec<(&str, &[f64])> = ["x", "y", "z", "density", "volume", "mass"]
            .iter()
            .map(|n| (*n, x.as_slice()))
            .collect();
        let msg = PointCloud2::from_columns(Header::default(), &refs).unwrap();
        recorder.record(&topic, &msg, Stamps::simulated(k as f64 * 0.02));
        k += 1;
        std::thread::sleep(Duration::from_millis(20)); // 50 Hz: the experiment's pace
    }
    // The simulation side goes on: record() keeps returning at once and counts drops.
    let t0 = Instant::now();
    let accepted = recorder.record(&topic, &PointCloud2::default(), Stamps::simulated(99.0));
    let status = recorder.status();
    report.insert("full_state".into(), format!("{:?}", status.state).into());
    report.insert("full_recorded".into(), k.into());
    report.insert("full_dropped".into(), status.dropped.into());
    report.insert("full_written".into(), status.messages_written.into());
    report.insert("full_late_record_accepted".into(), accepted.into());
    report.insert(
        "full_late_record_us".into(),
        (t0.elapsed().as_micros() as u64).into(),
    );
    report.insert("full_finish_err".into(), recorder.finish().is_err().into());
    // Copy the partial bag out of the tmpfs, which vanishes with this namespace.
    let out = dir.join("copy");
    std::fs::create_dir_all(&out).unwrap();
    for e in std::fs::read_dir(dir.join("full/bag")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), out.join(e.file_name())).unwrap();
    }

    // Read-only file system.
    let ro = Recorder::start(BagConfig::new(dir.join("ro/bag")));
    report.insert("ro_state".into(), format!("{:?}", ro.status().state).into());
    println!("FAULT_REPORT {}", Value::Object(report));
}

#[test]
fn full_disk_and_read_only_mount() {
    let root = scratch("fault");
    std::fs::create_dir_all(root.join("full")).unwrap();
    std::fs::create_dir_all(root.join("ro")).unwrap();
    let exe = std::env::current_exe().expect("test binary");
    let script = format!(
        "set -e; mount -t tmpfs -o size=1m tmpfs '{0}/full'; mount -t tmpfs -o ro tmpfs '{0}/ro'; \
         exec '{1}' --exact recorder::fault_child --nocapture --test-threads=1",
        root.display(),
        exe.display()
    );
    let mut cmd = Command::new("unshare");
    cmd.args(["-rm", "bash", "-c", &script])
        .env("OTM_RECORDER_FAULT_DIR", &root);
    let out = support::run_bounded(&mut cmd, Duration::from_secs(90));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "fault child failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = stdout
        .lines()
        .find_map(|l| l.split_once("FAULT_REPORT ").map(|(_, r)| r))
        .unwrap_or_else(|| panic!("no report in:\n{stdout}"));
    let r: Value = serde_json::from_str(line).unwrap();

    // Full disk: an error state naming the file and ENOSPC; the caller went on.
    let state = r["full_state"].as_str().unwrap();
    let mcap = root.join("full/bag/bag_0.mcap");
    assert!(state.starts_with("Failed("), "{state}");
    assert!(state.contains(&mcap.display().to_string()), "{state}");
    assert!(state.contains("No space left on device"), "{state}");
    assert_eq!(r["full_late_record_accepted"], false);
    // ... and at once (bound generous for a loaded machine: the call itself is a few atomics).
    assert!(r["full_late_record_us"].as_u64().unwrap() < 50_000);
    assert!(r["full_dropped"].as_u64().unwrap() >= 1);
    assert!(r["full_finish_err"].as_bool().unwrap());
    // What was written stays readable: the closed chunks of the partial file.
    let copy = root.join("copy/bag_0.mcap");
    let read = python_json("bag_mcap.py", &["--stream", copy.to_str().unwrap()]);
    let msgs = read[0]["messages"].as_array().unwrap();
    assert!(!msgs.is_empty(), "nothing readable: {}", read[0]["error"]);
    for (i, m) in msgs.iter().enumerate() {
        assert_eq!(
            m["value"]["columns"]["x"][0].as_f64().unwrap(),
            (i * 10_000) as f64
        );
    }
    // 1 MiB holds at most 16 of the 64 kB clouds.
    assert!(msgs.len() <= 16, "{}", msgs.len());

    // Read-only: an error state naming the directory and EROFS.
    let ro_state = r["ro_state"].as_str().unwrap();
    assert!(
        ro_state.contains(&root.join("ro/bag").display().to_string()),
        "{ro_state}"
    );
    assert!(ro_state.contains("Read-only file system"), "{ro_state}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn record_named_adds_topics_on_first_use() {
    let root = scratch("named");
    let dir = root.join("bag");
    let mut config = BagConfig::new(&dir);
    config
        .topic_qos
        .insert("/clock".into(), QosProfile::best_effort(1));
    let recorder = Recorder::start(config);
    let clock = Clock {
        clock: Time::from_seconds(1.0),
    };
    let cdr = clock.to_cdr().unwrap();
    assert!(recorder.record_named("/clock", Clock::ROS_NAME, &cdr, Stamps::simulated(1.0)));
    assert!(recorder.record_named("/clock", Clock::ROS_NAME, &cdr, Stamps::simulated(2.0)));
    // Another type on the same topic, and a type without a definition: dropped and counted.
    assert!(!recorder.record_named("/clock", Log::ROS_NAME, &cdr, Stamps::simulated(3.0)));
    assert!(!recorder.record_named(
        "/chatter",
        "std_msgs/msg/String",
        &cdr,
        Stamps::simulated(3.0)
    ));
    assert!(
        recorder
            .add_topic_dyn("/chatter", "std_msgs/msg/String", QosProfile::default())
            .is_err()
    );
    assert_eq!(recorder.status().dropped, 2);
    let summary = recorder.finish().expect("finish");
    assert_eq!(summary.message_count, 2);
    assert_eq!(summary.topics.len(), 1);
    assert_eq!(summary.topics[0].qos[0], QosProfile::best_effort(1));
    let rb = python_json("bag_rosbags.py", &[dir.to_str().unwrap()]);
    assert_eq!(rb["topics"]["/clock"]["count"], 2);
    assert_eq!(
        rb["topics"]["/clock"]["qos"][0]["reliability"],
        "best_effort"
    );
    let _ = std::fs::remove_dir_all(&root);
}
