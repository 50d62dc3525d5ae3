//! The paper's scenes (issue 3): scene files, exactness of advection, the splitting identity,
//! and concave walls. The extremes matrix is in `extremes.rs`.

use otm_sim::config::scene::Scene;
use otm_sim::solver::advection::Advection;
use otm_sim::solver::{AnySolver, Solver, Vector};

pub fn scene(name: &str) -> Scene {
    Scene::load(format!(
        "{}/config/scenes/{name}.yaml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .expect("scene file")
}

pub fn solver3(sc: &Scene) -> Solver<3> {
    match sc.build().expect("scene builds") {
        AnySolver::D3(s) => *s,
        AnySolver::D2(_) => panic!("expected a 3-D scene"),
    }
}

pub fn solver2(sc: &Scene) -> Solver<2> {
    match sc.build().expect("scene builds") {
        AnySolver::D2(s) => *s,
        AnySolver::D3(_) => panic!("expected a 2-D scene"),
    }
}

fn with_kappa(name: &str, kappa: f64) -> Scene {
    let mut sc = scene(name);
    sc.file.kappa = kappa;
    sc
}

/// Every node and MP inside the container.
pub fn all_inside<const D: usize>(s: &Solver<D>) -> Result<(), String> {
    let c = s.container();
    if let Some(i) = s.nodes().iter().position(|x| !c.contains(x)) {
        return Err(format!("node {i} at {:?} outside", s.nodes()[i]));
    }
    if let Some(p) = s.points().iter().position(|x| !c.contains(x)) {
        return Err(format!("MP {p} at {:?} outside", s.points()[p]));
    }
    Ok(())
}

#[test]
fn scene_files_build_near_the_papers_counts() {
    for name in ["hollow_cylinder", "bucket"] {
        let s = solver3(&scene(name));
        let (n, m) = (s.nodes().len(), s.points().len());
        // The paper: 723 / 2,215; a uniform mesh cannot have both (see the scene file's note).
        assert!((500..=800).contains(&n), "{name}: {n} nodes");
        assert!((2000..=3300).contains(&m), "{name}: {m} MPs");
        all_inside(&s).unwrap();
        // The mass is the ball's: rho0 4/3 pi 0.125^3 (the mesh is volume-exact to round-off).
        let ball = 4.0 / 3.0 * std::f64::consts::PI * 0.125_f64.powi(3);
        assert!((s.report().total_mass - ball).abs() < 1e-12 * ball);
    }
    for name in ["disc_2d", "annulus_2d", "swirl"] {
        let s = solver2(&scene(name));
        all_inside(&s).unwrap();
    }
    assert!(
        scene("hollow_cylinder")
            .container::<3>()
            .unwrap()
            .min_concave_radius()
            == Some(0.25)
    );
}

/// kappa = 0, 10 revolutions at omega = 4: every position within 1e-10 of the radius of the
/// exact rotation of its start; volumes and densities bitwise unchanged.
#[test]
fn pure_rotation_of_the_hollow_cylinder_is_exact() {
    let mut s = solver3(&with_kappa("hollow_cylinder", 0.0));
    let (n0, p0, v0, d0) = (
        s.nodes().to_vec(),
        s.points().to_vec(),
        s.volumes().to_vec(),
        s.densities(),
    );
    let omega = 4.0;
    let t_end = 10.0 * 2.0 * std::f64::consts::PI / omega;
    let ticks = 471; // ~1/30 s, a node's publishing tick
    let mut worst = 0.0_f64;
    for _ in 0..ticks {
        s.advance(t_end / ticks as f64).unwrap();
        all_inside(&s).unwrap();
    }
    let a = omega * s.time();
    let (c, si) = (a.cos(), a.sin());
    let rot = |x: &Vector<3>| Vector::<3>::new(c * x[0] - si * x[1], si * x[0] + c * x[1], x[2]);
    for (x, x0) in s.points().iter().zip(&p0).chain(s.nodes().iter().zip(&n0)) {
        worst = worst.max((x - rot(x0)).norm() / 0.5);
    }
    eprintln!("pure rotation, 10 revolutions in {ticks} steps: max |x - R x0| / R_o = {worst:e}");
    // 471 compositions of a rotation, each exact to a few ulps: ~1e-13 expected; 1e-10 is the
    // issue's bound.
    assert!(worst < 1e-10, "{worst:e}");
    assert_eq!(s.volumes(), &v0[..]);
    assert_eq!(s.densities(), d0);
    assert_eq!(s.report().points_projected, 0);
}

/// The swirl reversed at T/2: at T every MP is back at its start to the integrator's tolerance.
#[test]
fn swirl_returns_every_point_at_the_period() {
    let mut s = solver2(&scene("swirl"));
    let p0 = s.points().to_vec();
    let v0 = s.volumes().to_vec();
    let Advection::Swirl { period, .. } = *s.advection() else {
        panic!("swirl scene")
    };
    for _ in 0..40 {
        s.advance(period / 40.0).unwrap();
        all_inside(&s).unwrap();
    }
    // 40 additions of period / 40: the clock may end an ulp or two from T.
    assert!((s.time() - period).abs() < 1e-14 * period);
    let worst = s
        .points()
        .iter()
        .zip(&p0)
        .map(|(x, x0)| (x - x0).norm())
        .fold(0.0, f64::max);
    let vol = s
        .volumes()
        .iter()
        .zip(&v0)
        .map(|(v, v0)| (v / v0 - 1.0).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "swirl after one period in 40 steps: max |x - x0| = {worst:e} (scale 1), max |v/v0 - 1| = {vol:e}"
    );
    // Tolerance 1e-10 per DP5 step relative to the scale; 40 composed maps, each with tens of
    // internal steps over the spiral's stretch: 1e-8 leaves room, the measured value is printed.
    assert!(worst < 1e-8, "{worst:e}");
    assert!(vol < 1e-8, "{vol:e}");
}

/// Advection-diffusion with a rigid rotation equals diffusion alone followed by the rotation (the
/// splitting is exact for a rigid motion whose container is invariant).
#[test]
fn rotation_commutes_with_diffusion() {
    let mut a = solver3(&with_kappa("hollow_cylinder", 1e-3));
    let mut sc = with_kappa("hollow_cylinder", 1e-3);
    sc.file.advection = otm_sim::config::scene::AdvectionSpec::None;
    let mut b = solver3(&sc);
    let t = 0.5;
    a.advance(t).unwrap();
    b.advance(t).unwrap();
    assert_eq!(a.report().step, b.report().step, "same step sequence");
    let ang = 4.0 * t;
    let (c, si) = (ang.cos(), ang.sin());
    let rot = |x: &Vector<3>| Vector::<3>::new(c * x[0] - si * x[1], si * x[0] + c * x[1], x[2]);
    let dx = a
        .points()
        .iter()
        .zip(b.points())
        .map(|(x, y)| (x - rot(y)).norm())
        .fold(0.0, f64::max);
    let drho = a
        .densities()
        .iter()
        .zip(b.densities())
        .map(|(x, y)| (x / y - 1.0).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "rotation + diffusion vs diffusion then rotation, {} steps: max |dx| = {dx:e} m, max |drho/rho| = {drho:e}",
        a.report().step
    );
    // Round-off: the rotated problem sums the same terms in a rotated frame (neighbour order
    // from a rotated tree); FINDINGS measured 4e-15 in x and 3e-14 in rho over 400 steps.
    assert!(dx < 1e-12, "{dx:e}");
    assert!(drho < 1e-10, "{drho:e}");
}

/// The paper's under-resolved case (Fig. 6: kappa = 0.01, MPs spilling through the inner wall):
/// here no node and no MP is outside after any step, mass stays bitwise, and MPs the concave wall
/// let through are counted.
#[test]
fn concave_wall_keeps_everything_inside_at_the_papers_kappa() {
    let mut s = solver3(&with_kappa("hollow_cylinder", 0.01));
    let m0 = s.report().total_mass;
    while s.time() < 1.0 {
        s.step_until(1.0).unwrap();
        all_inside(&s).unwrap();
        assert_eq!(s.report().points_outside, 0);
    }
    assert_eq!(s.report().total_mass, m0);
    eprintln!(
        "hollow cylinder kappa = 0.01 to t = 1: {} steps, {} MPs put back on the wall (last move {:e} m), under-resolved: {}",
        s.report().step,
        s.report().points_projected,
        s.report().max_spill,
        s.report().under_resolved
    );
}

/// The resolution criterion: the paper's mesh at the start is resolved (predicted spill below a
/// tenth of a spacing); a 0.06 m mesh (2.2x coarser) at a concave wall of radius 0.1 m is not.
#[test]
fn under_resolution_is_detected() {
    let mut fine = solver3(&with_kappa("hollow_cylinder", 1e-3));
    fine.step().unwrap();
    assert!(!fine.report().under_resolved);
    let mut sc = with_kappa("hollow_cylinder", 1e-3);
    sc.file.initial.mesh = otm_sim::config::scene::MeshSpec::Uniform { spacing: 0.06 };
    sc.file.container = otm_sim::config::scene::ContainerSpec::SquareRing {
        inner_radius: 0.1,
        outer_radius: 0.5,
        z_min: -0.125,
        z_max: 0.125,
    };
    sc.file.initial.center = vec![0.225, 0.0, 0.0];
    let mut coarse = solver3(&sc);
    let mut flagged = false;
    for _ in 0..5 {
        coarse.step().unwrap();
        flagged |= coarse.report().under_resolved;
        all_inside(&coarse).unwrap();
    }
    assert!(
        flagged,
        "a 0.06 m mesh at a 0.1 m concave wall must be flagged"
    );
}
