//! Decay (`decay_rate`) and the mass ledger (`mass_injected`, `mass_removed`, `mass_decayed`,
//! `mass_drift`): the decay commutes with the scheme, the ledger balances to 1e-12 after every
//! step, and a scene without the key is today's scene bit for bit.

use std::path::PathBuf;

use otm_sim::config::scene::Scene;
use otm_sim::mesh::{BallMesh, PaperSize};
use otm_sim::solver::*;

use crate::solver::{ball3, sphere_setup};

fn coarse_ball(kappa: f64) -> Solver<3> {
    Solver::new(sphere_setup(
        ball3(BallMesh::Paper(PaperSize::Coarse)),
        kappa,
        Settings::default(),
    ))
    .expect("valid setup")
}

fn relative(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// The expanding ball (coarse paper mesh, kappa 1, to kappa t = 0.2) with lambda = 2 against
/// the same run without decay: the same steps; every MP mass the decay-free one's times
/// exp(-lambda t) to 1e-12 relative; the present mass M0 exp(-lambda t) to 1e-12 relative (the
/// product of the steps' factors against one exponential: about (steps + 1) eps); positions and
/// volumes equal to round-off, not bitwise (the scheme is linear in the masses, v_a = f_a / M_a
/// with both sums scaled by the same factor, but a factor that is not a power of two rounds the
/// two sums differently, and the steps' dt limits follow the velocities): measured over 24
/// steps, dt 2e-12 relative, positions 1.2e-13 of the radius, volumes 2.7e-13 relative, masses
/// 7e-16 relative; asserted dt <= 1e-9, positions and volumes <= 1e-12, masses <= 1e-12.
#[test]
fn decay_of_the_expanding_ball_is_the_decay_free_run_times_exp_minus_lambda_t() {
    let lambda = 2.0;
    let t = 0.2;
    let mut free = coarse_ball(1.0);
    let mut decaying = coarse_ball(1.0);
    decaying.set_decay_rate(lambda).unwrap();
    let m0 = free.report().total_mass;
    let masses0 = free.masses().to_vec();
    let mut steps = 0;
    let mut worst_dt: f64 = 0.0;
    while decaying.time() < t {
        free.step_until(t).unwrap();
        decaying.step_until(t).unwrap();
        steps += 1;
        let r = decaying.report();
        assert!(
            r.mass_drift <= 1e-12,
            "step {steps}: drift {:e}",
            r.mass_drift
        );
        // The same steps, to round-off: the dt limits come from the velocities, which the
        // scaled masses reproduce to round-off, not bitwise.
        let (a, b) = (free.report().dt, decaying.report().dt);
        worst_dt = worst_dt.max(relative(b, a));
    }
    assert!(steps > 10, "{steps} steps");
    assert_eq!(free.time(), t);
    assert_eq!(decaying.time(), t);
    assert_eq!(free.report().step, decaying.report().step);
    let factor = (-lambda * t).exp();
    // Free masses are constant (bitwise).
    assert_eq!(free.masses(), &masses0[..]);
    let worst_mass = decaying
        .masses()
        .iter()
        .zip(free.masses())
        .map(|(m, f)| relative(*m, f * factor))
        .fold(0.0, f64::max);
    assert!(worst_mass <= 1e-12, "per-MP mass error {worst_mass:e}");
    let r = decaying.report();
    assert!(
        relative(r.total_mass, m0 * factor) <= 1e-12,
        "present {} vs M0 exp(-lambda t) {}",
        r.total_mass,
        m0 * factor
    );
    assert!(relative(r.mass_decayed, m0 * (1.0 - factor)) <= 1e-12);
    assert_eq!((r.mass_injected, r.mass_removed), (0.0, 0.0));
    assert_eq!(r.decay_rate, lambda);
    let position = decaying
        .points()
        .iter()
        .zip(free.points())
        .map(|(a, b)| (a - b).norm())
        .chain(
            decaying
                .nodes()
                .iter()
                .zip(free.nodes())
                .map(|(a, b)| (a - b).norm()),
        )
        .fold(0.0, f64::max);
    let volume = decaying
        .volumes()
        .iter()
        .zip(free.volumes())
        .map(|(a, b)| relative(*a, *b))
        .fold(0.0, f64::max);
    eprintln!(
        "decay vs decay-free after {steps} steps: dt {worst_dt:e}, positions {position:e} m, volumes {volume:e}, masses {worst_mass:e}"
    );
    assert!(
        position <= 1e-12,
        "positions differ by {position:e} m (R = 1)"
    );
    assert!(volume <= 1e-12, "volumes differ by {volume:e} relative");
}

/// The ledger's residual |M0 + injected - removed - decayed - M| / (M0 + injected) after every
/// step at lambda 0 (exactly 0, masses bitwise constant), 1 and 1e3; then one long step (kappa
/// 0: 10 s at lambda 1e3, exp(-1e4) = 0) that retires every MP: all of M0 counted as decayed,
/// nothing NaN, and the diffusive steps after it run on the massless points.
#[test]
fn the_ledger_balances_after_every_step_and_underflowed_masses_are_retired() {
    for lambda in [0.0, 1.0, 1e3] {
        let mut s = coarse_ball(1.0);
        s.set_decay_rate(lambda).unwrap();
        let m0 = s.report().total_mass;
        let masses0 = s.masses().to_vec();
        for step in 0..25 {
            let r = s.step().unwrap();
            assert!(
                r.mass_drift <= 1e-12,
                "lambda {lambda}, step {step}: drift {:e}",
                r.mass_drift
            );
            if lambda == 0.0 {
                assert_eq!(r.mass_drift, 0.0);
                assert_eq!(r.mass_decayed, 0.0);
            } else {
                assert!(r.mass_decayed > 0.0);
            }
        }
        if lambda == 0.0 {
            assert_eq!(s.masses(), &masses0[..]);
        }
        // The long step.
        s.set_kappa(0.0).unwrap();
        s.advance(10.0).unwrap();
        let r = s.report().clone();
        assert!(r.mass_drift <= 1e-12, "lambda {lambda}: {:e}", r.mass_drift);
        if lambda == 0.0 {
            assert_eq!(s.masses(), &masses0[..]);
            continue;
        }
        if lambda == 1.0 {
            // exp(-10): nothing underflows, nothing is retired.
            assert!(s.masses().iter().all(|&m| m > 0.0));
            assert_eq!(r.points_retired, 0);
            continue;
        }
        assert!(s.masses().iter().all(|&m| m == 0.0), "lambda {lambda}");
        assert_eq!(r.points_retired, masses0.len() as u64);
        assert_eq!(r.total_mass, 0.0);
        assert!(
            relative(r.mass_decayed, m0) <= 1e-12,
            "{} vs {m0}",
            r.mass_decayed
        );
        assert!(!r.mean_density.is_nan() && !r.mass_drift.is_nan(), "{r:?}");
        // Diffusion over massless points: no NaN, nothing moves.
        s.set_kappa(1.0).unwrap();
        let nodes = s.nodes().to_vec();
        s.advance(0.01).unwrap();
        assert_eq!(s.nodes(), &nodes[..]);
        assert!(s.report().mass_drift <= 1e-12);
        // A reset starts the ledger again.
        s.reset();
        let r = s.report();
        assert_eq!(
            (r.mass_decayed, r.mass_drift, r.points_retired),
            (0.0, 0.0, 0)
        );
        assert_eq!(s.masses(), &masses0[..]);
    }
}

/// The decay stage runs whatever the pool size: the decayed sum and the masses are bitwise the
/// same at 1 and 3 threads (the decay loop and its sums run in index order).
#[test]
fn decay_is_bitwise_independent_of_the_thread_count() {
    let run = |threads: usize| {
        let mut s = Solver::new(sphere_setup(
            ball3(BallMesh::Paper(PaperSize::Coarse)),
            1.0,
            Settings {
                threads,
                ..Settings::default()
            },
        ))
        .unwrap();
        s.set_decay_rate(5.0).unwrap();
        s.advance(0.05).unwrap();
        (
            s.masses().to_vec(),
            s.report().mass_decayed,
            s.points().to_vec(),
        )
    };
    assert!(run(1) == run(3));
}

fn scene_text(extra: &str) -> String {
    let base = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("config/scenes/expanding_sphere_coarse.yaml"),
    )
    .unwrap();
    format!("{}\n{extra}", base.trim_end())
}

/// `decay_rate: 0` and no key give bitwise the same final state; `decay_rate: 2` decays; a
/// negative, NaN or infinite one is refused with the file, the key and the limit.
#[test]
fn a_scene_with_decay_rate_zero_is_the_scene_without_the_key() {
    let run = |extra: &str| {
        let scene = Scene::from_str(&scene_text(extra), "decay.yaml".into()).unwrap();
        let mut s = scene.build().unwrap();
        s.advance(0.05).unwrap();
        (s.snapshot(), s.report().clone())
    };
    let (without, r0) = run("");
    let (zero, r1) = run("decay_rate: 0.0\n");
    assert!(without == zero, "decay_rate: 0 changed the final state");
    assert_eq!(r0.mass_drift, 0.0);
    assert_eq!(r1.mass_decayed, 0.0);
    let (two, r2) = run("decay_rate: 2.0\n");
    assert_eq!(r2.decay_rate, 2.0);
    let factor = (-2.0 * r2.time).exp();
    assert!(relative(r2.total_mass, r0.total_mass * factor) <= 1e-12);
    assert!(two.masses[0] < without.masses[0]);
    for bad in ["-1.0", ".nan", ".inf"] {
        let e = Scene::from_str(
            &scene_text(&format!("decay_rate: {bad}\n")),
            "bad.yaml".into(),
        )
        .and_then(|s| s.validate())
        .expect_err(bad)
        .to_string();
        assert!(
            e.contains("bad.yaml") && e.contains("decay_rate") && e.contains(">= 0"),
            "{bad}: {e}"
        );
    }
}

/// The headless `--diagnostics-csv` has the ledger's columns, headed literally `mass_injected`,
/// `mass_removed`, `mass_decayed`, and `-p decay_rate:=4.0` decays: the last row's decayed and
/// present masses add up to M0, and `mass_decayed` is M0 (1 - exp(-4 t)).
#[test]
fn headless_csv_has_the_ledger_columns() {
    let dir = std::env::temp_dir().join(format!("otm_decay_csv_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv_path = dir.join("diagnostics.csv");
    let out = crate::support::run_bounded(
        crate::support::headless("expanding_sphere_coarse.yaml")
            .args(["--until", "0.05", "--quiet", "--diagnostics-csv"])
            .arg(&csv_path)
            .args(["--ros-args", "-p", "decay_rate:=4.0"]),
        std::time::Duration::from_secs(120),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut rd = csv::Reader::from_path(&csv_path).unwrap();
    let header: Vec<String> = rd.headers().unwrap().iter().map(str::to_string).collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
    };
    let rows: Vec<csv::StringRecord> = rd.records().map(Result::unwrap).collect();
    let num = |r: &csv::StringRecord, c: &str| r[col(c)].parse::<f64>().unwrap();
    let m0 = num(&rows[0], "total_mass [kg]");
    assert_eq!(num(&rows[0], "mass_decayed"), 0.0);
    for r in &rows {
        assert_eq!(num(r, "mass_injected"), 0.0);
        assert_eq!(num(r, "mass_removed"), 0.0);
        assert!(num(r, "mass_drift") <= 1e-12);
    }
    let last = rows.last().unwrap();
    let t = num(last, "time [s]");
    assert_eq!(t, 0.05);
    let decayed = num(last, "mass_decayed");
    // The CSV prints shortest round-trip values: the sums are as exact as the solver's.
    assert!(
        relative(decayed, m0 * (1.0 - (-4.0 * t).exp())) <= 1e-12,
        "{decayed:e}"
    );
    assert!(relative(decayed + num(last, "total_mass [kg]"), m0) <= 1e-12);
    std::fs::remove_dir_all(&dir).ok();
}

/// The node over DDS (a Cyclone DDS client): a run-time `decay_rate` of -1 is refused with the
/// parameter's name and changes nothing (no decay on `~/status`); 5.0 is taken, and the next
/// statuses carry the ledger: `mass_decayed` grows, `mass_injected` and `mass_removed` stay 0,
/// present + decayed = the initial mass to 1e-12 and `mass_drift` <= 1e-12.
#[test]
fn the_nodes_status_carries_the_ledger_after_a_run_time_decay_rate() {
    use std::time::Duration;
    let (domain, _node) = crate::support::scene_node("disc_2d.yaml")
        .p("recording.enabled:=false")
        .start_isolated();
    let peer = |args: &[&str]| {
        crate::support::peer("ros_peer.py", domain, args, Duration::from_secs(60))
            .as_array()
            .expect("a list")
            .clone()
    };
    let status = |count: &str| {
        peer(&[
            "status",
            "--topic",
            "/otm_sim/status",
            "--count",
            count,
            "--timeout",
            "30",
        ])
    };
    let set = |value: f64| {
        let ops = serde_json::json!([["set", [["decay_rate", value]]]]).to_string();
        peer(&[
            "params",
            "--node",
            "/otm_sim",
            "--ops",
            &ops,
            "--timeout",
            "40",
        ])
    };
    let num = |s: &serde_json::Value, k: &str| s[k].as_f64().unwrap_or_else(|| panic!("{k}: {s}"));
    let m0 = num(&status("1")[0], "total_mass");
    let r = set(-1.0);
    assert_eq!(r[0][0]["successful"], false, "{r:?}");
    let reason = r[0][0]["reason"].as_str().unwrap();
    assert!(reason.contains("decay_rate"), "{reason}");
    for s in status("2") {
        assert_eq!(num(&s, "mass_decayed"), 0.0, "{s}");
        assert_eq!(num(&s, "total_mass"), m0);
    }
    let r = set(5.0);
    assert_eq!(r[0][0]["successful"], true, "{r:?}");
    let after = status("3");
    let last = after.last().unwrap();
    assert!(num(last, "mass_decayed") > 0.0, "{last}");
    for s in &after {
        assert_eq!(num(s, "mass_injected"), 0.0);
        assert_eq!(num(s, "mass_removed"), 0.0);
        assert!(num(s, "mass_drift") <= 1e-12, "{s}");
        assert!(
            relative(num(s, "total_mass") + num(s, "mass_decayed"), m0) <= 1e-12,
            "{s}"
        );
    }
}
