//! The cost of the cloud's optional `density_smoothed` field (docs/node.md, "Smoothed density"), next to the cloud
//! without it and one solver step of the same scene. Results in docs/ros_performance.md.
//!
//! ```text
//!   cargo bench --bench cloud                        # sizes 1e4 1e5
//!   OTM_BENCH_SIZES=1e4 cargo bench --bench cloud    # chosen sizes
//! ```
//!
//! Scene: the expanding ball of `benches/solver.rs` (`BallMesh::Uniform`, R0 = 1, kappa = 1,
//! container R = 7, default settings), after 3 steps (so the densities are no longer uniform).
//! Groups, all on the solver's snapshot at that state:
//! * `cloud/plain/<MPs>`: `points_cloud_subset` without the field (x y z density volume mass);
//! * `cloud/smoothed/<MPs>`: the same with `density_smoothed` (40 neighbours);
//! * `cloud/step/<MPs>`: one `Solver::step` of the scene (it keeps stepping: the early ball).
//!
//! After the run, a table of medians (ms per cloud, the field's extra cost, and its ratio to a
//! step) is printed and written to `target/otm_bench_cloud.md`. Smoothing and solver use the
//! same threads (rayon's global pool: one per core).

use std::sync::Mutex;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion};
use otm_sim::mesh::{self, BallMesh};
use otm_sim::ros::messages::points_cloud_subset;
use otm_sim::solver::smoothing::DEFAULT_NEIGHBORS;
use otm_sim::solver::{
    AnySolver, Settings, Setup, Solver, Vector, advection::Advection, container::Container,
};

/// The uniform spacing giving about `n` MPs in the unit ball (as benches/solver.rs).
fn spacing_for(n: f64) -> f64 {
    0.141 * (10_353.0 / n).cbrt()
}

fn sizes() -> Vec<f64> {
    let spec = std::env::var("OTM_BENCH_SIZES").unwrap_or_else(|_| "1e4,1e5".into());
    spec.split(',')
        .filter_map(|s| s.trim().parse::<f64>().ok())
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

/// Per size: MPs, and the samples [s] of plain cloud, smoothed cloud, step.
static ROWS: Mutex<Vec<(usize, [Vec<f64>; 3])>> = Mutex::new(Vec::new());

/// Runs `f` `iters` times for criterion's `iter_custom`, keeping every call's seconds in `out`.
fn timed(out: &mut Vec<f64>, iters: u64, mut f: impl FnMut()) -> Duration {
    let mut total = Duration::ZERO;
    for _ in 0..iters {
        let t = Instant::now();
        f();
        let d = t.elapsed();
        out.push(d.as_secs_f64());
        total += d;
    }
    total
}

fn bench_cloud(c: &mut Criterion) {
    for n in sizes() {
        let disc = mesh::ball::<3>(
            Vector::<3>::zeros(),
            1.0,
            &BallMesh::Uniform {
                spacing: spacing_for(n),
            },
            1,
        )
        .expect("uniform ball mesh");
        let mut solver = Solver::new(Setup {
            discretisation: disc,
            density: 1.0,
            kappa: 1.0,
            container: Container::Ball {
                center: Vector::<3>::zeros(),
                radius: 7.0,
            },
            advection: Advection::None,
            settings: Settings::default(),
        })
        .expect("valid setup");
        for _ in 0..3 {
            solver.step().expect("step");
        }
        let mps = solver.points().len();
        let any = AnySolver::D3(Box::new(solver));
        let snap = any.snapshot();
        let AnySolver::D3(mut solver) = any else {
            unreachable!()
        };
        let mut g = c.benchmark_group("cloud");
        g.sample_size(10)
            .warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(if mps > 50_000 { 20 } else { 5 }));
        let mut samples: [Vec<f64>; 3] = Default::default();
        let [plain, smoothed, step] = &mut samples;
        g.bench_function(BenchmarkId::new("plain", mps), |b| {
            b.iter_custom(|iters| {
                timed(plain, iters, || {
                    std::hint::black_box(points_cloud_subset(&snap, "world", 1, None).unwrap());
                })
            })
        });
        g.bench_function(BenchmarkId::new("smoothed", mps), |b| {
            b.iter_custom(|iters| {
                timed(smoothed, iters, || {
                    std::hint::black_box(
                        points_cloud_subset(&snap, "world", 1, Some(DEFAULT_NEIGHBORS)).unwrap(),
                    );
                })
            })
        });
        g.bench_function(BenchmarkId::new("step", mps), |b| {
            b.iter_custom(|iters| {
                timed(step, iters, || {
                    solver.step().expect("step");
                })
            })
        });
        g.finish();
        ROWS.lock().expect("rows").push((mps, samples));
    }
}

fn table() -> String {
    let mut s = String::from(
        "| MPs | cloud plain ms | cloud with density_smoothed ms | field's extra ms | extra / step | step ms |\n|---|---|---|---|---|---|\n",
    );
    for (mps, [plain, smoothed, step]) in ROWS.lock().expect("rows").iter() {
        let (p, sm, st) = (
            1e3 * median(plain.clone()),
            1e3 * median(smoothed.clone()),
            1e3 * median(step.clone()),
        );
        s.push_str(&format!(
            "| {mps} | {p:.1} | {sm:.1} | {:.1} | {:.2} | {st:.0} |\n",
            sm - p,
            (sm - p) / st
        ));
    }
    s
}

fn main() {
    // No plots: they need system fonts that a fresh machine does not have.
    let mut c = Criterion::default().without_plots().configure_from_args();
    bench_cloud(&mut c);
    c.final_summary();
    let t = table();
    println!("\n{t}");
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/otm_bench_cloud.md");
    if let Err(e) = std::fs::write(&path, &t) {
        eprintln!("could not write {}: {e}", path.display());
    }
}
