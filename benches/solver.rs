//! Benchmarks of the solver core: results in `docs/performance.md`.
//!
//! ```text
//!   cargo bench --bench solver                          # all groups, sizes 1e3 1e4 1e5 1e6
//!   OTM_BENCH_SIZES=1e4,1e5 cargo bench --bench solver  # chosen step sizes
//!   cargo bench --bench solver -- scene                 # one step of the paper scenes
//!   cargo bench --bench solver -- shape                 # the kernel only
//! ```
//!
//! * `shape/*`: `max_ent::evaluate` per MP on the neighbourhoods of a uniform ball mesh
//!   (~1e4 MPs), cold (`mu = 0`), warm-exact (`mu` already the solution: one evaluation plus
//!   the gradients) and warm-step (`mu` the solution at a point displaced by 2 % of `h`, the
//!   warm start a step gives).
//! * `step/<scheme>/<MPs>`: one full diffusive step (`Solver::step`) of the expanding ball
//!   (R0 = 1, kappa = 1, default settings) on `BallMesh::Uniform` meshes; throughput in MP-steps.
//!   The solver is built once per size and scheme; it is reset (untimed) when `kappa t` passes
//!   0.05 so that the timed steps stay those of the early, strongly diffusing ball.
//!
//! After the run a table of MP-steps/s (median), stage shares (`StepReport::stage_seconds`,
//! medians over the timed steps), Newton iterations and neighbour counts is printed and written
//! to `target/otm_bench_steps.md`.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, Throughput};
use otm_sim::mesh::{self, BallMesh};
use otm_sim::solver::max_ent::{self, NewtonSettings, Scratch};
use otm_sim::solver::neighbors::{self, NodeTree};
use otm_sim::solver::{
    Discretisation, Scheme, Settings, Setup, Solver, StageTimes, Vector, advection::Advection,
    container::Container,
};

/// The uniform spacing giving about `n` MPs in the unit ball: 10,353 MPs at 0.141
/// (src/mesh/mod.rs table), MPs ~ spacing^-3.
fn spacing_for(n: f64) -> f64 {
    0.141 * (10_353.0 / n).cbrt()
}

fn ball(n: f64) -> Discretisation<3> {
    let d = ball_as_meshed(n);
    if std::env::var_os("OTM_BENCH_MORTON").is_some() {
        morton_sorted(d)
    } else {
        d
    }
}

/// 30-bit Morton key of a point of the unit ball's bounding cube.
fn morton(x: &Vector<3>) -> u32 {
    let spread = |v: f64| {
        let mut b = ((v + 1.0) * 0.5 * 1023.0).clamp(0.0, 1023.0) as u32;
        b = (b | (b << 16)) & 0x0300_00ff;
        b = (b | (b << 8)) & 0x0300_f00f;
        b = (b | (b << 4)) & 0x030c_30c3;
        (b | (b << 2)) & 0x0924_9249
    };
    spread(x[0]) | (spread(x[1]) << 1) | (spread(x[2]) << 2)
}

/// The same discretisation with MPs and nodes in Morton order (locality of the gathers).
fn morton_sorted(d: Discretisation<3>) -> Discretisation<3> {
    let mut nodes = d.nodes;
    nodes.sort_by_key(morton);
    let mut mps: Vec<(Vector<3>, f64)> = d.points.into_iter().zip(d.volumes).collect();
    mps.sort_by_key(|m| morton(&m.0));
    Discretisation {
        nodes,
        points: mps.iter().map(|m| m.0).collect(),
        volumes: mps.iter().map(|m| m.1).collect(),
        boundary: Vec::new(),
    }
}

fn ball_as_meshed(n: f64) -> Discretisation<3> {
    mesh::ball::<3>(
        Vector::<3>::zeros(),
        1.0,
        &BallMesh::Uniform {
            spacing: spacing_for(n),
        },
        1,
    )
    .expect("uniform ball mesh")
}

fn sizes() -> Vec<f64> {
    let spec = std::env::var("OTM_BENCH_SIZES").unwrap_or_else(|_| "1e3,1e4,1e5,1e6".into());
    spec.split(',')
        .filter_map(|s| s.trim().parse::<f64>().ok())
        .collect()
}

/// One timed step: its wall time and what the solver reported.
struct StepSample {
    seconds: f64,
    stages: StageTimes,
    newton_mean: f64,
    rebuilt: bool,
}

struct Row {
    scheme: &'static str,
    nodes: usize,
    points: usize,
    neighbors_mean: f64,
    samples: Vec<StepSample>,
}

static ROWS: Mutex<Vec<Row>> = Mutex::new(Vec::new());

/// CPU time of the process \[s\] (all threads).
#[allow(unsafe_code)] // FFI: clock_gettime
fn cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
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

fn bench_shape(c: &mut Criterion) {
    let disc = ball(1e4);
    let nodes = disc.nodes;
    let tree = NodeTree::new(&nodes);
    let settings = Settings::default();
    let k = 4;
    let factor = neighbors::cutoff_factor(settings.gamma, settings.neighbor_tolerance);
    // Every 4th MP: ~2,600 realistic neighbourhoods, interior and surface.
    let points: Vec<Vector<3>> = disc.points.iter().step_by(4).copied().collect();
    let (lists, _) = neighbors::build_lists(&tree, &points, k, factor);
    let mut buf = Vec::new();
    let hs: Vec<f64> = points
        .iter()
        .zip(&lists)
        .map(|(x, l)| neighbors::kth_distance(x, &nodes, l, k, &mut buf, f64::NAN))
        .collect();
    let kmax = lists.iter().map(Vec::len).max().unwrap_or(0);
    let newton = NewtonSettings::default();
    let mut n = vec![0.0; kmax];
    let mut g = vec![Vector::<3>::zeros(); kmax];
    let mut scratch = Scratch::<3>::default();
    // Converged multipliers, and the displaced points of the warm-step case.
    let mut solved = vec![Vector::<3>::zeros(); points.len()];
    let mut iters_cold = 0u64;
    for p in 0..points.len() {
        let l = &lists[p];
        let o = max_ent::evaluate(
            &points[p],
            &nodes,
            l,
            hs[p],
            settings.gamma,
            &newton,
            &mut solved[p],
            &mut n[..l.len()],
            &mut g[..l.len()],
            &mut scratch,
        );
        iters_cold += u64::from(o.iterations);
    }
    let displaced: Vec<Vector<3>> = points
        .iter()
        .zip(&hs)
        .enumerate()
        .map(|(p, (x, h))| {
            let t = p as f64;
            x + Vector::<3>::new(t.sin(), (1.3 * t).cos(), (0.7 * t).sin()).normalize() * (0.02 * h)
        })
        .collect();
    let mut iters_step = 0u64;
    for p in 0..points.len() {
        let l = &lists[p];
        let mut mu = solved[p];
        let o = max_ent::evaluate(
            &displaced[p],
            &nodes,
            l,
            hs[p],
            settings.gamma,
            &newton,
            &mut mu,
            &mut n[..l.len()],
            &mut g[..l.len()],
            &mut scratch,
        );
        iters_step += u64::from(o.iterations);
    }
    let total: usize = lists.iter().map(Vec::len).sum();
    println!(
        "shape: {} MPs, {:.1} neighbours mean, Newton iterations mean: cold {:.2}, warm-step {:.2}",
        points.len(),
        total as f64 / points.len() as f64,
        iters_cold as f64 / points.len() as f64,
        iters_step as f64 / points.len() as f64,
    );

    type Start<'a> = &'a dyn Fn(usize) -> (Vector<3>, Vector<3>);
    if std::env::var_os("OTM_BENCH_CPU").is_some() {
        // Load-robust A/B numbers: process CPU time (this loop is single-threaded), median of 9.
        for (name, start) in [
            (
                "cold",
                &(|p: usize| (points[p], Vector::<3>::zeros())) as Start,
            ),
            ("warm_exact", &|p: usize| (points[p], solved[p])),
            ("warm_step", &|p: usize| (displaced[p], solved[p])),
        ] {
            let runs: Vec<f64> = (0..9)
                .map(|_| {
                    let t = cpu_seconds();
                    for p in 0..points.len() {
                        let l = &lists[p];
                        let (x, mut mu) = start(p);
                        max_ent::evaluate(
                            &x,
                            &nodes,
                            l,
                            hs[p],
                            settings.gamma,
                            &newton,
                            &mut mu,
                            &mut n[..l.len()],
                            &mut g[..l.len()],
                            &mut scratch,
                        );
                        std::hint::black_box(&g);
                    }
                    cpu_seconds() - t
                })
                .collect();
            println!(
                "shape/{name}: {:.0} ns CPU per MP (median of 9)",
                median(runs) * 1e9 / points.len() as f64
            );
        }
    }
    let mut group = c.benchmark_group("shape");
    group.throughput(Throughput::Elements(points.len() as u64));
    group.measurement_time(Duration::from_secs(4));
    group.sample_size(20);
    let cases: [(&str, Start); 3] = [
        ("cold", &|p| (points[p], Vector::<3>::zeros())),
        ("warm_exact", &|p| (points[p], solved[p])),
        ("warm_step", &|p| (displaced[p], solved[p])),
    ];
    for (name, start) in cases {
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut acc = 0.0;
                for p in 0..points.len() {
                    let l = &lists[p];
                    let (x, mut mu) = start(p);
                    max_ent::evaluate(
                        &x,
                        &nodes,
                        l,
                        hs[p],
                        settings.gamma,
                        &newton,
                        &mut mu,
                        &mut n[..l.len()],
                        &mut g[..l.len()],
                        &mut scratch,
                    );
                    acc += g[0][0];
                }
                std::hint::black_box(acc)
            })
        });
    }
    group.finish();
}

fn bench_step(c: &mut Criterion) {
    let schemes: [(&'static str, Scheme); 2] = [
        ("lumped", Scheme::Lumped),
        ("floor", Scheme::LumpedFloor { floor: 0.1 }),
    ];
    let mut group = c.benchmark_group("step");
    for n in sizes() {
        let disc = ball(n);
        let points = disc.points.len();
        let nodes = disc.nodes.len();
        group.throughput(Throughput::Elements(points as u64));
        if points > 200_000 {
            group.sample_size(10);
            group.warm_up_time(Duration::from_millis(100));
            group.measurement_time(Duration::from_secs(10));
        } else if points > 20_000 {
            group.sample_size(10);
            group.warm_up_time(Duration::from_secs(1));
            group.measurement_time(Duration::from_secs(6));
        } else {
            group.sample_size(20);
            group.warm_up_time(Duration::from_secs(1));
            group.measurement_time(Duration::from_secs(4));
        }
        for (name, scheme) in schemes {
            let mut settings = Settings {
                scheme,
                ..Settings::default()
            };
            if let Some(rb) = std::env::var("OTM_BENCH_RB")
                .ok()
                .and_then(|v| v.parse().ok())
            {
                settings.rebuild_tolerance = rb;
            }
            let mut s = Solver::new(Setup {
                discretisation: disc.clone(),
                density: 1.0,
                kappa: 1.0,
                container: Container::Ball {
                    center: Vector::<3>::zeros(),
                    radius: 7.0,
                },
                advection: Advection::None,
                settings,
            })
            .expect("valid setup");
            // The first step after construction or reset: list build, cold Newton (untimed).
            s.step().expect("first step");
            if std::env::var_os("OTM_BENCH_CPU").is_some() {
                // Load-robust A/B numbers: process CPU time over all threads, median of 9 steps.
                let rebuilds = s.report().rebuilds;
                let runs: Vec<f64> = (0..9)
                    .map(|_| {
                        let t = cpu_seconds();
                        s.step().expect("step");
                        cpu_seconds() - t
                    })
                    .collect();
                let r = s.report();
                let st = r.stage_seconds;
                println!(
                    "step/{name}/{points}: {:.0} ns CPU per MP-step (median of 9; {} rebuilds, \
                     K {:.1}, Newton {:.2}); last step's stages [s]: neighbors {:.4} shape \
                     {:.4} fluxes {:.4} update {:.4}",
                    median(runs) * 1e9 / points as f64,
                    r.rebuilds - rebuilds,
                    r.neighbors_mean,
                    r.newton_iterations_mean,
                    st.neighbors,
                    st.shape_functions,
                    st.fluxes,
                    st.update
                );
                continue;
            }
            let mut samples = Vec::new();
            let mut neighbors_mean = 0.0;
            group.bench_function(BenchmarkId::new(name, points), |b| {
                b.iter_custom(|iters| {
                    let mut timed = Duration::ZERO;
                    for _ in 0..iters {
                        if s.time() > 0.05 {
                            s.reset();
                            s.step().expect("first step");
                        }
                        let rebuilds = s.report().rebuilds;
                        let t = Instant::now();
                        let r = s.step().expect("step");
                        let dt = t.elapsed();
                        timed += dt;
                        neighbors_mean = r.neighbors_mean;
                        samples.push(StepSample {
                            seconds: dt.as_secs_f64(),
                            stages: r.stage_seconds,
                            newton_mean: r.newton_iterations_mean,
                            rebuilt: r.rebuilds > rebuilds,
                        });
                    }
                    timed
                })
            });
            ROWS.lock().expect("rows").push(Row {
                scheme: name,
                nodes,
                points,
                neighbors_mean,
                samples,
            });
        }
    }
    group.finish();
}

fn table() -> String {
    let rows = ROWS.lock().expect("rows");
    let mut out = String::from(
        "| scheme | nodes / MPs | K mean | steps | MP-steps/s (median) | ns per MP-step | \
         neighbors | shape | fluxes | update | other | Newton it. | rebuilt |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows.iter() {
        let med_t = median(r.samples.iter().map(|s| s.seconds).collect());
        let share = |f: &dyn Fn(&StageTimes) -> f64| {
            median(r.samples.iter().map(|s| f(&s.stages) / s.seconds).collect()) * 100.0
        };
        let nb = share(&|t| t.neighbors);
        let sh = share(&|t| t.shape_functions);
        let fl = share(&|t| t.fluxes);
        let up = share(&|t| t.update);
        // Wall time of the step outside the timed stages (dt limits, accept/commit, report).
        let other = median(
            r.samples
                .iter()
                .map(|s| {
                    let t = &s.stages;
                    let staged =
                        t.neighbors + t.shape_functions + t.fluxes + t.update + t.advection;
                    1.0 - staged / s.seconds
                })
                .collect(),
        ) * 100.0;
        let newton = median(r.samples.iter().map(|s| s.newton_mean).collect());
        let rebuilt =
            r.samples.iter().filter(|s| s.rebuilt).count() as f64 / r.samples.len().max(1) as f64;
        out += &format!(
            "| {} | {} / {} | {:.1} | {} | {:.3e} | {:.0} | {:.0} % | {:.0} % | {:.0} % | {:.0} % | {:.0} % | {:.2} | {:.0} % |\n",
            r.scheme,
            r.nodes,
            r.points,
            r.neighbors_mean,
            r.samples.len(),
            r.points as f64 / med_t,
            med_t * 1e9 / r.points as f64,
            nb,
            sh,
            fl,
            up,
            other,
            newton,
            rebuilt * 100.0,
        );
    }
    out
}

/// Whether a group can match the command-line filters (criterion filters the benchmarks, but
/// the meshes and solvers of a skipped group would still be built).
fn wanted(group: &str) -> bool {
    // Criterion's options that take a value (the value is not a filter).
    const VALUED: [&str; 14] = [
        "--save-baseline",
        "--baseline",
        "--baseline-lenient",
        "--load-baseline",
        "--sample-size",
        "--warm-up-time",
        "--measurement-time",
        "--nresamples",
        "--noise-threshold",
        "--confidence-level",
        "--significance-level",
        "--profile-time",
        "--color",
        "--plotting-backend",
    ];
    let mut filters = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if VALUED.contains(&a.as_str()) {
            args.next();
        } else if !a.starts_with('-') {
            filters.push(a);
        }
    }
    filters.is_empty()
        || filters
            .iter()
            .any(|f| f.starts_with(group) || group.starts_with(f.as_str()))
}

/// The scenes of `bench_scene`: file, warm-up time (the state the timed steps start from:
/// past the first contact with the walls) and the time after which the run is reset \[s\].
const SCENES: [(&str, f64, f64); 3] = [
    ("bucket", 2.0, 6.0),
    ("hollow_cylinder", 2.0, 6.0),
    ("annulus_2d", 1.0, 5.0),
];

/// One natural step (the solver's own dt) of each paper scene as the node runs it, from a
/// warmed-up state; `scene/<name>` in criterion's output.
fn bench_scene(c: &mut Criterion) {
    let mut group = c.benchmark_group("scene");
    group.sample_size(20);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(5));
    for (name, warm, reset_after) in SCENES {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("config/scenes")
            .join(format!("{name}.yaml"));
        let scene = otm_sim::config::scene::Scene::load(&path).expect("scene file");
        let mut s = scene.build().expect("scene builds");
        s.advance(warm).expect("warm-up");
        group.throughput(Throughput::Elements(s.point_count() as u64));
        group.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut timed = Duration::ZERO;
                for _ in 0..iters {
                    if s.time() > reset_after {
                        s.reset();
                        s.advance(warm).expect("warm-up");
                    }
                    let t = Instant::now();
                    s.step().expect("step");
                    timed += t.elapsed();
                }
                timed
            })
        });
    }
    group.finish();
}

fn main() {
    // The allocator settings of the `otm_sim` binary (app::allocator): steps measured as run.
    otm_sim::app::allocator::tune();
    // No plots: they need system fonts that a fresh machine does not have.
    let mut c = Criterion::default().without_plots().configure_from_args();
    if wanted("scene") {
        bench_scene(&mut c);
    }
    if wanted("shape") {
        bench_shape(&mut c);
    }
    if wanted("step") {
        bench_step(&mut c);
    }
    c.final_summary();
    if !ROWS.lock().expect("rows").is_empty() {
        let t = table();
        println!("\n{t}");
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/otm_bench_steps.md");
        if let Err(e) = std::fs::write(&path, &t) {
            eprintln!("could not write {}: {e}", path.display());
        }
    }
}
