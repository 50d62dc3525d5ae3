//! The message builders: every field from its source, the cloud subset.

use super::*;

/// `n` MPs on a line, MP i at x = i with density 2i, volume 3i, mass 4i (exact in FLOAT32).
fn line(n: usize) -> Snapshot {
    let f = |k: f64| (0..n).map(|i| k * i as f64).collect::<Vec<f64>>();
    Snapshot {
        time: 1.5,
        points: (0..n).map(|i| [i as f64, 0.0, 0.0]).collect(),
        densities: f(2.0),
        volumes: f(3.0),
        masses: f(4.0),
        nodes: vec![],
    }
}

fn rows(c: &PointCloud2) -> Vec<[f32; 6]> {
    c.data
        .chunks_exact(24)
        .map(|r| {
            std::array::from_fn(|k| f32::from_le_bytes(r[4 * k..4 * k + 4].try_into().unwrap()))
        })
        .collect()
}

/// Every number of ~/status comes from its source field (the report's and the tick's) (distinct values: a field copied
/// from the wrong one shows).
#[test]
fn solver_status_carries_the_step_report_and_the_tick() {
    let r = crate::solver::StepReport {
        time: 1.0,
        step: 2,
        dt: 3.0,
        dt_limit_diffusive: 4.0,
        dt_limit_advective: 5.0,
        dt_limit_displacement: 6.0,
        dt_limit_wall: 7.0,
        dt_limited_by: crate::solver::DtLimit::Wall,
        kappa: 8.0,
        node_count: 9,
        point_count: 10,
        total_mass: 11.0,
        mass_injected: 34.0,
        mass_removed: 35.0,
        mass_decayed: 36.0,
        mass_drift: 12.0,
        mean_density: 13.0,
        occupied_volume: 14.0,
        max_node_radius: 15.0,
        second_moment: 16.0,
        min_det_f: 17.0,
        newton_iterations_max: 18,
        newton_fallbacks: 19,
        neighborhood_growths: 20,
        failed_solves: 33,
        rebuilds: 21,
        rejected_steps: 22,
        nodes_projected: 23,
        points_projected: 24,
        spill_ratio: 25.0,
        spill_measured: 26.0,
        under_resolved: true,
        ..Default::default()
    };
    let out = TickOutput {
        summary: r.clone(),
        substeps: 27,
        step_wall: 28.0,
        achieved_rtf: 29.0,
        achieved_rate_hz: 30.0,
        short_ticks: 31,
        late_ticks: 32,
        state: simulation_state::PAUSED,
        ..TickOutput::default()
    };
    let s = node_status(&out, "map", "precise");
    assert_eq!(s.header.stamp, Time::from_seconds(1.0));
    assert_eq!(s.header.frame_id, "map");
    let floats = [
        s.sim_time,
        s.dt,
        s.dt_limit_diffusive,
        s.dt_limit_advective,
        s.dt_limit_displacement,
        s.dt_limit_wall,
        s.kappa,
        s.total_mass,
        s.mass_injected,
        s.mass_removed,
        s.mass_decayed,
        s.mass_drift,
        s.mean_density,
        s.occupied_volume,
        s.max_node_radius,
        s.second_moment,
        s.min_det_f,
        s.spill_ratio,
        s.spill_measured,
        s.step_wall_time,
        s.real_time_factor,
        s.tick_rate,
    ];
    assert_eq!(
        floats,
        [
            1.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 11.0, 34.0, 35.0, 36.0, 12.0, 13.0, 14.0, 15.0,
            16.0, 17.0, 25.0, 26.0, 28.0, 29.0, 30.0
        ]
    );
    let ints = [
        s.step,
        s.node_count,
        s.point_count,
        u64::from(s.newton_iterations_max),
        s.newton_fallbacks,
        s.neighbourhood_growths,
        u64::from(s.failed_solves),
        s.rebuilds,
        s.rejected_steps,
        s.nodes_projected,
        s.points_projected,
        u64::from(s.substeps),
        s.short_ticks,
        s.late_ticks,
    ];
    assert_eq!(ints, [2, 9, 10, 18, 19, 20, 33, 21, 22, 23, 24, 27, 31, 32]);
    assert_eq!(s.dt_limited_by, "wall");
    assert!(s.under_resolved && s.paused);
    assert_eq!(s.accuracy, "precise");
    let h = SolverStatus {
        substeps: 1,
        step_wall_time: 0.5,
        ..solver_status(&r, "map", "precise")
    };
    assert_eq!((h.substeps, h.step_wall_time, h.tick_rate), (1, 0.5, 0.0));
    // Without a tick the report's numbers are the same.
    assert_eq!((h.sim_time, h.dt_limited_by.as_str()), (1.0, "wall"));
}

#[test]
fn the_subset_has_at_most_max_points_and_all_below_it() {
    for (n, max, want) in [
        (10, 0, 10),
        (10, 10, 10),
        (10, 20, 10),
        (10, 3, 3),
        (11, 3, 3),
        (12, 5, 4),
        (100_001, 1000, 991),
        (1_000_000, 100_000, 100_000),
        (999_999, 100_000, 100_000),
        (5, 1, 1),
    ] {
        let k = decimation_stride(n, max);
        let got = subset_indices(n, k).count();
        assert_eq!(got, want, "n {n}, max {max}, stride {k}");
        assert!(max == 0 || got <= max);
        // The largest stride that still fits: one less would exceed max_points.
        if k > 1 {
            assert!(
                n.div_ceil(k - 1) > max,
                "n {n}, max {max}: stride {k} too coarse"
            );
        }
    }
    assert_eq!(decimation_stride(0, 5), 1);
    assert_eq!(subset_indices(0, 3).count(), 0);
}

#[test]
fn the_subset_is_deterministic_and_evenly_spread() {
    let (n, max) = (100_003, 1000);
    let k = decimation_stride(n, max);
    let a: Vec<usize> = subset_indices(n, k).collect();
    assert_eq!(a, subset_indices(n, k).collect::<Vec<_>>());
    // Equal gaps of k over the whole range: the first MP, and the last within k of the end.
    assert_eq!(a[0], 0);
    assert!(a.windows(2).all(|w| w[1] - w[0] == k));
    assert!(n - 1 - a[a.len() - 1] < k);
    // Every tenth of the index range holds a tenth of the subset (to one point).
    for d in 0..10 {
        let (lo, hi) = (d * n / 10, (d + 1) * n / 10);
        let c = a.iter().filter(|&&i| i >= lo && i < hi).count();
        assert!(c.abs_diff(a.len() / 10) <= 1, "decile {d}: {c}");
    }
}

#[test]
fn subset_rows_are_the_mps_own_values() {
    let snap = line(1000);
    let full = points_cloud(&snap, "world").unwrap();
    assert_eq!(full.width, 1000);
    let k = decimation_stride(1000, 64);
    assert_eq!(k, 16);
    let sub = points_cloud_subset(&snap, "world", k, None).unwrap();
    assert_eq!(sub.width, 63);
    assert_eq!(sub.height, 1);
    assert_eq!(sub.fields.len(), 6);
    assert_eq!(sub.header.stamp, full.header.stamp);
    let (f, s) = (rows(&full), rows(&sub));
    for (j, r) in s.iter().enumerate() {
        assert_eq!(*r, f[j * k], "row {j}");
        let i = (j * k) as f32;
        assert_eq!(*r, [i, 0.0, 0.0, 2.0 * i, 3.0 * i, 4.0 * i]);
    }
}

/// A snapshot whose columns differ in length is refused with the column named, whole or
/// decimated (main printed it to stderr and published an empty cloud); the node turns the
/// error into a `/rosout` and `/diagnostics` warning and skips the cloud (`node::publish_tick`).
#[test]
fn a_cloud_of_unequal_columns_is_an_error_naming_the_column() {
    let mut snap = line(100);
    snap.volumes.pop();
    for stride in [1, 7] {
        let e = points_cloud_subset(&snap, "world", stride, None).unwrap_err();
        assert_eq!(
            e,
            crate::msgs::CloudError::Length {
                name: "volume".into(),
                len: 99,
                first: "x".into(),
                expected: 100usize.div_ceil(stride),
            },
            "stride {stride}"
        );
        assert_eq!(
            e.to_string(),
            format!(
                "column 'volume' has 99 values, column 'x' has {}",
                100usize.div_ceil(stride)
            )
        );
    }
    // The nodes' cloud of the same snapshot is unaffected; an empty snapshot is an empty cloud.
    snap.nodes = vec![[1.0, 2.0, 3.0]];
    assert_eq!(nodes_cloud(&snap, "world").unwrap().width, 1);
    assert_eq!(
        points_cloud(&Snapshot::default(), "world").unwrap().width,
        0
    );
}

/// A 3-D snapshot: a jittered 9x9x9 lattice in the unit cube, density `f(x)` (mass f v).
fn cube(f: impl Fn(&[f64; 3]) -> f64) -> Snapshot {
    let mut rng = fastrand::Rng::with_seed(11);
    let n = 9;
    let h = 1.0 / n as f64;
    let points: Vec<[f64; 3]> = (0..n * n * n)
        .map(|c| {
            let g = [c % n, (c / n) % n, c / (n * n)];
            std::array::from_fn(|i| (g[i] as f64 + 0.5 + 0.3 * (rng.f64() - 0.5)) * h)
        })
        .collect();
    let volumes: Vec<f64> = points
        .iter()
        .map(|_| h * h * h * (0.8 + 0.4 * rng.f64()))
        .collect();
    let densities: Vec<f64> = points.iter().map(&f).collect();
    let masses = densities.iter().zip(&volumes).map(|(r, v)| r * v).collect();
    Snapshot {
        time: 0.25,
        points,
        densities,
        volumes,
        masses,
        nodes: vec![],
    }
}

fn column(c: &PointCloud2, name: &str) -> Option<Vec<f32>> {
    let f = c.fields.iter().find(|f| f.name == name)?;
    let step = c.point_step as usize;
    Some(
        c.data
            .chunks_exact(step)
            .map(|r| {
                let o = f.offset as usize;
                f32::from_le_bytes(r[o..o + 4].try_into().unwrap())
            })
            .collect(),
    )
}

/// `density_smoothed` is the seventh FLOAT32 field, after `mass`, only when asked for; its
/// values are the estimator's (fitted over all MPs, evaluated at the published ones), as f32;
/// the six fields before it are unchanged.
#[test]
fn density_smoothed_field_appears_after_mass_with_the_estimators_values() {
    let snap = cube(|x| 1.0 + x[0] - 0.5 * x[1] * x[2] + 0.3 * x[2] * x[2]);
    let off = points_cloud(&snap, "world").unwrap();
    let names = |c: &PointCloud2| c.fields.iter().map(|f| f.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(&off), ["x", "y", "z", "density", "volume", "mass"]);
    assert!(column(&off, DENSITY_SMOOTHED).is_none());
    for stride in [1, 5] {
        let on = points_cloud_subset(&snap, "world", stride, Some(40)).unwrap();
        assert_eq!(
            names(&on),
            [
                "x",
                "y",
                "z",
                "density",
                "volume",
                "mass",
                "density_smoothed"
            ]
        );
        let f = &on.fields[6];
        assert_eq!(
            (f.offset, f.datatype, f.count),
            (24, crate::msgs::point_field::FLOAT32, 1)
        );
        assert_eq!(on.point_step, 28);
        assert_eq!(on.row_step, 28 * on.width);
        let at: Vec<usize> = subset_indices(snap.points.len(), stride).collect();
        let expected = crate::solver::smoothing::smoothed_density(
            &snap.points,
            &snap.masses,
            &snap.volumes,
            40,
            &at,
        );
        let got = column(&on, DENSITY_SMOOTHED).unwrap();
        assert_eq!(got.len(), at.len());
        for (j, &p) in at.iter().enumerate() {
            assert_eq!(got[j], expected[j] as f32, "row {j}");
            // The field is quadratic: the fit reproduces it (to f32 here).
            let d = snap.densities[p] as f32;
            assert!(
                (got[j] - d).abs() <= 4.0 * f32::EPSILON * d,
                "row {j}: {} vs {d}",
                got[j]
            );
        }
        // The other fields are the cloud without it, row by row.
        let plain = points_cloud_subset(&snap, "world", stride, None).unwrap();
        for name in ["x", "y", "z", "density", "volume", "mass"] {
            assert_eq!(column(&on, name), column(&plain, name), "{name}");
        }
    }
}

/// A 2-D snapshot (z = 0 everywhere) is fitted in the plane: a quadratic in x, y comes back,
/// which a 3-D fit of coplanar points could not do (it falls back to m / v).
#[test]
fn density_smoothed_of_a_planar_snapshot_is_the_2d_fit() {
    let mut rng = fastrand::Rng::with_seed(12);
    let n = 30;
    let f = |x: f64, y: f64| 2.0 + x - y + 0.7 * x * y - 0.4 * y * y;
    let points: Vec<[f64; 3]> = (0..n * n)
        .map(|c| {
            let (i, j) = (c % n, c / n);
            [
                (i as f64 + 0.3 * rng.f64()) / n as f64,
                (j as f64 + 0.3 * rng.f64()) / n as f64,
                0.0,
            ]
        })
        .collect();
    let volumes = vec![1.0 / (n * n) as f64; n * n];
    // Noisy m / v: +-5 % per MP about the quadratic field, so the raw density is not the fit.
    let densities: Vec<f64> = points
        .iter()
        .map(|p| f(p[0], p[1]) * (1.0 + 0.05 * (rng.f64() - 0.5)))
        .collect();
    let masses = densities.iter().zip(&volumes).map(|(r, v)| r * v).collect();
    let snap = Snapshot {
        time: 0.0,
        points,
        densities,
        volumes,
        masses,
        nodes: vec![],
    };
    let at: Vec<usize> = (0..n * n).collect();
    let s = smoothed_densities(&snap, 40, &at);
    let rms = |v: &[f64]| {
        (v.iter()
            .zip(&snap.points)
            .map(|(r, p)| (r / f(p[0], p[1]) - 1.0).powi(2))
            .sum::<f64>()
            / v.len() as f64)
            .sqrt()
    };
    // The raw noise is uniform in +-2.5 %: rms 1.44 %. The fit averages it down.
    let (raw, fit) = (rms(&snap.densities), rms(&s));
    assert!((raw - 0.0144).abs() < 0.002, "raw {raw}");
    assert!(fit < 0.5 * raw, "fit {fit} vs raw {raw}");
}
