//! The solver's exact invariants and robustness. Accuracy against exact solutions is in
//! `accuracy.rs`.

use otm_sim::mesh::{self, BallMesh, PaperSize};
use otm_sim::solver::{advection::Advection, container::Container, *};

pub fn ball3(kind: BallMesh) -> Discretisation<3> {
    mesh::ball::<3>(Vector::<3>::zeros(), 1.0, &kind, 1).expect("mesh")
}

pub fn sphere_setup(disc: Discretisation<3>, kappa: f64, settings: Settings) -> Setup<3> {
    Setup {
        discretisation: disc,
        density: 1.0,
        kappa,
        container: Container::Ball {
            center: Vector::<3>::zeros(),
            radius: 7.0,
        },
        advection: Advection::None,
        settings,
    }
}

fn solver(kind: BallMesh, kappa: f64, settings: Settings) -> Solver<3> {
    Solver::new(sphere_setup(ball3(kind), kappa, settings)).expect("valid setup")
}

#[test]
fn mass_is_bitwise_constant() {
    let mut s = solver(BallMesh::Paper(PaperSize::Coarse), 1.0, Settings::default());
    let m0: Vec<f64> = s.masses().to_vec();
    let total0 = s.report().total_mass;
    s.advance(0.3).unwrap();
    assert!(s.report().step > 10);
    assert_eq!(s.masses(), &m0[..]);
    assert_eq!(s.report().total_mass, total0);
    assert_eq!(s.report().mass_drift, 0.0);
}

/// sum_a f_a = 0 and sum_a x_a . f_a = d kappa M hold for any mass matrix: they follow from
/// sum_a grad N_a = 0 and sum_a x_a (x) grad N_a = I at every MP.
#[test]
fn flux_identities() {
    let disc = ball3(BallMesh::Paper(PaperSize::Medium));
    let nodes0 = disc.nodes.clone();
    let kappa = 0.7;
    let mut s = Solver::new(sphere_setup(disc, kappa, Settings::default())).unwrap();
    let total = s.report().total_mass;
    s.step().unwrap();
    let (m, f) = s.nodal_mass_and_flux();
    let sum_f: Vector<3> = f.iter().sum();
    let scale: f64 = f.iter().map(|x| x.norm()).sum();
    let virial: f64 = nodes0.iter().zip(f).map(|(x, f)| x.dot(f)).sum();
    let sum_m: f64 = m.iter().sum();
    // Round-off: sums of ~1e4 terms of magnitude `scale / N`; the Newton residual 1e-12 enters
    // the consistency of grad N at 1e-10 (see max_ent's tests).
    assert!(
        sum_f.norm() <= 1e-12 * scale,
        "sum f = {sum_f:?}, scale {scale}"
    );
    assert!(
        (virial - 3.0 * kappa * total).abs() <= 1e-9 * 3.0 * kappa * total,
        "sum x.f = {virial}, 3 kappa M = {}",
        3.0 * kappa * total
    );
    assert!(
        (sum_m - total).abs() <= 1e-12 * total,
        "sum M_a = {sum_m} vs M = {total}"
    );
}

#[test]
fn kappa_zero_moves_nothing() {
    let disc = ball3(BallMesh::Paper(PaperSize::Coarse));
    let mut s = Solver::new(sphere_setup(disc.clone(), 0.0, Settings::default())).unwrap();
    for _ in 0..20 {
        s.advance(0.05).unwrap();
    }
    assert_eq!(s.nodes(), &disc.nodes[..]);
    assert_eq!(s.points(), &disc.points[..]);
    assert_eq!(s.volumes(), &disc.volumes[..]);
    assert!((s.time() - 1.0).abs() < 1e-12);
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let run = |threads| {
        let settings = Settings {
            threads,
            rebuild_tolerance: 0.1,
            ..Settings::default()
        };
        let mut s = solver(BallMesh::Paper(PaperSize::Coarse), 1.0, settings);
        s.advance(0.2).unwrap();
        (
            s.nodes().to_vec(),
            s.points().to_vec(),
            s.volumes().to_vec(),
        )
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(4));
}

#[test]
fn no_inversion_and_clamped_dt_far_above_the_stable_factor() {
    // c = 20 is 5x past the prototype's first inversion (c = 3-6): the displacement limit and the
    // rejection of inverting steps must keep every det F > 0.
    let settings = Settings {
        dt_factor: 20.0,
        ..Settings::default()
    };
    let mut s = solver(BallMesh::Paper(PaperSize::Coarse), 1.0, settings);
    let mut min_det = f64::INFINITY;
    while s.time() < 0.2 {
        let r = s.step_until(0.2).unwrap();
        min_det = min_det.min(r.min_det_f);
    }
    assert!(min_det > 0.0);
    assert!(s.volumes().iter().all(|v| v.is_finite() && *v > 0.0));
    assert!(s.points().iter().all(|x| x.iter().all(|c| c.is_finite())));
}

#[test]
fn impossible_settings_are_refused_before_anything_runs() {
    let disc = ball3(BallMesh::Paper(PaperSize::Coarse));
    let bad = |setup: Setup<3>| Solver::new(setup).err().map(|e| e.to_string());
    let e = bad(sphere_setup(
        disc.clone(),
        1.0,
        Settings {
            gamma: 0.0,
            ..Settings::default()
        },
    ))
    .expect("gamma = 0 refused");
    assert!(e.contains("gamma"), "{e}");
    let e = bad(sphere_setup(disc.clone(), -1.0, Settings::default())).expect("kappa < 0 refused");
    assert!(e.contains("kappa"), "{e}");
    let e = bad(sphere_setup(disc.clone(), f64::NAN, Settings::default())).expect("NaN refused");
    assert!(e.contains("kappa"), "{e}");
    let empty = Discretisation::<3>::default();
    let e = bad(sphere_setup(empty, 1.0, Settings::default())).expect("empty refused");
    assert!(e.contains("empty"), "{e}");
    let mut zero_vol = disc.clone();
    zero_vol.volumes[3] = 0.0;
    let e = bad(sphere_setup(zero_vol, 1.0, Settings::default())).expect("v = 0 refused");
    assert!(e.contains("material point 3"), "{e}");
}

#[test]
fn coincident_nodes_do_not_stall_the_step() {
    let mut disc = ball3(BallMesh::Paper(PaperSize::Coarse));
    let clean = Solver::new(sphere_setup(disc.clone(), 1.0, Settings::default())).unwrap();
    for i in 0..10 {
        let x = disc.nodes[i * 7];
        disc.nodes.push(x);
    }
    let mut s = Solver::new(sphere_setup(disc, 1.0, Settings::default())).unwrap();
    // h_min (the report's smallest nearest-node distance) skips the twins.
    s.set_report_node_spacing(true);
    s.advance(0.05).unwrap();
    let r = s.report();
    // Same dt as without twins within a factor 2 (eq. 46 over distinct positions).
    let mut c = clean;
    c.step().unwrap();
    assert!(r.h_min > 0.0);
    assert!(
        r.step < 4 * (0.05 / c.report().dt).ceil() as u64,
        "{} steps",
        r.step
    );
}

#[test]
fn material_point_outside_the_hull_uses_the_fallback() {
    let mut disc = ball3(BallMesh::Paper(PaperSize::Coarse));
    let r_max = disc.nodes.iter().map(|x| x.norm()).fold(0.0, f64::max);
    disc.points.push(Vector::<3>::new(r_max + 0.1, 0.0, 0.0));
    disc.volumes.push(1e-3);
    let mut s = Solver::new(sphere_setup(disc, 1.0, Settings::default())).unwrap();
    // h_min (the report's smallest nearest-node distance) skips the twins.
    s.set_report_node_spacing(true);
    s.advance(0.05).unwrap();
    let r = s.report();
    assert!(r.newton_fallbacks + r.neighborhood_growths >= 1, "{r:?}");
    assert!(s.points().iter().all(|x| x.iter().all(|c| c.is_finite())));
}

/// The interrupt flag (for a prompt node shutdown during a long step): a step started with it
/// set fails with `Interrupted` and changes nothing; once cleared, stepping goes on exactly as
/// if it had never been set.
#[test]
fn an_interrupted_step_changes_nothing_and_a_cleared_flag_steps_on() {
    let mut s = solver(BallMesh::Paper(PaperSize::Coarse), 1.0, Settings::default());
    let mut twin = solver(BallMesh::Paper(PaperSize::Coarse), 1.0, Settings::default());
    s.step().unwrap();
    twin.step().unwrap();
    let (x0, n0, v0, t0) = (
        s.points().to_vec(),
        s.nodes().to_vec(),
        s.volumes().to_vec(),
        s.time(),
    );
    let flag = s.interrupt_handle();
    flag.store(true, std::sync::atomic::Ordering::SeqCst);
    let e = s.step().unwrap_err();
    assert!(matches!(e, SolverError::Interrupted { step: 1, .. }), "{e}");
    assert!(s.advance(0.1).is_err());
    assert_eq!(s.points(), &x0[..]);
    assert_eq!(s.nodes(), &n0[..]);
    assert_eq!(s.volumes(), &v0[..]);
    assert_eq!(s.time(), t0);
    assert_eq!(s.report().step, 1);

    flag.store(false, std::sync::atomic::Ordering::SeqCst);
    s.step().unwrap();
    twin.step().unwrap();
    assert_eq!(s.points(), twin.points());
    assert_eq!(s.volumes(), twin.volumes());
    assert_eq!(s.time(), twin.time());
}

#[test]
fn a_single_material_point_diffuses() {
    let nodes = vec![
        Vector::<3>::new(1.0, 1.0, 1.0),
        Vector::<3>::new(1.0, -1.0, -1.0),
        Vector::<3>::new(-1.0, 1.0, -1.0),
        Vector::<3>::new(-1.0, -1.0, 1.0),
    ];
    let disc = Discretisation {
        nodes,
        points: vec![Vector::<3>::zeros()],
        volumes: vec![8.0 / 3.0],
        boundary: Vec::new(),
    };
    let mut s = Solver::new(sphere_setup(disc, 1.0, Settings::default())).unwrap();
    s.advance(0.1).unwrap();
    // One Dirac at the centroid of a regular simplex: by symmetry it stays put, and its volume
    // grows (the nodes spread).
    assert!(s.points()[0].norm() < 1e-12, "{:?}", s.points()[0]);
    assert!(s.volumes()[0] > 8.0 / 3.0);
}

/// Results depend on kappa t and x / L only: a scene 1e3 times larger or smaller, with kappa
/// scaled by L^2, gives the same positions in units of L.
#[test]
fn scale_invariance() {
    let base = ball3(BallMesh::Paper(PaperSize::Coarse));
    let run = |l: f64| {
        let disc = Discretisation {
            nodes: base.nodes.iter().map(|x| x * l).collect(),
            points: base.points.iter().map(|x| x * l).collect(),
            volumes: base.volumes.iter().map(|v| v * l * l * l).collect(),
            boundary: Vec::new(),
        };
        let setup = Setup {
            container: Container::Ball {
                center: Vector::<3>::zeros(),
                radius: 7.0 * l,
            },
            ..sphere_setup(disc, l * l, Settings::default())
        };
        let mut s = Solver::new(setup).unwrap();
        s.advance(0.1).unwrap();
        (
            s.points().iter().map(|x| x / l).collect::<Vec<_>>(),
            s.report().step,
        )
    };
    let (p1, n1) = run(1.0);
    for l in [1e-3, 1e3] {
        let (pl, nl) = run(l);
        assert_eq!(n1, nl, "same number of steps at L = {l}");
        let err = p1
            .iter()
            .zip(&pl)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        // Only round-off differs: 1e-12 of the unit length over ~10 steps.
        assert!(err < 1e-11, "L = {l}: max deviation {err:e}");
    }
}

/// The long run of Sec. 3.1: the cloud fills the R = 7 container and the MP density becomes
/// uniform, at a sane dt. With the paper's plain update the MP densities keep a point-to-point
/// noise of std/mean 0.22 at kappa t = 20 (0.30 at t = 8 in the prototype, whose dt had
/// collapsed 60x); with the mass floor and the nodally averaged volume update it is 0.06.
#[test]
fn long_run_reaches_the_uniform_state() {
    let settings = Settings {
        scheme: Scheme::LumpedFloor { floor: 0.1 },
        volume_update: VolumeUpdate::NodalAverage,
        ..Settings::default()
    };
    let mut s = solver(BallMesh::Paper(PaperSize::Coarse), 1.0, settings);
    let m0 = s.report().total_mass;
    s.advance(20.0).unwrap();
    let r = s.report().clone();
    let container = Container::<3>::Ball {
        center: Vector::<3>::zeros(),
        radius: 7.0,
    };
    assert!(s.nodes().iter().all(|x| container.contains(x)));
    assert!(s.points().iter().all(|x| container.contains(x)));
    assert_eq!(r.total_mass, m0);
    // A sane dt: the whole run in well under 200 steps (71 measured); the last step is not
    // shorter than 1e-2 (0.16 measured; the prototype's had fallen to 6e-5 by t = 8).
    assert!(r.step < 200, "{} steps", r.step);
    let rho = s.densities();
    let mean = rho.iter().sum::<f64>() / rho.len() as f64;
    let std = (rho.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / rho.len() as f64).sqrt();
    assert!(std / mean < 0.1, "density std/mean {}", std / mean);
    // The MP densities reach the uniform limit M / V_container within 3 % (0.997 of
    // it measured). Without the volume bound (walls.rs) sum v_p, a quadrature, exceeded the
    // container's volume by 12 % and the mean was 0.88 of it; with it the sum is the
    // container's volume to round-off once filled.
    let capacity = 4.0 / 3.0 * std::f64::consts::PI * 343.0;
    let uniform = m0 / capacity;
    assert!(
        (mean / uniform - 1.0).abs() < 0.03,
        "mean {mean} vs uniform {uniform}"
    );
    assert!(
        (r.occupied_volume / capacity - 1.0).abs() < 1e-12,
        "sum v = {} vs |C| = {capacity}",
        r.occupied_volume
    );
}

/// Volumes that add up: a container filled at uniform density is a steady state.
/// The coarse paper ball in a ball container that it fills exactly (its surface nodes on the
/// wall), at kappa 1 with `integration`.
fn filled_ball(integration: Integration) -> Solver<3> {
    let disc = ball3(BallMesh::Paper(PaperSize::Coarse));
    let radius = disc.nodes.iter().map(|x| x.norm()).fold(0.0, f64::max);
    let settings = Settings {
        integration,
        ..Settings::default()
    };
    let mut setup = sphere_setup(disc, 1.0, settings);
    setup.container = Container::Ball {
        center: Vector::<3>::zeros(),
        radius,
    };
    Solver::new(setup).expect("valid setup")
}

/// The ball mesh fills a ball container exactly (its surface nodes on the wall). With the
/// paper's one-point integration the quadrature error of `sum_p v_p grad N_a` acts as a flux,
/// and the summed MP volume grows although nothing can expand; with the consistent integration
/// nothing moves: the volume and every density stay what they were, to round-off.
#[test]
fn a_filled_container_at_uniform_density_stays_at_rest_with_consistent_integration() {
    let run = |integration: Integration| {
        let mut s = filled_ball(integration);
        let v0 = s.report().occupied_volume;
        s.advance(0.05).unwrap();
        assert!(s.report().step >= 5, "{} steps", s.report().step);
        let d = s.densities();
        let spread = d.iter().map(|x| (x - 1.0).abs()).fold(0.0, f64::max);
        ((s.report().occupied_volume - v0) / v0, spread)
    };
    // Consistent: the interior flux is S_a - S_a, zero to the round-off of sums of ~50 terms
    // (1e-15 relative per step, a few steps): 1e-9 leaves six digits of margin and still fails
    // at any real motion. Point: the inflation rate kappa rho |S_a|^2 / M_a over kappa t = 0.05
    // grows the volume by far more than 1e-3 and moves densities by more than 1 % (both
    // thresholds an order below what the defect gives, far above the round-off).
    let (growth, spread) = run(Integration::Consistent);
    assert!(
        growth.abs() < 1e-9,
        "consistent: volume changed by {growth:e}"
    );
    assert!(spread < 1e-9, "consistent: densities moved by {spread:e}");
    let (growth, spread) = run(Integration::Point);
    assert!(growth > 1e-3, "point: volume grew by only {growth:e}");
    assert!(spread > 1e-2, "point: densities moved by only {spread:e}");
}

/// `Integration::Walls` (the `precise` preset's): the paper's point integration while no node
/// that carries mass touches a wall, the consistent one from a step that starts with one. In
/// free space (the sphere in a container of radius 7, which its nodes never reach by kappa t =
/// 0.1) it is the point integration bit for bit; in the filled container (surface nodes on the
/// wall from the start) it is the consistent one bit for bit, which holds the uniform density at
/// rest where the point integration does not (the test above); and bitwise the same on 1 and 2
/// threads. Exact equalities: the switch selects code paths, it computes nothing of its own.
#[test]
fn walls_integration_is_point_in_free_space_and_consistent_at_a_wall() {
    let state = |s: &Solver<3>| (s.points().to_vec(), s.volumes().to_vec(), s.report().step);
    let free = |integration: Integration, threads: usize| {
        let settings = Settings {
            integration,
            gamma: 1.2,
            threads,
            ..Settings::default()
        };
        let mut s = solver(BallMesh::Paper(PaperSize::Coarse), 1.0, settings);
        s.advance(0.1).unwrap();
        state(&s)
    };
    let walls = free(Integration::Walls, 1);
    assert!(walls.2 >= 5, "{} steps", walls.2);
    assert_eq!(
        walls,
        free(Integration::Point, 1),
        "free space: walls = point"
    );
    assert_ne!(
        walls,
        free(Integration::Consistent, 1),
        "the two integrations differ here"
    );
    assert_eq!(walls, free(Integration::Walls, 2), "thread-independent");
    let filled = |integration: Integration| {
        let mut s = filled_ball(integration);
        s.advance(0.05).unwrap();
        state(&s)
    };
    let walls = filled(Integration::Walls);
    assert_eq!(
        walls,
        filled(Integration::Consistent),
        "at a wall: walls = consistent"
    );
    assert_ne!(
        walls,
        filled(Integration::Point),
        "the two integrations differ here"
    );
}

/// The volume bound (walls.rs): in a container that the material fills
/// (the ball mesh in a ball through its outermost node), the paper's integration grows
/// sum v_p past the container's volume; the bound keeps it at or below |C| after every step (to
/// the rounding of one sum, 1e-12 relative leaves three orders of margin), and once it binds
/// the sum equals |C| and the mean density is M / |C|, while masses stay bitwise what they
/// were. Without the bound the sum passes |C| within the run (the first assertion fails).
#[test]
fn summed_volume_never_exceeds_a_filled_container() {
    let disc = ball3(BallMesh::Paper(PaperSize::Coarse));
    let radius = disc.nodes.iter().map(|x| x.norm()).fold(0.0, f64::max);
    let mut setup = sphere_setup(disc, 1.0, Settings::default());
    setup.container = Container::Ball {
        center: Vector::<3>::zeros(),
        radius,
    };
    let capacity = setup.container.volume();
    let mut s = Solver::new(setup).expect("valid setup");
    let masses = s.masses().to_vec();
    let m0 = s.report().total_mass;
    assert!(s.report().occupied_volume < capacity);
    let mut bound_reached = false;
    // Until the bound has bound for a while (the growth passes |C| at t ~ 1-3 depending on the
    // mesh), at most to t = 6.
    let mut bound_steps = 0;
    while s.time() < 6.0 && bound_steps < 5 {
        let r = s.step_until(6.0).unwrap().clone();
        assert!(
            r.occupied_volume <= capacity * (1.0 + 1e-12),
            "step {} at t = {}: sum v = {} > |C| = {capacity}",
            r.step,
            r.time,
            r.occupied_volume
        );
        if r.occupied_volume >= capacity * (1.0 - 1e-12) {
            bound_reached = true;
            bound_steps += 1;
        }
    }
    assert!(
        bound_reached,
        "the paper's integration never reached |C| in this run"
    );
    let r = s.report();
    assert!((r.occupied_volume / capacity - 1.0).abs() < 1e-12);
    assert!((r.mean_density * capacity / m0 - 1.0).abs() < 1e-12);
    assert_eq!(s.masses(), &masses[..]);
    assert_eq!(r.total_mass, m0);
}

/// In free space diffusion does not move the centre of mass, and the incremental
/// update moves the MPs' by exactly the nodal momentum `dt sum_a M_a v_a`. The paper's lumped
/// scheme keeps it zero by the partition of unity; the consistent integration keeps it zero by
/// removing the mean velocity off the walls (`solver/step/correction.rs:remove_mean_velocity`), with the mass
/// floor as well; the width schedule changes the shape functions, not the identity. Tolerance:
/// 1e-12 R over kappa t = 0.2 (~30 steps of round-off ~1e-16 each; the consistent correction
/// without the removal drifts by 1e-6 R and more, docs/accuracy.md).
#[test]
fn the_centre_of_mass_stays_put_in_free_space() {
    let disc = ball3(BallMesh::Paper(PaperSize::Coarse));
    let com = |s: &Solver<3>| {
        let m: f64 = s.masses().iter().sum();
        s.points()
            .iter()
            .zip(s.masses())
            .fold(Vector::<3>::zeros(), |acc, (x, mp)| acc + x * *mp)
            / m
    };
    for (integration, scheme, beta_schedule) in [
        (Integration::Point, Scheme::Lumped, BetaSchedule::Fixed),
        (Integration::Point, Scheme::Lumped, BetaSchedule::DIFFUSION),
        (Integration::Consistent, Scheme::Lumped, BetaSchedule::Fixed),
        (
            Integration::Consistent,
            Scheme::LumpedFloor { floor: 0.1 },
            BetaSchedule::DIFFUSION,
        ),
    ] {
        let settings = Settings {
            integration,
            scheme,
            beta_schedule,
            ..Settings::default()
        };
        let mut s = Solver::new(sphere_setup(disc.clone(), 1.0, settings)).expect("valid setup");
        let c0 = com(&s);
        s.advance(0.2).unwrap();
        let drift = (com(&s) - c0).norm();
        eprintln!("{integration:?} {scheme:?} {beta_schedule:?}: centre of mass moved {drift:e} R");
        assert!(
            drift < 1e-12,
            "{integration:?} {scheme:?} {beta_schedule:?}: centre of mass moved {drift:e} R"
        );
        assert_eq!(s.report().mass_drift, 0.0);
    }
}

/// The width schedule starts sharp and short, returns to the paper's step once
/// the diffusion length has passed the node spacing, and stays bitwise thread-independent.
#[test]
fn the_diffusion_width_schedule_starts_sharp_and_settles() {
    let run = |threads: usize| {
        let settings = Settings {
            beta_schedule: BetaSchedule::DIFFUSION,
            integration: Integration::Consistent,
            threads,
            ..Settings::default()
        };
        let mut s = solver(BallMesh::Paper(PaperSize::Coarse), 1.0, settings);
        let first = s.step_until(0.2).unwrap().clone();
        while s.time() < 0.2 {
            s.step_until(0.2).unwrap();
        }
        (
            first,
            s.report().clone(),
            s.points().to_vec(),
            s.volumes().to_vec(),
        )
    };
    let (first, last, points, volumes) = run(1);
    let mut fixed = solver(BallMesh::Paper(PaperSize::Coarse), 1.0, Settings::default());
    let paper_first = fixed.step_until(0.2).unwrap().clone();
    // First step: dt_0 = 0.005 h^2 / kappa, far below the paper's c h^2 / kappa (c = 0.25), and
    // limited by the schedule (reported as the diffusive limit).
    assert!(
        first.dt < 0.1 * paper_first.dt,
        "first dt {} vs paper {}",
        first.dt,
        paper_first.dt
    );
    assert_eq!(first.dt_limited_by, DtLimit::Diffusive);
    while fixed.time() < 0.2 {
        fixed.step_until(0.2).unwrap();
    }
    // More steps than the paper's (the early ones), but not many more: the schedule lets dt grow
    // by 1.25 per step and ends once every MP is back at gamma.
    assert!(last.step > fixed.report().step, "{} steps", last.step);
    assert!(
        last.step < 3 * fixed.report().step,
        "{} steps vs {}",
        last.step,
        fixed.report().step
    );
    // The last steps are the paper's again: as long as those of the fixed width.
    assert!(
        last.dt > 0.5 * fixed.report().dt,
        "last dt {} vs {}",
        last.dt,
        fixed.report().dt
    );
    assert_eq!(last.mass_drift, 0.0);
    let (_, _, p2, v2) = run(2);
    assert_eq!(points, p2);
    assert_eq!(volumes, v2);
}
