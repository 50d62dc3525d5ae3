//! The paper's scenes: scene files, exactness of advection, the splitting identity,
//! and concave walls. The extremes matrix is in `extremes.rs`.

use otm_sim::config::scene::Scene;
use otm_sim::solver::advection::Advection;
use otm_sim::solver::{AnySolver, DtLimit, Solver, Vector};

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
        // The paper: 723 / 2,215. The graded mesh of the scene files (625 surface points,
        // interior spacing 0.03875 m, margin 0.6) gives 724 / 2,218 with seed 1; "about" the
        // paper's counts is taken as within 5 %.
        assert!((n as f64 / 723.0 - 1.0).abs() < 0.05, "{name}: {n} nodes");
        assert!((m as f64 / 2215.0 - 1.0).abs() < 0.05, "{name}: {m} MPs");
        eprintln!("{name}: {n} nodes / {m} MPs");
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
    // bound.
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
    sc.file.advection = otm_sim::config::model::Field::None;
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
    // from a rotated tree); the reference implementation (docs/numerics.md) measured 4e-15 in x and 3e-14 in rho over 400 steps.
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
    let mut flagged = 0;
    while s.time() < 1.0 {
        s.step_until(1.0).unwrap();
        all_inside(&s).unwrap();
        assert_eq!(s.report().points_outside, 0);
        flagged += usize::from(s.report().under_resolved);
    }
    assert_eq!(s.report().total_mass, m0);
    // The paper shows spill at this kappa (Fig. 6); the spatial criterion reports it (first at
    // t = 0.16 s on this mesh).
    assert!(flagged > 0, "kappa = 0.01 must be reported under-resolved");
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

/// What a long run did (for the messages).
#[derive(Debug, Default)]
struct LongRun {
    steps: u64,
    under_resolved_steps: u64,
    wall_limited_steps: u64,
    max_spill_ratio: f64,
}

/// Steps `s` to `t_end` one step at a time and checks after **every** step: no node and no MP
/// outside the container, finite positions, positive finite volumes, no inverted MP
/// (min det F > 0), total mass bitwise equal to the start's; at the end, masses bitwise
/// unchanged and the end time reached.
fn run_with_invariants<const D: usize>(s: &mut Solver<D>, t_end: f64, label: &str) -> LongRun {
    let m0 = s.report().total_mass;
    let masses = s.masses().to_vec();
    let mut run = LongRun::default();
    while s.time() < t_end {
        let r = s
            .step_until(t_end)
            .unwrap_or_else(|e| panic!("{label}: {e}"))
            .clone();
        let at = format!("{label}, step {} at t = {:.4} s", r.step, r.time);
        all_inside(s).unwrap_or_else(|e| panic!("{at}: {e}"));
        assert_eq!(r.points_outside, 0, "{at}");
        assert!(
            r.min_det_f > 0.0,
            "{at}: inverted MP (det F {:e})",
            r.min_det_f
        );
        assert_eq!(r.total_mass, m0, "{at}: total mass changed");
        // The MP volumes never sum to more than the container (walls.rs, "The volume
        // bound"; to the rounding of the sum).
        let capacity = s.container().volume();
        assert!(
            r.occupied_volume <= capacity * (1.0 + 1e-12),
            "{at}: sum v = {} > |C| = {capacity}",
            r.occupied_volume
        );
        let finite = s
            .nodes()
            .iter()
            .chain(s.points())
            .all(|x| x.iter().all(|c| c.is_finite()))
            && s.volumes().iter().all(|v| v.is_finite() && *v > 0.0);
        assert!(finite, "{at}: non-finite state or non-positive volume");
        run.steps += 1;
        run.under_resolved_steps += u64::from(r.under_resolved);
        run.wall_limited_steps += u64::from(r.dt_limited_by == DtLimit::Wall);
        run.max_spill_ratio = run.max_spill_ratio.max(r.spill_ratio);
    }
    assert_eq!(s.time(), t_end, "{label}: end time");
    assert_eq!(s.masses(), &masses[..], "{label}: masses changed");
    let r = s.report();
    eprintln!(
        "{label}: t = {t_end} s in {} steps; MPs put back {} (last move {:e} m), growths {}, \
         centroid fallbacks {}, rejected {}, under-resolved steps {}, wall-limited steps {}, \
         max spill ratio {:.3}",
        run.steps,
        r.points_projected,
        r.max_spill,
        r.neighborhood_growths,
        r.newton_fallbacks,
        r.rejected_steps,
        run.under_resolved_steps,
        run.wall_limited_steps,
        run.max_spill_ratio
    );
    run
}

/// Robustness: the 2-D annulus at the paper's kappa values and beyond runs to its end
/// time (20 s). Before the clustered-node fix (solver/neighbors.rs module doc) kappa = 0.01
/// stopped at t = 2.2-2.5 s with StepFailed (an MP whose 3 nearest nodes had merged into one
/// point). About 10 s on 2 cores for all four.
#[test]
fn annulus_runs_to_its_end_time_at_every_kappa() {
    for kappa in [0.001, 0.005, 0.01, 0.05] {
        let mut sc = with_kappa("annulus_2d", kappa);
        let t_end = sc.file.end_time.expect("end time");
        assert_eq!(t_end, 20.0);
        sc.file.kappa = kappa;
        let mut s = solver2(&sc);
        run_with_invariants(&mut s, t_end, &format!("annulus_2d kappa = {kappa}"));
    }
}

/// The hollow cylinder at the paper's resolved kappa = 0.001 to its end time (20 s; ~10 s).
#[test]
fn hollow_cylinder_runs_to_its_end_time_at_kappa_0_001() {
    let mut s = solver3(&with_kappa("hollow_cylinder", 0.001));
    run_with_invariants(&mut s, 20.0, "hollow_cylinder kappa = 0.001");
}

/// The hollow cylinder at the paper's under-resolved kappa = 0.01 (Fig. 6) to its end time,
/// 20 s. Before the clustered-node fix it stopped at t = 7.4-8.4 s with StepFailed (an MP whose
/// 4 neighbours had merged into one point, in the interior of the ring). 1-2 min on 2 cores:
/// ignored in the parallel suite, run alone by tests/run_all.sh.
#[test]
#[ignore = "1-2 min: run alone (tests/run_all.sh runs ignored tests one at a time)"]
fn hollow_cylinder_runs_to_its_end_time_at_kappa_0_01() {
    let mut s = solver3(&with_kappa("hollow_cylinder", 0.01));
    let run = run_with_invariants(&mut s, 20.0, "hollow_cylinder kappa = 0.01");
    // The paper shows spill at this kappa: the criterion reports it.
    assert!(run.under_resolved_steps > 0);
}

/// The hollow cylinder at kappa = 0.005 and 0.05 to 20 s (380 s on 2 shared cores).
#[test]
#[ignore = "~6 min: run alone (tests/run_all.sh runs ignored tests one at a time)"]
fn hollow_cylinder_runs_to_its_end_time_at_kappa_0_005_and_0_05() {
    for kappa in [0.005, 0.05] {
        let mut s = solver3(&with_kappa("hollow_cylinder", kappa));
        run_with_invariants(&mut s, 20.0, &format!("hollow_cylinder kappa = {kappa}"));
    }
}

/// A step cut by the concave wall's dt limit (eq. 48) is reported as such
/// (`dt_limited_by == Wall`), not as under-resolved; the paper's mesh at the start is resolved
/// by the spatial criterion (predicted spill 0.047 h_p < 0.1 h_p). dt_factor and
/// max_displacement 100 make the wall limit (0.01 R^2 / kappa = 0.625 s at kappa 1e-3) the
/// binding one at the first step. Both are past their declared ranges (10), which a scene's
/// `solver:` and `-p` are held to: they go to the solver in the typed physics
/// (`Scene::build_with`), which takes any finite value > 0 (`Settings::validate`).
#[test]
fn a_wall_dt_cut_is_a_dt_limit_not_under_resolution() {
    let mut sc = with_kappa("hollow_cylinder", 1e-3);
    sc.file.advection = otm_sim::config::model::Field::None;
    let mut physics = sc.physics().unwrap();
    physics.solver.dt_factor = 100.0;
    physics.solver.max_displacement = 100.0;
    let mut s = match sc.build_with(&physics).expect("scene builds") {
        AnySolver::D3(s) => *s,
        AnySolver::D2(_) => panic!("expected a 3-D scene"),
    };
    let r = s.step().unwrap().clone();
    assert_eq!(r.dt_limited_by, DtLimit::Wall, "{r:?}");
    assert_eq!(r.dt, r.dt_limit_wall);
    assert!(r.spill_ratio < otm_sim::solver::walls::MAX_SPILL_FRACTION);
    assert!(!r.under_resolved);
    // At the paper's default dt_factor the same first step is set by eq. 46, not by the wall.
    let mut s = solver3(&with_kappa("hollow_cylinder", 1e-3));
    let r = s.step().unwrap().clone();
    assert_eq!(r.dt_limited_by, DtLimit::Diffusive);
    assert!(!r.under_resolved);
}

/// The headless diagnostics CSV carries the wall columns, and on the paper's
/// under-resolved case (hollow cylinder, kappa = 0.01, to t = 1 s) they are not trivial: MPs were
/// put back on the wall, the spill is a positive distance, under-resolution is reported, and
/// every step names the dt limit that set it. ~5 s.
#[test]
fn headless_csv_has_the_wall_columns_with_values() {
    use otm_sim::app::headless::{DIAGNOSTICS_COLUMNS, run};
    let dir = std::env::temp_dir().join(format!("otm_scenes_csv_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv_path = dir.join("diagnostics.csv");
    let args = otm_sim::app::headless::HeadlessArgs {
        scene: format!(
            "{}/config/scenes/hollow_cylinder.yaml",
            env!("CARGO_MANIFEST_DIR")
        )
        .into(),
        until: Some(1.0),
        diagnostics_csv: Some(csv_path.clone()),
        final_csv: None,
        report_every: 0,
        bag: None,
        snapshot_every: None,
        max_bag_size: None,
        max_bag_duration: None,
        continue_without_bag: false,
        quiet: true,
        overrides: vec![otm_sim::config::params_file::parse_override("kappa:=0.01").unwrap()],
    };
    run(&args).unwrap();
    let mut rd = csv::Reader::from_path(&csv_path).unwrap();
    let header: Vec<String> = rd.headers().unwrap().iter().map(str::to_string).collect();
    assert_eq!(header, DIAGNOSTICS_COLUMNS);
    for c in [
        "points_projected",
        "max_spill [m]",
        "spill_ratio",
        "spill_measured",
        "under_resolved",
        "dt_limited_by",
        "dt_limit_wall [s]",
    ] {
        assert!(header.iter().any(|h| h == c), "column {c}");
    }
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let rows: Vec<csv::StringRecord> = rd.records().map(Result::unwrap).collect();
    assert!(rows.len() > 10, "{} rows", rows.len());
    let last = rows.last().unwrap();
    let projected: u64 = last[col("points_projected")].parse().unwrap();
    assert!(projected > 0, "no MP put back at kappa = 0.01");
    let max_spill = rows
        .iter()
        .map(|r| r[col("max_spill [m]")].parse::<f64>().unwrap())
        .fold(0.0, f64::max);
    // Positive and well below the mesh spacing (0.0275 m): a sliver through the wall.
    assert!(max_spill > 0.0 && max_spill < 0.0275, "{max_spill:e}");
    assert!(rows.iter().any(|r| &r[col("under_resolved")] == "1"));
    // The move the projection actually made, over the MP's spacing: positive where MPs went
    // back, and below the predicted worst case of the same step (all nodes on the wall).
    let measured: Vec<f64> = rows
        .iter()
        .map(|r| r[col("spill_measured")].parse::<f64>().unwrap())
        .collect();
    assert!(measured.iter().any(|&m| m > 0.0), "no measured spill");
    for (r, m) in rows.iter().zip(&measured) {
        let predicted: f64 = r[col("spill_ratio")].parse().unwrap();
        assert!(
            *m <= predicted.max(1e-12),
            "measured {m:e} > predicted {predicted:e}"
        );
    }
    let names = [
        "interval",
        "diffusive",
        "displacement",
        "advective",
        "wall",
        "rejection",
    ];
    assert!(
        rows[1..]
            .iter()
            .all(|r| names.contains(&&r[col("dt_limited_by")])),
        "every step names its dt limit"
    );
    let wall: f64 = last[col("dt_limit_wall [s]")].parse().unwrap();
    // 0.01 R^2 / kappa with R = 0.25 m, kappa = 0.01 m^2/s.
    assert!((wall - 0.0625).abs() < 1e-12, "{wall}");
    let _ = std::fs::remove_dir_all(&dir);
}
