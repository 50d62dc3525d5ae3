//! Stability at the extremes: a matrix of runs in the hollow cylinder (the concave
//! container, on a coarse mesh so that the whole matrix runs in well under a minute on 2 cores),
//! each of which must end with finite state, no inverted MP, no MP or node outside the container
//! and the mass bitwise conserved, having reached its end time exactly. Cases that cannot run
//! must be refused before the first step.

use otm_sim::config::model::Field;
use otm_sim::config::params_file::ParamValue;
use otm_sim::config::scene::{MeshSpec, Scene};
use otm_sim::solver::{AnySolver, Discretisation, Setup, Solver, Vector, walls};

use super::scenes::{all_inside, scene};

/// Coarse hollow cylinder (spacing 0.05 m: ~100 nodes / ~430 MPs) with the given physics.
fn coarse(kappa: f64, omega: f64, gamma: f64) -> Scene {
    let mut sc = scene("hollow_cylinder");
    sc.file.initial.mesh = MeshSpec::Uniform { spacing: 0.05 };
    sc.file.kappa = kappa;
    sc.file.advection = Field::Rigid {
        angular_velocity: [0.0, 0.0, omega],
        center: [0.0; 3],
        velocity: [0.0; 3],
    };
    sc.file.solver.set("gamma", ParamValue::Double(gamma));
    sc
}

/// The solver of `sc` with the time-step factor `dt_factor`, handed to the solver in the typed
/// physics (`Scene::build_with`, checked by `Settings::validate`: any finite factor > 0). The
/// matrix goes past the parameter's declared range [1e-4, 10] (which a scene file's `solver:`
/// and `-p` are held to) on purpose: it is about the solver's own limits, not the interface's.
fn solver_at(sc: &Scene, dt_factor: f64) -> Solver<3> {
    let mut physics = sc.physics().expect("the scene's physics");
    physics.solver.dt_factor = dt_factor;
    match sc.build_with(&physics).expect("scene builds") {
        AnySolver::D3(s) => *s,
        AnySolver::D2(_) => panic!("expected a 3-D scene"),
    }
}

/// End time: long enough for the material to spread over its own radius (kappa t = 2 R0^2,
/// R0 = 0.125 m), at most 1 s.
fn end_time(kappa: f64) -> f64 {
    if kappa > 0.0 {
        (2.0 * 0.125 * 0.125 / kappa).min(1.0)
    } else {
        1.0
    }
}

/// Runs to `t_end` in 5 fixed ticks (advance substeps) and checks every invariant after each.
fn run_and_check(s: &mut Solver<3>, t_end: f64, label: &str) -> (u64, u64) {
    let m0 = s.report().total_mass;
    let masses = s.masses().to_vec();
    let tick = t_end / 5.0;
    for k in 1..=5 {
        s.advance(tick)
            .unwrap_or_else(|e| panic!("{label}: tick {k}: {e}"));
        let target = tick * k as f64;
        // advance() ends exactly on its target; the targets are sums of ticks (ulps apart).
        assert!(
            (s.time() - target).abs() <= 1e-12 * target,
            "{label}: t = {} after tick {k} (target {target})",
            s.time()
        );
        let finite = s
            .nodes()
            .iter()
            .chain(s.points())
            .all(|x| x.iter().all(|c| c.is_finite()))
            && s.volumes().iter().all(|v| v.is_finite() && *v > 0.0);
        assert!(finite, "{label}: non-finite state or non-positive volume");
        assert!(s.report().min_det_f > 0.0, "{label}: inverted MP");
        all_inside(s).unwrap_or_else(|e| panic!("{label}: {e}"));
        assert_eq!(s.masses(), &masses[..], "{label}: masses changed");
        assert_eq!(s.report().total_mass, m0, "{label}: total mass changed");
    }
    (s.report().step, s.report().points_projected)
}

#[test]
fn kappa_and_omega_matrix() {
    for kappa in [0.0, 1e-12, 1e-3, 10.0, 1e3] {
        for omega in [0.0, 4.0, 400.0] {
            let label = format!("kappa = {kappa:e}, omega = {omega}");
            let mut s = solver_at(&coarse(kappa, omega, 1.8), 0.25);
            let (steps, projected) = run_and_check(&mut s, end_time(kappa), &label);
            eprintln!(
                "{label}: ok, t = {:.3e} s in {steps} steps, {projected} MPs put back, under-resolved {}",
                s.time(),
                s.report().under_resolved
            );
        }
    }
}

#[test]
fn gamma_matrix() {
    for gamma in [0.5, 1.8, 6.0] {
        for kappa in [1e-3, 10.0] {
            let label = format!("gamma = {gamma}, kappa = {kappa:e}");
            let mut s = solver_at(&coarse(kappa, 4.0, gamma), 0.25);
            let (steps, projected) = run_and_check(&mut s, end_time(kappa), &label);
            eprintln!(
                "{label}: ok in {steps} steps, {projected} MPs put back, fallbacks {}, growths {}",
                s.report().newton_fallbacks,
                s.report().neighborhood_growths
            );
        }
    }
}

/// Time-step factor far below, at and far above the stable limit (docs/numerics.md#stability: folds from c ~ 2.5-4
/// on the node spacing): above, the displacement limit and step rejection keep it stable.
#[test]
fn time_step_factor_below_at_and_above_the_stable_limit() {
    for c in [0.02, 0.25, 4.0, 100.0] {
        let label = format!("dt_factor = {c}");
        let mut s = solver_at(&coarse(10.0, 400.0, 1.8), c);
        let (steps, _) = run_and_check(&mut s, end_time(10.0), &label);
        eprintln!(
            "{label}: ok in {steps} steps, rejected {}, shortened {}, last dt {:.3e} (diffusive limit {:.3e}, displacement {:.3e})",
            s.report().rejected_steps,
            s.report().shortened_steps,
            s.report().dt,
            s.report().dt_limit_diffusive,
            s.report().dt_limit_displacement
        );
    }
}

/// The coarse scene's setup, for cases that edit the discretisation.
fn setup(kappa: f64) -> Setup<3> {
    let sc = coarse(kappa, 4.0, 1.8);
    let container = sc.container::<3>().unwrap();
    let mut d = sc.discretisation::<3>().unwrap();
    walls::fit_initial_nodes(&container, &mut d.nodes, 0.01).unwrap();
    Setup {
        discretisation: d,
        density: 1.0,
        kappa,
        container,
        advection: sc.advection::<3>().unwrap(),
        settings: sc.settings().unwrap(),
    }
}

#[test]
fn coincident_nodes_an_mp_outside_the_hull_and_a_single_mp() {
    // Ten nodes duplicated (bitwise twins).
    let mut su = setup(1e-3);
    let twins: Vec<Vector<3>> = su.discretisation.nodes[..10].to_vec();
    su.discretisation.nodes.extend(twins);
    let mut s = Solver::new(su).unwrap();
    run_and_check(&mut s, 1.0, "coincident nodes");
    // An MP inside the container but outside the hull of the nodes (beyond the ball's surface).
    let mut su = setup(1e-3);
    su.discretisation
        .points
        .push(Vector::<3>::new(0.375 + 0.124, 0.0, 0.1));
    su.discretisation.volumes.push(1e-7);
    let mut s = Solver::new(su).unwrap();
    run_and_check(&mut s, 1.0, "MP outside the hull");
    eprintln!(
        "MP outside the hull: fallbacks {}, growths {}",
        s.report().newton_fallbacks,
        s.report().neighborhood_growths
    );
    // A single MP in one tetrahedron.
    let c = Vector::<3>::new(0.375, 0.0, 0.0);
    let h = 0.05;
    let nodes = vec![
        c + Vector::<3>::new(h, h, h),
        c + Vector::<3>::new(h, -h, -h),
        c + Vector::<3>::new(-h, h, -h),
        c + Vector::<3>::new(-h, -h, h),
    ];
    let mut su = setup(1e-3);
    su.discretisation = Discretisation {
        nodes,
        points: vec![c],
        volumes: vec![8.0 * h * h * h / 3.0],
        boundary: Vec::new(),
    };
    let mut s = Solver::new(su).unwrap();
    run_and_check(&mut s, 1.0, "single MP");
}

/// The scene 1e3 times larger and 1e3 times smaller (lengths x L, kappa x L^2, same times):
/// positions / L equal the unit scene's to round-off.
#[test]
fn scale_invariance() {
    let run = |l: f64| -> Vec<Vector<3>> {
        let mut su = setup(1e-3 * l * l);
        let d = &mut su.discretisation;
        for x in d.nodes.iter_mut().chain(d.points.iter_mut()) {
            *x *= l;
        }
        for v in &mut d.volumes {
            *v *= l * l * l;
        }
        su.container = otm_sim::solver::container::Container::SquareRing {
            inner_radius: 0.25 * l,
            outer_radius: 0.5 * l,
            z_min: -0.125 * l,
            z_max: 0.125 * l,
        };
        let mut s = Solver::new(su).unwrap();
        run_and_check(&mut s, 1.0, &format!("scale {l:e}"));
        s.points().iter().map(|x| x / l).collect()
    };
    let unit = run(1.0);
    for l in [1e3, 1e-3] {
        let scaled = run(l);
        let worst = unit
            .iter()
            .zip(&scaled)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        eprintln!("scale {l:e}: max |x/L - x_unit| = {worst:e} m");
        // Scaling by a power of ten is not exact in binary: each step rounds differently, and the
        // differences stay at round-off of the positions (0.5 m) times the number of steps.
        assert!(worst < 1e-10, "scale {l:e}: {worst:e}");
    }
}

/// Cases that cannot run: refused by `Solver::new` / `advance`, with the number in the message,
/// before any step.
#[test]
fn impossible_cases_are_refused_before_the_first_step() {
    let msg = |su: Setup<3>| match Solver::new(su) {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    };
    for k in [f64::NAN, -1e-3, f64::INFINITY] {
        let m = msg(setup(k));
        assert!(m.contains("kappa"), "{m}");
    }
    let mut su = setup(1e-3);
    su.settings.gamma = 0.0;
    assert!(msg(su).contains("gamma"));
    let mut su = setup(1e-3);
    su.settings.dt_factor = f64::NAN;
    assert!(msg(su).contains("dt_factor"));
    let mut su = setup(1e-3);
    su.discretisation.nodes.truncate(3);
    assert!(msg(su).contains("3 nodes"));
    let mut su = setup(1e-3);
    su.discretisation.nodes[0] = Vector::<3>::new(0.1, 0.0, 0.0); // in the hole
    assert!(msg(su).contains("outside the container"));
    let mut su = setup(1e-3);
    su.discretisation.points.clear();
    su.discretisation.volumes.clear();
    assert!(msg(su).contains("no material points"));
    let mut su = setup(1e-3);
    su.discretisation.volumes[0] = 0.0;
    assert!(msg(su).contains("volume"));
    let mut s = Solver::new(setup(1e-3)).unwrap();
    assert!(s.advance(f64::INFINITY).is_err());
    assert!(s.advance(-1.0).is_err());
    assert_eq!(s.report().step, 0);
    // A ball well outside the container is a scene error, not a run.
    let mut sc = scene("hollow_cylinder");
    sc.file.initial.center = vec![0.0, 0.0, 0.0];
    let e = sc.build().err().expect("refused").to_string();
    assert!(e.contains("outside the container"), "{e}");
}
