//! Where the nodes of a walled 3-D scene go (development aid for the wall's node sink, docs/numerics.md "The wall"):
//!
//! ```text
//! cargo run --release --example wall_nodes -- config/scenes/bucket.yaml 60 6
//! ```
//!
//! Every `EVERY` seconds of simulation time up to `UNTIL`: how many nodes lie on the wall (within
//! 1e-9 of the bounding radius), their nearest-node distances against the interior nodes', and
//! the smallest MP support spacing `h_p` (distance to the 4th nearest node, what eq. 46 takes),
//! with that MP's distance to the wall.
use otm_sim::config::scene::Scene;

fn nearest(x: &[f64; 3], set: &[[f64; 3]], k: usize, skip_self: bool) -> f64 {
    let mut d: Vec<f64> = set
        .iter()
        .map(|y| ((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2) + (x[2] - y[2]).powi(2)).sqrt())
        .filter(|&d| !(skip_self && d == 0.0))
        .collect();
    d.sort_by(f64::total_cmp);
    d[k - 1]
}

fn quantiles(mut v: Vec<f64>) -> String {
    if v.is_empty() {
        return "-".into();
    }
    v.sort_by(f64::total_cmp);
    let q = |f: f64| v[((v.len() - 1) as f64 * f) as usize];
    format!("min {:.4} p10 {:.4} med {:.4}", q(0.0), q(0.1), q(0.5))
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let scene = Scene::load(&args[1])?;
    let until: f64 = args[2].parse()?;
    let every: f64 = args[3].parse()?;
    let container = scene.container::<3>()?;
    let mut solver = scene.build()?;
    let reach = 1e-9 * container.bounding_radius();
    let mut t = 0.0;
    while t < until {
        t = (t + every).min(until);
        solver.advance(t - solver.time())?;
        let snap = solver.snapshot();
        let on_wall: Vec<bool> = snap
            .nodes
            .iter()
            .map(|x| {
                container
                    .signed_distance(&otm_sim::solver::Vector::<3>::from(*x))
                    .abs()
                    <= reach
            })
            .collect();
        let nn: Vec<f64> = snap
            .nodes
            .iter()
            .map(|x| nearest(x, &snap.nodes, 1, true))
            .collect();
        let wall_nn: Vec<f64> = nn
            .iter()
            .zip(&on_wall)
            .filter(|p| *p.1)
            .map(|p| *p.0)
            .collect();
        let inner_nn: Vec<f64> = nn
            .iter()
            .zip(&on_wall)
            .filter(|p| !*p.1)
            .map(|p| *p.0)
            .collect();
        let (mut hmin, mut at) = (f64::INFINITY, 0.0);
        for x in &snap.points {
            let h = nearest(x, &snap.nodes, 4, false);
            if h < hmin {
                hmin = h;
                at = -container.signed_distance(&otm_sim::solver::Vector::<3>::from(*x));
            }
        }
        let r = solver.report();
        println!(
            "t={t:5.1} dt={:.4} wall nodes {:3}/{}: nn {} | interior nn {} | h_min {hmin:.4} at {at:.4} from the wall",
            r.dt,
            wall_nn.len(),
            snap.nodes.len(),
            quantiles(wall_nn),
            quantiles(inner_nn)
        );
    }
    Ok(())
}
