//! Volume bookkeeping of a scene over time (development aid for the volume bound, `src/solver/walls.rs`):
//!
//! ```text
//! cargo run --release --example volume_probe -- config/scenes/disc_2d.yaml 40 [samples]
//! ```
//!
//! Prints, at `samples` times, the summed MP volume `sum v_p`, the volume enclosed by the
//! initial mesh's boundary through the moved nodes, both over the container's volume, the largest
//! sum over |C| after any step so far, the mean MP density over M / |C|, the density spread
//! (std/mean of m_p / v_p) and that of the smoothed density (`sm_std`, the cloud default of neighbours), the 5th, 50th and 95th percentiles of
//! the MP densities over M / |C|, the largest MP volume over the median and the MPs put back onto a
//! wall so far (`StepReport::points_projected`). Environment: OTM_INTEGRATION=point|consistent|walls, OTM_GAMMA,
//! OTM_KAPPA, OTM_FLOOR (lumped_floor), OTM_NODAL_AVERAGE=1; OTM_DIAG=T0 prints the largest MP
//! of every step from T0 on (3-D).
use otm_sim::config::scene::Scene;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .map(String::as_str)
        .unwrap_or("config/scenes/disc_2d.yaml");
    let until: f64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(40.0);
    let samples: usize = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(20);
    let scene = Scene::load(path)?;
    let mut solver = scene.build()?;
    // OTM_INTEGRATION=consistent|walls switches the gradient integration, OTM_GAMMA the
    // max-ent locality (`accuracy: precise` is OTM_INTEGRATION=walls OTM_GAMMA=1.2).
    if let Ok(name) = std::env::var("OTM_INTEGRATION") {
        let mut s = solver.settings().clone();
        s.integration = match name.as_str() {
            "point" => otm_sim::solver::Integration::Point,
            "consistent" => otm_sim::solver::Integration::Consistent,
            "walls" => otm_sim::solver::Integration::Walls,
            other => anyhow::bail!("OTM_INTEGRATION: '{other}' is not point, consistent or walls"),
        };
        solver.set_settings(s)?;
    }
    if let Ok(g) = std::env::var("OTM_GAMMA") {
        let mut s = solver.settings().clone();
        s.gamma = g.parse()?;
        solver.set_settings(s)?;
    }
    if let Ok(k) = std::env::var("OTM_KAPPA") {
        solver.set_kappa(k.parse()?)?;
    }
    if let Ok(f) = std::env::var("OTM_FLOOR") {
        let mut s = solver.settings().clone();
        s.scheme = otm_sim::solver::Scheme::LumpedFloor { floor: f.parse()? };
        solver.set_settings(s)?;
    }
    if let Ok(v) = std::env::var("OTM_NODAL_AVERAGE") {
        let mut s = solver.settings().clone();
        if v == "1" {
            s.volume_update = otm_sim::solver::VolumeUpdate::NodalAverage;
        }
        solver.set_settings(s)?;
    }
    if let Ok(t0) = std::env::var("OTM_DIAG") {
        return diag(&mut solver, t0.parse()?, until);
    }
    let cv = solver.container_volume();
    let started = std::time::Instant::now();
    println!("# {path}: container volume {cv:.6}");
    println!(
        "{:>8} {:>7} {:>10} {:>10} {:>8} {:>8} {:>8} {:>9} {:>9} {:>9} {:>6} {:>6} {:>6} {:>8} {:>7}",
        "t",
        "steps",
        "sum_v",
        "enclosed",
        "sum/C",
        "max_sum/C",
        "encl/C",
        "mean/M/C",
        "std/mean",
        "sm_std",
        "p5",
        "p50",
        "p95",
        "vmax/med",
        "mp_proj"
    );
    // The largest sum v_p / |C| over every step so far (the volume bound holds after each).
    let mut max_ratio = 0.0f64;
    for k in 1..=samples {
        let t = until * k as f64 / samples as f64;
        while solver.time() < t {
            let r = solver.step_until(t)?;
            max_ratio = max_ratio.max(r.occupied_volume / cv);
        }
        let r = solver.report();
        let snap = solver.snapshot();
        let n = snap.densities.len() as f64;
        let mean = snap.densities.iter().sum::<f64>() / n;
        let var = snap
            .densities
            .iter()
            .map(|d| (d - mean).powi(2))
            .sum::<f64>()
            / n;
        let smooth = smoothed_spread(&snap);
        // Percentiles of the MP densities over the uniform M / |C|.
        let uniform = r.total_mass / cv;
        let mut rho = snap.densities.clone();
        rho.sort_by(f64::total_cmp);
        let pct = |q: f64| rho[((rho.len() - 1) as f64 * q).round() as usize] / uniform;
        let mut v = snap.volumes.clone();
        v.sort_by(f64::total_cmp);
        let vmax = v.last().copied().unwrap_or(0.0) / v[v.len() / 2];
        println!(
            "{:8.3} {:7} {:10.6} {:10.6} {:8.4} {:9.4} {:8.4} {:8.4} {:9.4} {:9.4} {:6.3} {:6.3} {:6.3} {:8.1} {:7}",
            t,
            r.step,
            r.occupied_volume,
            r.enclosed_volume,
            r.occupied_volume / cv,
            max_ratio,
            r.enclosed_volume / cv,
            mean / (r.total_mass / cv),
            var.sqrt() / mean,
            smooth,
            pct(0.05),
            pct(0.5),
            pct(0.95),
            vmax,
            r.points_projected
        );
    }
    println!("# wall {:.1} s", started.elapsed().as_secs_f64());
    Ok(())
}

/// std/mean of the smoothed density (`solver::smoothing`, the cloud's `density_smoothed` with
/// its default neighbours) over every MP; 2-D scenes (every z = 0) are fitted in the plane.
fn smoothed_spread(snap: &otm_sim::solver::Snapshot) -> f64 {
    use otm_sim::solver::smoothing::{DEFAULT_NEIGHBORS, smoothed_density_all};
    let planar = snap.points.iter().all(|x| x[2] == 0.0);
    let rho = if planar {
        let p2: Vec<[f64; 2]> = snap.points.iter().map(|x| [x[0], x[1]]).collect();
        smoothed_density_all(&p2, &snap.masses, &snap.volumes, DEFAULT_NEIGHBORS)
    } else {
        smoothed_density_all(&snap.points, &snap.masses, &snap.volumes, DEFAULT_NEIGHBORS)
    };
    let n = rho.len() as f64;
    let mean = rho.iter().sum::<f64>() / n;
    let var = rho.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n;
    var.sqrt() / mean
}

/// OTM_DIAG=T0: from t = T0 on, one line per step about the MP with the largest volume over the
/// median (3-D scenes): where it is and what its nodes are (wall distance, V_a, |xi_a|).
fn diag(solver: &mut otm_sim::solver::AnySolver, t0: f64, until: f64) -> anyhow::Result<()> {
    let otm_sim::solver::AnySolver::D3(s) = solver else {
        anyhow::bail!("OTM_DIAG: 3-D scenes only");
    };
    while s.time() < t0 {
        s.step_until(t0)?;
    }
    while s.time() < until {
        s.step_until(until)?;
        let v = s.volumes();
        let mut sorted: Vec<f64> = v.to_vec();
        sorted.sort_by(f64::total_cmp);
        let med = sorted[sorted.len() / 2];
        let nn = s.nodes().len();
        let mut va = vec![0.0; nn];
        let mut sa = vec![otm_sim::solver::Vector::<3>::zeros(); nn];
        for (p, vp) in v.iter().enumerate() {
            let (idx, n, g) = s.shape_functions(p);
            for ((a, w), gr) in idx.iter().zip(n).zip(g) {
                va[*a as usize] += vp * w;
                sa[*a as usize] += gr * *vp;
            }
        }
        let mut vs: Vec<f64> = va.iter().copied().filter(|x| *x > 0.0).collect();
        vs.sort_by(f64::total_cmp);
        let vmed = vs[vs.len() / 2];
        let (p, vmax) = v
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(p, x)| (p, *x))
            .unwrap();
        let x = s.points()[p];
        let r = s.report();
        print!(
            "t {:.4} dt {:.2e} sum/C {:.4} vmax/med {:.1} p {} r {:.4} z {:.4} |",
            s.time(),
            r.dt,
            r.occupied_volume / s.container().volume(),
            vmax / med,
            p,
            x[0].hypot(x[1]),
            x[2]
        );
        let (idx, n, _) = s.shape_functions(p);
        let mut list: Vec<(f64, usize)> =
            idx.iter().zip(n).map(|(a, w)| (*w, *a as usize)).collect();
        list.sort_by(|a, b| b.0.total_cmp(&a.0));
        for (w, a) in list.iter().take(6) {
            let (d, _) = s.container().distance_and_normal(&s.nodes()[*a]);
            print!(
                " [N {:.2} d {:.1e} V/med {:.2} |S|/V {:.1}]",
                w,
                d,
                va[*a] / vmed,
                sa[*a].norm() / va[*a].max(0.1 * vmed)
            );
        }
        println!();
    }
    Ok(())
}
