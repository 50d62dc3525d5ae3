//! Volume bookkeeping of a scene over time (development aid for issue 12):
//!
//! ```text
//! cargo run --release --example volume_probe -- config/scenes/disc_2d.yaml 40 [samples] [-p name:=value ...]
//! ```
//!
//! Prints, at `samples` times, the summed MP volume `sum v_p`, the volume enclosed by the
//! initial mesh's boundary through the moved nodes, the container's volume, and the density
//! spread (std/mean of m_p / v_p).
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
    // OTM_INTEGRATION=consistent switches the gradient integration (development aid).
    if std::env::var("OTM_INTEGRATION").as_deref() == Ok("consistent") {
        let mut s = solver.settings().clone();
        s.integration = otm_sim::solver::Integration::Consistent;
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
    let cv = solver.container_volume();
    println!("# {path}: container volume {cv:.6}");
    println!(
        "{:>8} {:>7} {:>10} {:>10} {:>8} {:>8} {:>9}",
        "t", "steps", "sum_v", "enclosed", "sum/C", "encl/C", "std/mean"
    );
    for k in 1..=samples {
        let t = until * k as f64 / samples as f64;
        while solver.time() < t {
            solver.step_until(t)?;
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
        println!(
            "{:8.3} {:7} {:10.6} {:10.6} {:8.4} {:8.4} {:9.4}",
            t,
            r.step,
            r.occupied_volume,
            r.enclosed_volume,
            r.occupied_volume / cv,
            r.enclosed_volume / cv,
            var.sqrt() / mean
        );
    }
    Ok(())
}
