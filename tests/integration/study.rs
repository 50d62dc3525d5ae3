//! The study command: a tiny sweep writes its CSVs with the documented columns and
//! finite values, and the random-walk baseline's density estimate is right. Nothing here
//! asserts wall time.

use otm_sim::solver::Vector;
use otm_sim::study::{self, random_walk};

#[test]
fn quick_sweep_writes_the_columns_and_finite_values() {
    let out = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("study-quick");
    let _ = std::fs::remove_dir_all(&out);
    let res = study::run(&study::Options {
        quick: true,
        out: out.clone(),
        no_fipy: true,
        knobs: vec![],
        threads: 1,
        replot: false,
        root: env!("CARGO_MANIFEST_DIR").into(),
    })
    .expect("quick study runs");
    assert!(!res.accuracy.is_empty());

    let mut rd = csv::Reader::from_path(out.join("accuracy.csv")).expect("accuracy.csv");
    let header: Vec<String> = rd.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(header, study::ACCURACY_COLUMNS.map(String::from).to_vec());
    let mut n = 0;
    for rec in rd.records() {
        let rec = rec.unwrap();
        n += 1;
        assert_eq!(&rec[header.len() - 1], "ok", "run failed: {rec:?}");
        for (name, v) in header.iter().zip(rec.iter()).skip(3) {
            if name == "scheme" || name == "status" {
                continue;
            }
            let x: f64 = v
                .parse()
                .unwrap_or_else(|_| panic!("{name} = {v:?} is not a number"));
            assert!(x.is_finite(), "{name} = {x} in {rec:?}");
        }
        let col = |c: &str| -> f64 {
            rec[header.iter().position(|h| h == c).unwrap()]
                .parse()
                .unwrap()
        };
        // Masses are constant: the drift is exactly 0.
        assert_eq!(col("mass_drift"), 0.0);
        // A rigid rotation is exact to round-off (positions O(1) m, 8 steps).
        assert!(
            col("rotation_error") < 1e-12,
            "rotation error {}",
            col("rotation_error")
        );
        assert!(col("min_det_f") > 0.0 && col("steps") >= 1.0);
        // The coarse mesh's density error at t = 0.05 / 0.2 is ~0.1 (the reference implementation, docs/numerics.md: 0.103 / 0.066);
        // 0.3 only catches a broken measurement, not a regression of accuracy.
        assert!(col("density_rms") > 0.0 && col("density_rms") < 0.3);
    }
    assert_eq!(n, res.accuracy.len());
    for f in [
        "baselines.csv",
        "stability.csv",
        "advection.csv",
        "study_tables.md",
        "accuracy_density_t0.2.png",
        "accuracy_position_t0.05.png",
    ] {
        let len = std::fs::metadata(out.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{f} missing or empty");
    }
    for b in &res.baselines {
        assert!(b.density_rms.is_finite() && b.wall_s.is_finite(), "{b:?}");
    }
    // The CSVs read back (the --replot path) to the same rows.
    let again = study::replot(&out).expect("replot");
    assert_eq!(again.accuracy.len(), res.accuracy.len());
    assert_eq!(again.baselines.len(), res.baselines.len());
    // The high-Peclet quick sweep (Pe 1e4): every method scored, mass exact, OTM's centre of
    // mass exact to round-off (rigid rotation in closed form, diffusion conserves it). Measured:
    // OTM coarse l2 0.133 against the random walk's 0.178 (2000 particles): the rotation costs
    // OTM nothing, while the walk's KDE smears the front.
    let len = std::fs::metadata(out.join("peclet.png"))
        .map(|m| m.len())
        .unwrap_or(0);
    assert!(len > 0, "peclet.png missing or empty");
    assert_eq!(again.peclet.len(), res.peclet.len());
    let otm_pe = res
        .peclet
        .iter()
        .find(|r| r.method == "otm")
        .expect("otm peclet row");
    let rw_pe = res
        .peclet
        .iter()
        .find(|r| r.method == "random_walk")
        .expect("random-walk peclet row");
    assert_eq!(otm_pe.status, "ok");
    assert!(otm_pe.com < 1e-12 && otm_pe.mass_drift == 0.0, "{otm_pe:?}");
    assert!(
        otm_pe.l2 > 0.0 && otm_pe.l2 < rw_pe.l2,
        "{otm_pe:?} vs {rw_pe:?}"
    );
    let table = std::fs::read_to_string(out.join("study_tables.md")).unwrap();
    assert!(table.contains("### Winner at equal wall time"));
    // Our kappa = 0 rotation of the ring's blob keeps its peak exactly.
    let otm = res
        .advection
        .iter()
        .find(|a| a.method == "otm")
        .expect("otm ring row");
    assert_eq!(otm.peak, 1.0);
    assert!(
        otm.density_rms == 0.0 && otm.position_rms < 1e-12,
        "{otm:?}"
    );
}

/// Mass-weighted RMS of |rho_hat - rho| over the peak for `n` standard-normal samples.
fn kde_error(n: usize, factor: f64, smoothed: bool) -> f64 {
    // Particles from (almost) one point with kappa t = 0.5: per-axis variance 2 kappa t = 1.
    let mut rw = random_walk::RandomWalk::<3>::uniform_ball(n, 1e-12, 1.0, 1.0, f64::INFINITY, 11);
    rw.advance_to(0.5, 0.5);
    let h = random_walk::silverman_bandwidth(&rw.positions) * factor;
    let rho = random_walk::kde_at_particles(&rw.positions, rw.mass, h);
    // The KDE's expectation is the density convolved with the kernel: variance 1 + h^2.
    let var: f64 = if smoothed { 1.0 + h * h } else { 1.0 };
    let total = rw.mass * n as f64;
    let gauss = |x: &Vector<3>| {
        total * (-x.norm_squared() / (2.0 * var)).exp()
            / (2.0 * std::f64::consts::PI * var).powf(1.5)
    };
    let peak = gauss(&Vector::<3>::zeros());
    let s2: f64 = rw
        .positions
        .iter()
        .zip(&rho)
        .map(|(x, r)| (r - gauss(x)).powi(2))
        .sum();
    (s2 / n as f64).sqrt() / peak
}

#[test]
fn kde_recovers_a_gaussian() {
    // 20000 samples, Silverman's h = 0.24: the noise of a 3-D Gaussian KDE is
    // sqrt(R(K) / (n h^3 rho)) ~ 4 % of the peak at the peak (less on average); the bias against
    // the unsmoothed density adds ~h^2 = 6 % at the peak. Measured (seed 11): 0.025 against the
    // kernel-smoothed Gaussian, 0.040 against the Gaussian, 0.22 with a 4x bandwidth; the bounds
    // leave ~1.5-2x for the seed, and the 4x-bandwidth case shows the bound can fail.
    let noise = kde_error(20_000, 1.0, true);
    assert!(noise < 0.04, "KDE vs the kernel-smoothed Gaussian: {noise}");
    let total = kde_error(20_000, 1.0, false);
    assert!(total < 0.08, "KDE vs the Gaussian: {total}");
    // A four times too wide kernel must fail the same bound (the test can see a bad KDE).
    let wide = kde_error(20_000, 4.0, false);
    eprintln!("kde errors: noise {noise:.4}, total {total:.4}, 4x bandwidth {wide:.4}");
    assert!(wide > 0.08, "over-smoothed KDE vs the Gaussian: {wide}");
}

#[test]
fn pareto_front_and_interpolation() {
    let pts = [
        (1.0, 0.5),
        (2.0, 0.6),
        (3.0, 0.2),
        (4.0, 0.2),
        (0.5, f64::NAN),
    ];
    assert_eq!(study::pareto(&pts), vec![0, 2]);
    // y = x^-1 through (1, 1) and (10, 0.1): exact in log-log.
    let curve = [(1.0, 1.0), (10.0, 0.1)];
    let y = study::loglog_interp(&curve, 3.0).unwrap();
    assert!((y - 1.0 / 3.0).abs() < 1e-12);
    let x = study::loglog_solve(&curve, 0.5).unwrap();
    assert!((x - 2.0).abs() < 1e-12);
    // No extrapolation.
    assert!(study::loglog_interp(&curve, 20.0).is_none());
}

/// The high-Peclet study's pieces: the exact solution on the probes carries
/// the disc's mass, OTM's kappa = 0 revolution is exact (its error is the error of representing
/// the initial disc, to round-off), the random walk's mass is exact, and the quick sweep (run
/// by the test above) is scored on the same probes.
#[test]
fn peclet_exact_mass_and_exact_rotation() {
    use otm_sim::mesh::{self, BallMesh, PaperSize};
    use otm_sim::study::peclet;
    // The exact density on the probes integrates to pi R^2 (midpoint rule; the window holds
    // all but exp(-12.5) of the profile; at Pe 1e4 the front is 1.2 probe spacings wide).
    let kappa = peclet::kappa_of(1e4);
    let probes = peclet::Probes {
        half_width: peclet::half_width(kappa),
        n: 160,
    };
    let ex = peclet::exact(kappa).unwrap();
    let rho = probes.exact(&ex);
    let mass: f64 = rho.iter().sum::<f64>() * probes.spacing().powi(2);
    let pi = std::f64::consts::PI;
    assert!(
        (mass - pi).abs() < 1e-3 * pi,
        "exact mass on the probes {mass}"
    );

    // kappa = 0: one revolution in closed form returns every MP to its start; the L2 error is
    // then that of the initial mesh's field against the initial disc.
    let probes0 = peclet::Probes {
        half_width: peclet::half_width(0.0),
        n: 160,
    };
    let rho0 = probes0.exact(&peclet::exact(0.0).unwrap());
    let case = peclet::OtmCase {
        name: "coarse".into(),
        mesh: BallMesh::Paper(PaperSize::Coarse),
        settings: otm_sim::solver::Settings {
            threads: 1,
            ..Default::default()
        },
    };
    let row = peclet::otm_row(&case, f64::INFINITY, 0.0, &probes0, &rho0).unwrap();
    let disc = mesh::ball::<2>(peclet::center_at(0.0), peclet::RADIUS, &case.mesh, 1).unwrap();
    let f0 = peclet::otm_field(
        &disc.points,
        &vec![1.0; disc.points.len()],
        &disc.nodes,
        &disc.boundary,
        &probes0.points(),
    )
    .unwrap();
    let l2_initial = peclet::relative_l2(&f0, &rho0);
    eprintln!(
        "kappa = 0: l2 after one revolution {} vs initial {l2_initial}",
        row.l2
    );
    assert_eq!(row.status, "ok");
    assert!(
        (row.l2 - l2_initial).abs() < 1e-12,
        "l2 {} vs {l2_initial}",
        row.l2
    );
    // On these probes the initial field is the disc itself (measured 2.5e-17: no probe falls
    // in the thin band between the circle and the boundary polygon); a broken field (densities
    // 0, the polygon test inverted) or a wrong rotation gives an l2 of order 1.
    assert!(
        l2_initial < 1e-9 && row.l2 < 1e-9,
        "{l2_initial} {}",
        row.l2
    );
    assert!(row.com < 1e-12 && row.mass_drift == 0.0, "{row:?}");
    assert_eq!(row.peak, 1.0);

    // The random walk's particles carry exactly the disc's mass; its centre-of-mass error is
    // sampling noise: per axis sqrt((R^2 / 4 + 2 kappa T) / n) = 0.011 R for n = 2000.
    let rw = peclet::random_walk_rows(2000, 1e4, kappa, &probes, &rho);
    assert!(rw[0].mass_drift.abs() < 1e-14, "{:?}", rw[0]);
    assert!(rw[0].com < 0.05, "{:?}", rw[0]);
    // The oracle's bandwidth is the best of a set that contains Silverman's.
    assert!(rw[1].l2 <= rw[0].l2);
}
