//! Prints the accuracy table (density / position errors against the exact ball).
//!
//! `cargo run --release --example accuracy_table -- [floor] [consistent|walls] [diffusion] [fbar]
//! [c=C] [g=GAMMA] [rb=REBUILD] [tol=CUTOFF] [nt=NEWTON_TOL] [m=coarse,medium,...]`
use otm_sim::mesh::{self, BallMesh, PaperSize};
use otm_sim::solver::{
    advection::Advection, container::Container, exact::DiffusingBall, metrics, *,
};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scheme = if args.iter().any(|a| a == "floor") {
        Scheme::LumpedFloor { floor: 0.1 }
    } else {
        Scheme::Lumped
    };
    let c: f64 = args
        .iter()
        .find_map(|a| a.strip_prefix("c=").map(|v| v.parse().unwrap()))
        .unwrap_or(0.25);
    let gamma: f64 = args
        .iter()
        .find_map(|a| a.strip_prefix("g=").map(|v| v.parse().unwrap()))
        .unwrap_or(1.8);
    let rebuild: f64 = args
        .iter()
        .find_map(|a| a.strip_prefix("rb=").map(|v| v.parse().unwrap()))
        .unwrap_or(0.05);
    let tol: f64 = args
        .iter()
        .find_map(|a| a.strip_prefix("tol=").map(|v| v.parse().unwrap()))
        .unwrap_or(1e-6);
    let newton_tol: Option<f64> = args
        .iter()
        .find_map(|a| a.strip_prefix("nt=").map(|v| v.parse().unwrap()));
    let meshes: Vec<(&str, BallMesh)> = vec![
        ("coarse", BallMesh::Paper(PaperSize::Coarse)),
        ("medium", BallMesh::Paper(PaperSize::Medium)),
        ("fine", BallMesh::Paper(PaperSize::Fine)),
        ("u0.25", BallMesh::Uniform { spacing: 0.25 }),
        ("u0.18", BallMesh::Uniform { spacing: 0.18 }),
        ("u0.12", BallMesh::Uniform { spacing: 0.12 }),
    ];
    let only: Option<String> = args
        .iter()
        .find_map(|a| a.strip_prefix("m=").map(String::from));
    let meshes: Vec<(&str, BallMesh)> = meshes
        .into_iter()
        .filter(|(n, _)| only.as_ref().is_none_or(|o| o.split(',').any(|x| x == *n)))
        .collect();
    println!("{scheme:?} c={c} gamma={gamma} rebuild={rebuild} tol={tol}");
    for (name, kind) in meshes {
        let disc = mesh::ball::<3>(Vector::<3>::zeros(), 1.0, &kind, 1).unwrap();
        let init = disc.points.clone();
        let (nn, nm) = (disc.nodes.len(), disc.points.len());
        let volume_update = if args.iter().any(|a| a == "fbar") {
            VolumeUpdate::NodalAverage
        } else {
            VolumeUpdate::PointJacobian
        };
        let integration = if args.iter().any(|a| a == "consistent") {
            Integration::Consistent
        } else if args.iter().any(|a| a == "walls") {
            Integration::Walls
        } else {
            Integration::Point
        };
        let mut settings = Settings {
            integration,
            scheme,
            volume_update,
            dt_factor: c,
            gamma,
            rebuild_tolerance: rebuild,
            neighbor_tolerance: tol,
            ..Settings::default()
        };
        if let Some(t) = newton_tol {
            settings.newton.tolerance = t;
        }
        if args.iter().any(|a| a == "diffusion") {
            settings.beta_schedule = BetaSchedule::DIFFUSION;
        }
        let mut s = Solver::new(Setup {
            discretisation: disc,
            density: 1.0,
            kappa: 1.0,
            container: Container::Ball {
                center: Vector::<3>::zeros(),
                radius: 7.0,
            },
            advection: Advection::None,
            settings,
        })
        .unwrap();
        let exact = DiffusingBall::<3>::new(Vector::<3>::zeros(), 1.0, 1.0, 1.0).unwrap();
        let t0 = std::time::Instant::now();
        for t in [0.05, 0.2, 0.5] {
            s.advance(t - s.time()).unwrap();
            let e = metrics::ball_errors(&exact, t, &init, s.points(), s.masses(), s.volumes());
            println!(
                "{name:7} {nn:5}/{nm:5} t={t:4} steps={:4} rms={:.4} max={:.3} pos={:.4} vol={:.2} I2={:+.3} detmin={:.3} wall={:.2}s",
                s.report().step,
                e.density_rms,
                e.density_max,
                e.position_rms,
                e.volume_ratio,
                e.second_moment_error,
                s.report().min_det_f,
                t0.elapsed().as_secs_f64()
            );
        }
    }
}
