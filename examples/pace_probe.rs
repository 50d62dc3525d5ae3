//! The node's pacing without a network: a scene advanced tick by tick through the node's
//! simulation (`ros::simulation::SolverSim`, the `Pacer`), to reproduce in a plain process what
//! a node run met (docs/numerics.md, shape functions). On a failed tick it prints the failing
//! MP's position and its 16 nearest nodes, then retries the tick.
//!
//!   cargo run --release --example pace_probe -- SCENE UNTIL [RATE_HZ]
//!
//! `BUDGET_MS=B` gives each tick a deadline of 0.3-1 B ms (as the node's budget: the tick stops
//! stepping when the next step would pass it; wall-clock dependent, so not deterministic unless
//! every tick is cut after one step); `JITTER=C` makes tick k ask for (0.6 + 0.4 frac(k C)) of a
//! period (deterministic).
use otm_sim::config::scene::Scene;
use otm_sim::ros::tick_loop::Simulation;
fn main() -> anyhow::Result<()> {
    otm_sim::app::allocator::tune();
    let args: Vec<String> = std::env::args().collect();
    let scene = Scene::load(&args[1])?;
    let until: f64 = args[2].parse()?;
    let rate: f64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(30.0);
    let (mut sim, _) = otm_sim::ros::simulation::SolverSim::from_loaded(&scene)?;
    let env = |name: &str| -> anyhow::Result<Option<f64>> {
        Ok(std::env::var(name).ok().map(|v| v.parse()).transpose()?)
    };
    let (jitter_c, budget) = (env("JITTER")?, env("BUDGET_MS")?);
    let mut ticks = 0u64;
    while sim.summary().time < until {
        let jitter = jitter_c.map_or(1.0, |c| 0.6 + 0.4 * ((ticks as f64) * c).fract());
        let res = match budget {
            Some(ms) => {
                let frac = 0.3 + 0.7 * ((ticks as f64) * 0.754_877_666).fract();
                let deadline = std::time::Instant::now()
                    + std::time::Duration::from_secs_f64(ms * frac * 1e-3);
                sim.advance_within(jitter / rate, deadline).map(|_| 0)
            }
            None => sim.advance(jitter / rate),
        };
        if let Err(e) = res {
            println!("tick {ticks}: {e}");
            let snap = sim.snapshot();
            let msg = e.to_string();
            let p: usize = msg
                .split("material point ")
                .nth(1)
                .and_then(|r| r.split(' ').next())
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
            let x = snap.points[p];
            println!(
                "MP {p} at {x:?}, r = {}",
                (x[0] * x[0] + x[1] * x[1]).sqrt()
            );
            let mut d: Vec<(f64, usize)> = snap
                .nodes
                .iter()
                .enumerate()
                .map(|(a, n)| {
                    (
                        ((n[0] - x[0]).powi(2) + (n[1] - x[1]).powi(2) + (n[2] - x[2]).powi(2))
                            .sqrt(),
                        a,
                    )
                })
                .collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0));
            for (dist, a) in d.iter().take(16) {
                let n = snap.nodes[*a];
                println!(
                    "  node {a} at {n:?} dist {dist:e} r = {}",
                    (n[0] * n[0] + n[1] * n[1]).sqrt()
                );
            }
            // Retry the same tick.
            match sim.advance(jitter / rate) {
                Ok(_) => println!("retry ok"),
                Err(e) => println!("retry: {e}"),
            }
            return Ok(());
        }
        ticks += 1;
    }
    let s = sim.summary();
    let snap = sim.snapshot();
    let sum: f64 = snap.points.iter().map(|p| p.iter().sum::<f64>()).sum();
    println!(
        "ok: {ticks} ticks, t = {}, step {}, checksum {sum:e}",
        s.time, s.step
    );
    Ok(())
}
