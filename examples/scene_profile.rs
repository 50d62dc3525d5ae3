//! Per-stage cost of a scene run headless (development aid for docs/performance.md):
//!
//! ```text
//! cargo run --release --example scene_profile -- config/scenes/bucket.yaml 10 [threads]
//! ```
//!
//! Steps the scene to the end time with the solver's own dt (no snapshot intervals) and prints
//! the wall time of each stage, the mean neighbourhood size, Newton iterations, growths and
//! rebuilds. `OTM_NEWTON_TOL=1e-10` sets the shape functions' Newton tolerance (an experiment);
//! `OTM_PAUSE_MS=25` idles that long before each step (as the node between ticks) and then
//! reports the stepping time alone; `OTM_PAUSE_SPIN=main` busy-waits the pause on this thread
//! instead of sleeping, `all` on two threads (no vCPU halts), `warm` sleeps and busy-waits two
//! threads for the last `OTM_PAUSE_WARM_MS` (default 2) of it (docs/ros_performance.md).
//! `OTM_STEP_TIMES=1` prints every step's wall time to stderr (the steady state apart from the
//! first steps, which touch their memory for the first time); `OTM_MAX_STEPS=N` stops after N
//! steps (`tools/bench/flatness.sh`).
use otm_sim::config::scene::Scene;

fn main() -> anyhow::Result<()> {
    // As the binary: the allocator settings of `otm_sim` (app::allocator).
    otm_sim::app::allocator::tune();
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .map(String::as_str)
        .unwrap_or("config/scenes/bucket.yaml");
    let until: f64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(10.0);
    let scene = Scene::load(path)?;
    let mut solver = scene.build()?;
    if let Some(t) = args.get(3) {
        let mut s = solver.settings().clone();
        s.threads = t.parse()?;
        solver.set_settings(s)?;
    }
    // Experiments: the Newton tolerance of the shape functions (not a user parameter).
    if let Ok(t) = std::env::var("OTM_NEWTON_TOL") {
        let mut s = solver.settings().clone();
        s.newton.tolerance = t.parse()?;
        solver.set_settings(s)?;
    }
    let start = std::time::Instant::now();
    let mut st = otm_sim::solver::StageTimes::default();
    let (mut steps, mut k_sum, mut k_max, mut newton, mut failed) =
        (0u64, 0.0, 0usize, 0.0, 0usize);
    // Experiment: idle this long between steps, as the node does between ticks (the cost of a
    // step that starts on cores that were idle).
    let pause = std::env::var("OTM_PAUSE_MS")
        .ok()
        .map(|v| v.parse::<f64>())
        .transpose()?
        .map(|ms| std::time::Duration::from_secs_f64(ms * 1e-3));
    let spin = std::env::var("OTM_PAUSE_SPIN").ok();
    let step_times = std::env::var_os("OTM_STEP_TIMES").is_some();
    let max_steps: u64 = std::env::var("OTM_MAX_STEPS")
        .ok()
        .map(|v| v.parse())
        .transpose()?
        .unwrap_or(u64::MAX);
    let mut stepping = std::time::Duration::ZERO;
    while solver.time() < until && steps < max_steps {
        if let Some(p) = pause {
            match spin.as_deref() {
                // Busy-wait on this thread only, or on every solver thread (no core halts).
                Some("main") => spin_for(p),
                Some("all") => std::thread::scope(|sc| {
                    sc.spawn(|| spin_for(p));
                    spin_for(p);
                }),
                // Sleep, then spin every thread for the last `OTM_PAUSE_WARM_MS`.
                Some("warm") => {
                    let warm = std::time::Duration::from_secs_f64(
                        std::env::var("OTM_PAUSE_WARM_MS")
                            .ok()
                            .and_then(|v| v.parse::<f64>().ok())
                            .unwrap_or(2.0)
                            * 1e-3,
                    )
                    .min(p);
                    std::thread::sleep(p - warm);
                    std::thread::scope(|sc| {
                        sc.spawn(|| spin_for(warm));
                        spin_for(warm);
                    });
                }
                _ => std::thread::sleep(p),
            }
        }
        let began = std::time::Instant::now();
        let r = solver.step_until(until)?;
        let took = began.elapsed();
        stepping += took;
        steps += 1;
        if step_times {
            eprintln!(
                "step {steps}: t = {:.4}, {:.1} ms, K mean {:.1}, rebuilds {}",
                r.time,
                took.as_secs_f64() * 1e3,
                r.neighbors_mean,
                r.rebuilds
            );
        }
        let s = &r.stage_seconds;
        st.advection += s.advection;
        st.neighbors += s.neighbors;
        st.shape_functions += s.shape_functions;
        st.fluxes += s.fluxes;
        st.update += s.update;
        k_sum += r.neighbors_mean;
        k_max = k_max.max(r.neighbors_max);
        newton += r.newton_iterations_mean;
        failed += r.failed_solves;
    }
    // Without the pauses, if any.
    let wall = if pause.is_some() {
        stepping.as_secs_f64()
    } else {
        start.elapsed().as_secs_f64()
    };
    let r = solver.report();
    let n = steps as f64;
    let staged = st.advection + st.neighbors + st.shape_functions + st.fluxes + st.update;
    println!(
        "{path} to t = {}: {steps} steps, {:.3} s wall, {:.2} ms/step, {:.2} us/MP-step ({} MPs, {} nodes)",
        r.time,
        wall,
        1e3 * wall / n,
        1e6 * wall / (n * r.point_count as f64),
        r.point_count,
        r.node_count
    );
    println!(
        "stages [s]: advection {:.3} neighbors {:.3} shape {:.3} fluxes {:.3} update {:.3} other {:.3}",
        st.advection,
        st.neighbors,
        st.shape_functions,
        st.fluxes,
        st.update,
        wall - staged
    );
    println!(
        "K mean {:.1} max {k_max}, newton mean {:.2}, failed solves {failed}, growths {}, rebuilds {}, rejected {}, shortened {}, V {:.5}",
        k_sum / n,
        newton / n,
        r.neighborhood_growths,
        r.rebuilds,
        r.rejected_steps,
        r.shortened_steps,
        r.occupied_volume
    );
    Ok(())
}

/// Busy-waits for `d` (the `OTM_PAUSE_SPIN` experiment: a pause during which the core never
/// halts).
fn spin_for(d: std::time::Duration) {
    let until = std::time::Instant::now() + d;
    while std::time::Instant::now() < until {
        std::hint::spin_loop();
    }
}
