//! Recorder throughput per storage preset for 1e5-point clouds (6 FLOAT32 fields, 2.4 MB), and
//! the cost of `record()` on the caller's side.
//!
//! `cargo bench --bench recorder` prints three tables:
//! 1. throughput: 20 clouds queued at once, time until `finish()` returns (MB/s, messages/s,
//!    file size / raw size);
//! 2. a 30 Hz stream for 2 s per preset: messages written and dropped, largest queue;
//! 3. (criterion) the time of one `record()` call of such a cloud.
//!
//! Bags go to the system temp directory (normally page cache, so this measures the recorder,
//! not the disk).

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::Criterion;
use otm_sim::msgs::{Header, PointCloud2, Time};
use otm_sim::recorder::{BagConfig, Preset, QosProfile, Recorder, Stamps};

const POINTS: usize = 100_000;

/// A cloud like the solver's: positions in a ball, density near 1, small volumes, mass = rho v.
fn cloud(seed: u64) -> PointCloud2 {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64) / ((1u64 << 53) as f64)
    };
    let mut cols: Vec<Vec<f64>> = (0..6).map(|_| Vec::with_capacity(POINTS)).collect();
    for _ in 0..POINTS {
        let (x, y, z) = (2.0 * next() - 1.0, 2.0 * next() - 1.0, 2.0 * next() - 1.0);
        let density = 1.0 + 0.05 * (next() - 0.5);
        let volume = 4.0e-5 * (0.8 + 0.4 * next());
        for (c, v) in cols
            .iter_mut()
            .zip([x, y, z, density, volume, density * volume])
        {
            c.push(v);
        }
    }
    let names = ["x", "y", "z", "density", "volume", "mass"];
    let refs: Vec<(&str, &[f64])> = names
        .iter()
        .zip(&cols)
        .map(|(n, c)| (*n, c.as_slice()))
        .collect();
    PointCloud2::from_columns(
        Header {
            stamp: Time::from_seconds(seed as f64 / 30.0),
            frame_id: "world".into(),
        },
        &refs,
    )
    .expect("cloud")
}

const PRESETS: [Preset; 5] = [
    Preset::Fastwrite,
    Preset::None,
    Preset::Lz4,
    Preset::ZstdFast,
    Preset::ZstdSmall,
];

fn scratch(name: &str) -> std::path::PathBuf {
    let dir =
        std::env::temp_dir().join(format!("otm_recorder_bench_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn dir_size(dir: &std::path::Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(Result::ok)
                .filter_map(|e| e.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

fn throughput(clouds: &[PointCloud2]) {
    let raw = clouds[0].data.len() as f64;
    println!(
        "\n## Throughput: {} clouds of {POINTS} points ({:.2} MB each) queued at once",
        clouds.len(),
        raw / 1e6
    );
    println!("| preset | MB/s (raw) | messages/s | bag size / raw |");
    println!("|---|---|---|---|");
    for preset in PRESETS {
        let dir = scratch(preset.name());
        let mut config = BagConfig::new(&dir).preset(preset);
        config.queue_messages = clouds.len() + 1;
        config.queue_bytes = u64::MAX;
        let recorder = Recorder::start(config);
        let topic =
            recorder.add_topic::<PointCloud2>("/otm_sim/material_points", QosProfile::reliable(1));
        let start = Instant::now();
        for (k, c) in clouds.iter().enumerate() {
            assert!(recorder.record(&topic, c, Stamps::simulated(k as f64 / 30.0)));
        }
        recorder.finish().expect("finish");
        let secs = start.elapsed().as_secs_f64();
        let n = clouds.len() as f64;
        println!(
            "| {} | {:.0} | {:.1} | {:.3} |",
            preset.name(),
            n * raw / 1e6 / secs,
            n / secs,
            dir_size(&dir) as f64 / (n * raw)
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

fn paced(clouds: &[PointCloud2]) {
    println!("\n## A 30 Hz stream for 2 s (default queue: 1024 messages / 256 MiB)");
    println!(
        "| preset | written | dropped | largest queue [messages] | finish() after last record [s] |"
    );
    println!("|---|---|---|---|---|");
    let period = Duration::from_secs_f64(1.0 / 30.0);
    for preset in PRESETS {
        let dir = scratch(&format!("paced_{}", preset.name()));
        let recorder = Recorder::start(BagConfig::new(&dir).preset(preset));
        let topic =
            recorder.add_topic::<PointCloud2>("/otm_sim/material_points", QosProfile::reliable(1));
        let start = Instant::now();
        let mut largest = 0;
        for k in 0..60 {
            let due = start + period * k;
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            recorder.record(
                &topic,
                &clouds[k as usize % clouds.len()],
                Stamps::live(k as f64 / 30.0),
            );
            largest = largest.max(recorder.status().queued_messages);
        }
        let t = Instant::now();
        let summary = recorder.finish().expect("finish");
        let status = recorder.status();
        println!(
            "| {} | {} | {} | {largest} | {:.2} |",
            preset.name(),
            summary.message_count,
            status.dropped,
            t.elapsed().as_secs_f64()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

fn main() {
    let clouds: Vec<PointCloud2> = (0..20).map(cloud).collect();
    throughput(&clouds);
    paced(&clouds[..4]);

    println!("\n## record() on the caller's side (serialise 2.4 MB + enqueue; lz4 recorder)");
    let mut c = Criterion::default()
        .sample_size(30)
        .measurement_time(Duration::from_secs(3))
        .configure_from_args();
    let dir = scratch("record_call");
    let recorder = Recorder::start(BagConfig::new(&dir));
    let topic =
        recorder.add_topic::<PointCloud2>("/otm_sim/material_points", QosProfile::reliable(1));
    let one = &clouds[0];
    c.bench_function("record() of a 1e5-point cloud", |b| {
        b.iter(|| black_box(recorder.record(&topic, one, Stamps::simulated(0.0))))
    });
    let status = recorder.status();
    println!(
        "(during the criterion run: {} written, {} dropped because the writer fell behind)",
        status.messages_written, status.dropped
    );
    drop(recorder);
    let _ = std::fs::remove_dir_all(&dir);
    c.final_summary();
}
