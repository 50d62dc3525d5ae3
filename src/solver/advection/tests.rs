//! Tests of the advection fields: exactness of the rigid map, the swirl's return, Jacobians,
//! thread-count independence, validation messages.

use super::*;

fn rigid3(w: [f64; 3], c: [f64; 3], v: [f64; 3]) -> Advection<3> {
    Advection::Rigid {
        angular_velocity: w,
        center: Vector::<3>::from(c),
        velocity: Vector::<3>::from(v),
    }
}

/// Points spread over the paper's channel (radii 0.25..0.5, |z| <= 0.125).
fn ring_points() -> Vec<Vector<3>> {
    (0..200)
        .map(|i| {
            let a = i as f64 * 0.731;
            let r = 0.25 + 0.25 * ((i * 37 % 101) as f64 / 100.0);
            Vector::<3>::new(r * a.cos(), r * a.sin(), 0.125 * (a * 1.7).sin())
        })
        .collect()
}

/// The rigid map by its Taylor series, an oracle independent of the closed form:
/// x = c + sum A^n / n! (x0 - c) + dt sum A^n / (n + 1)! v, 60 terms (converged for
/// theta <= 3: 3^60 / 60! ~ 1e-53).
fn rigid_taylor(w: [f64; 3], c: Vector<3>, v: Vector<3>, dt: f64, x0: Vector<3>) -> Vector<3> {
    let a = skew::<3>(w) * dt;
    let (mut p, mut q) = (x0 - c, v * dt);
    let (mut sp, mut sq) = (p, q);
    for n in 1..60 {
        p = a * p / n as f64;
        q = a * q / (n + 1) as f64;
        sp += p;
        sq += q;
    }
    c + sp + sq
}

#[test]
fn rigid_ten_revolutions_in_ten_thousand_steps() {
    // omega = 4 about z through the origin (the paper's scenes) and about a tilted axis
    // through an off-origin centre.
    for (w, c) in [
        ([0.0, 0.0, 4.0], [0.0; 3]),
        ([1.0, -2.0, 3.0], [0.1, 0.2, -0.3]),
    ] {
        let field = rigid3(w, c, [0.0; 3]);
        let wn = omega_norm::<3>(w);
        let rev = 2.0 * PI / wn;
        let steps = 10_000;
        let dt = 10.0 * rev / steps as f64;
        let start = ring_points();
        let mut xs = start.clone();
        let mut det = vec![0.0; xs.len()];
        for k in 0..steps {
            field.flow_map_points(&mut xs, Some(&mut det), k as f64 * dt, (k + 1) as f64 * dt);
            // Exactly 1: rigid advection leaves volumes bitwise unchanged.
            assert!(det.iter().all(|&d| d == 1.0));
        }
        let mut worst = 0.0_f64;
        for (x, x0) in xs.iter().zip(&start) {
            let once = field.flow_map(x0, 0.0, 10.0 * rev).0;
            // Relative to the distance from the axis point (the radius in the paper's scene).
            let r = (x0 - Vector::<3>::from(c)).norm();
            worst = worst.max((x - once).norm() / r).max((x - x0).norm() / r);
        }
        eprintln!(
            "rigid 10 revolutions in {steps} steps, |omega| = {wn}: max rel. error {worst:.2e}"
        );
        // 1e4 compositions of a rotation accurate to a few ulps: ~1e-12 expected; the issue
        // asks 1e-10.
        assert!(worst < 1e-10, "{worst}");
        // The Jacobian is a rotation: det 1 and orthogonal to round-off (1e-14: a few ulps of
        // the nine products in the determinant).
        let (_, f) = field.flow_map(&start[0], 0.0, 0.37);
        assert!((types::det(&f) - 1.0).abs() < 1e-14);
        assert!((f.transpose() * f - Matrix::<3>::identity()).norm() < 1e-14);
    }
}

#[test]
fn rigid_2d_rotation() {
    let field = Advection::<2>::Rigid {
        angular_velocity: [0.0, 0.0, 4.0],
        center: Vector::<2>::new(0.5, -0.5),
        velocity: Vector::<2>::zeros(),
    };
    let x0 = Vector::<2>::new(1.5, -0.5);
    // A quarter turn about (0.5, -0.5) takes (1.5, -0.5) to (0.5, 0.5).
    let (x, f) = field.flow_map(&x0, 1.0, 1.0 + PI / 8.0);
    assert!((x - Vector::<2>::new(0.5, 0.5)).norm() < 1e-15);
    assert!((types::det(&f) - 1.0).abs() < 1e-15);
    let mut xs = vec![x0; 3];
    let dt = 2.0 * PI / 4.0 / 1000.0;
    for k in 0..10_000 {
        field.flow_map_points(&mut xs, None, k as f64 * dt, (k + 1) as f64 * dt);
    }
    // 10 revolutions: back to the start (1e-10 relative to the radius 1, as in 3-D).
    assert!((xs[0] - x0).norm() < 1e-10, "{}", (xs[0] - x0).norm());
}

#[test]
fn rigid_composition_is_a_group() {
    let field = rigid3([0.3, -1.2, 4.0], [0.1, 0.0, 0.2], [0.5, 0.25, -1.0]);
    for x in ring_points().iter().take(20) {
        let (x1, f1) = field.flow_map(x, 0.2, 0.9);
        let (x2, f2) = field.flow_map(&x1, 0.9, 2.1);
        let (y, g) = field.flow_map(x, 0.2, 2.1);
        // Round-off: a few ulps of |x| + |v| t ~ 2.
        assert!((x2 - y).norm() < 1e-14, "{}", (x2 - y).norm());
        assert!((f2 * f1 - g).norm() < 1e-14);
        // Backward in time inverts.
        let (back, _) = field.flow_map(&y, 2.1, 0.2);
        assert!((back - x).norm() < 1e-14);
    }
}

#[test]
fn rigid_matches_taylor_series_across_the_series_switch_and_at_zero() {
    let c = Vector::<3>::new(0.1, -0.2, 0.3);
    let v = Vector::<3>::new(0.7, -0.4, 0.2);
    let x0 = Vector::<3>::new(0.4, 0.3, -0.1);
    let axis = Vector::<3>::new(1.0, 2.0, -2.0) / 3.0;
    for theta in [
        0.0,
        1e-300,
        1e-12,
        1e-8,
        1e-4,
        0.1,
        0.5,
        1.0 - 1e-12,
        1.0,
        1.0 + 1e-12,
        2.0,
        3.0,
    ] {
        let dt = 0.5;
        let w = axis * (theta / dt);
        let w = [w[0], w[1], w[2]];
        let field = rigid3(w, [c[0], c[1], c[2]], [v[0], v[1], v[2]]);
        let x = field.flow_map(&x0, 1.0, 1.0 + dt).0;
        let oracle = rigid_taylor(w, c, v, dt, x0);
        // Both are accurate to a few ulps of |x| ~ 1.
        assert!(
            (x - oracle).norm() < 4e-16 * 4.0,
            "theta = {theta}: {}",
            (x - oracle).norm()
        );
    }
    // Zero angular velocity: exactly the translation, exactly the identity Jacobian.
    let field = rigid3([0.0; 3], [1.0, 2.0, 3.0], [v[0], v[1], v[2]]);
    let (x, f) = field.flow_map(&x0, 0.0, 0.25);
    assert_eq!(f, Matrix::<3>::identity());
    assert_eq!(
        x,
        Vector::<3>::new(1.0, 2.0, 3.0) + (x0 - Vector::<3>::new(1.0, 2.0, 3.0)) + v * 0.25
    );
    assert!((x - (x0 + v * 0.25)).norm() < 1e-15);
}

#[test]
fn rigid_with_translation_matches_numerical_integration() {
    let w = [1.0, -2.0, 3.0];
    let c = Vector::<3>::new(0.3, 0.1, -0.2);
    let v = Vector::<3>::new(0.5, -1.0, 2.0);
    let field = Advection::Rigid {
        angular_velocity: w,
        center: c,
        velocity: v,
    };
    let wm = skew::<3>(w);
    let rhs = |y: &Augmented<3>| Augmented(wm * (y.0 - c) + v, wm * y.1);
    for x0 in ring_points().iter().take(10) {
        // theta = |omega| dt = 3.7 * 3 ~ 11 rad: well past the small-angle branch.
        let (y, stats) = dopri5(rhs, Augmented(*x0, Matrix::identity()), 3.0, 1e-13);
        let (x, f) = field.flow_map(x0, 0.0, 3.0);
        // DOP5 at 1e-13 per step over ~ 1e3 steps: global error ~ 1e-11.
        assert!((x - y.0).norm() < 1e-10, "{}", (x - y.0).norm());
        assert!((f - y.1).norm() < 1e-10);
        assert!(stats.accepted > 10);
    }
}

#[test]
fn swirl_unit_field_gradient_and_divergence() {
    let h = 1e-6;
    for k in 0..50 {
        let a = k as f64;
        let p3 = Vector::<3>::new((a * 0.37).fract(), (a * 0.61).fract(), (a * 0.83).fract());
        let (_, g) = swirl_unit(&p3);
        // Divergence-free to round-off (terms ~ 2 pi).
        assert!(g.trace().abs() < 1e-14, "{}", g.trace());
        for j in 0..3 {
            let mut e = Vector::<3>::zeros();
            e[j] = h;
            let fd = (swirl_unit(&(p3 + e)).0 - swirl_unit(&(p3 - e)).0) / (2.0 * h);
            // Central differences: h^2 |a'''| ~ 1e-12 * (2 pi)^3 * 4 plus 1e-16 / h.
            assert!(
                (fd - g.column(j)).norm() < 1e-8,
                "{}",
                (fd - g.column(j)).norm()
            );
        }
        let p2 = Vector::<2>::new(p3[0], p3[1]);
        let (_, g) = swirl_unit(&p2);
        assert!(g.trace().abs() < 1e-14);
        for j in 0..2 {
            let mut e = Vector::<2>::zeros();
            e[j] = h;
            let fd = (swirl_unit(&(p2 + e)).0 - swirl_unit(&(p2 - e)).0) / (2.0 * h);
            assert!((fd - g.column(j)).norm() < 1e-8);
        }
    }
}

/// Grid of points in the swirl's cube (of side `scale` about `center`).
fn grid<const D: usize>(center: Vector<D>, scale: f64, n: usize) -> Vec<Vector<D>> {
    let total = n.pow(D as u32);
    (0..total)
        .map(|mut i| {
            Vector::<D>::from_fn(|_, _| {
                let k = i % n;
                i /= n;
                // Cell centres, off the invariant faces.
                (k as f64 + 0.5) / n as f64 - 0.5
            }) * scale
                + center
        })
        .collect()
}

/// Composes `steps` equal steps over [0, T] and returns (max |x_T - x_0| / scale,
/// max |det F_{T/2 step product} - 1| over the steps, RHS evaluations per point).
fn swirl_return<const D: usize>(
    field: &Advection<D>,
    pts: &[Vector<D>],
    steps: usize,
) -> (f64, f64, f64) {
    let Advection::Swirl { period, scale, .. } = *field else {
        unreachable!()
    };
    let mut worst = 0.0_f64;
    let mut worst_det = 0.0_f64;
    let mut evals = 0u64;
    for x0 in pts {
        let mut x = *x0;
        let mut det = 1.0;
        for k in 0..steps {
            let (t0, t1) = (
                period * k as f64 / steps as f64,
                period * (k + 1) as f64 / steps as f64,
            );
            let ((y, f), st) = field.flow_map_with_stats(&x, t0, t1);
            evals += u64::from(st.evaluations);
            x = y;
            det *= types::det(&f);
            worst_det = worst_det.max((det - 1.0).abs());
        }
        worst = worst.max((x - x0).norm() / scale);
    }
    (worst, worst_det, evals as f64 / pts.len() as f64)
}

#[test]
fn swirl_2d_returns_after_the_period() {
    // LeVeque's single vortex on a 2 m square centred at (1, -1): T = 4 s, amplitude 1 / s.
    let tol = SWIRL_DEFAULT_TOLERANCE;
    let field = Advection::<2>::swirl(4.0, 1.0, Vector::<2>::new(1.0, -1.0), 2.0);
    field.validate().unwrap();
    let pts = grid(Vector::<2>::new(1.0, -1.0), 2.0, 12);
    for steps in [1, 2, 40] {
        let (ret, det, evals) = swirl_return(&field, &pts, steps);
        eprintln!(
            "swirl 2-D T = 4, tol {tol:e}, {steps} steps: return {ret:.2e} of scale, |det F - 1| <= {det:.2e}, {evals:.0} RHS evals / point"
        );
        // Global error of an adaptive DP5 run: a small multiple of the local tolerance;
        // 100 tol leaves room for the error growth in the strongly sheared vortex.
        assert!(ret < 100.0 * tol, "{ret}");
        assert!(det < 100.0 * tol, "{det}");
    }
    // A tighter tolerance tightens the return error (the error control works).
    let tight = Advection::Swirl {
        period: 4.0,
        amplitude: 1.0,
        center: Vector::<2>::new(1.0, -1.0),
        scale: 2.0,
        tolerance: 1e-13,
    };
    let (ret, det, evals) = swirl_return(&tight, &pts, 2);
    eprintln!(
        "swirl 2-D T = 4, tol 1e-13, 2 steps: return {ret:.2e}, |det F - 1| <= {det:.2e}, {evals:.0} RHS evals / point"
    );
    assert!(ret < 1e-11 && det < 1e-11, "{ret} {det}");
}

#[test]
fn swirl_3d_returns_after_the_period() {
    // LeVeque's 3-D deformation: T = 3 s on the unit cube (here of side 0.5 m about the origin).
    let tol = SWIRL_DEFAULT_TOLERANCE;
    let field = Advection::<3>::swirl(3.0, 1.0, Vector::<3>::zeros(), 0.5);
    field.validate().unwrap();
    let pts = grid(Vector::<3>::zeros(), 0.5, 6);
    for steps in [2, 30] {
        let (ret, det, evals) = swirl_return(&field, &pts, steps);
        eprintln!(
            "swirl 3-D T = 3, tol {tol:e}, {steps} steps: return {ret:.2e} of scale, |det F - 1| <= {det:.2e}, {evals:.0} RHS evals / point"
        );
        assert!(ret < 100.0 * tol, "{ret}");
        assert!(det < 100.0 * tol, "{det}");
    }
    // The map over the whole period in one call is the identity (d sigma = 0 to round-off).
    let x0 = Vector::<3>::new(0.1, -0.05, 0.2);
    let (x, f) = field.flow_map(&x0, 0.0, 3.0);
    assert!((x - x0).norm() < 1e-15 && (f - Matrix::<3>::identity()).norm() < 1e-15);
    // Half way the field has really deformed the points (the test above is not vacuous).
    let moved = pts
        .iter()
        .map(|p| (field.flow_map(p, 0.0, 1.5).0 - p).norm())
        .fold(0.0, f64::max);
    assert!(moved > 0.1, "{moved}");
    // Every point stays in its cube (the faces are invariant; 1e-12: the tolerance times
    // the global error growth, far below the spacing).
    let (lo, hi) = field.swirl_cube().unwrap();
    assert_eq!(
        (lo, hi),
        (Vector::<3>::repeat(-0.25), Vector::<3>::repeat(0.25))
    );
    for p in &pts {
        let y = field.flow_map(p, 0.0, 1.5).0;
        assert!(y.iter().all(|c| c.abs() <= 0.25 + 1e-12));
    }
}

#[test]
fn swirl_jacobian_matches_central_differences() {
    let field = Advection::Swirl {
        period: 3.0,
        amplitude: 1.0,
        center: Vector::<3>::zeros(),
        scale: 1.0,
        tolerance: 1e-14,
    };
    let h = 1e-5;
    for x0 in grid(Vector::<3>::zeros(), 0.8, 3).iter().take(10) {
        let (_, f) = field.flow_map(x0, 0.2, 1.1);
        for j in 0..3 {
            let mut e = Vector::<3>::zeros();
            e[j] = h;
            let fd = (field.flow_map(&(x0 + e), 0.2, 1.1).0
                - field.flow_map(&(x0 - e), 0.2, 1.1).0)
                / (2.0 * h);
            // h^2 |chi'''| ~ 1e-10 * O(100) plus the integrator's step-sequence noise 1e-14 / h.
            assert!(
                (fd - f.column(j)).norm() < 1e-6 * (1.0 + f.norm()),
                "{}",
                (fd - f.column(j)).norm()
            );
        }
        assert!((types::det(&f) - 1.0).abs() < 1e-11);
    }
}

#[test]
fn flow_map_points_independent_of_thread_count() {
    let field = Advection::<3>::swirl(3.0, 1.0, Vector::<3>::zeros(), 1.0);
    let start = grid(Vector::<3>::zeros(), 1.0, 6);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut xs = start.clone();
            let mut det = vec![0.0; xs.len()];
            field.flow_map_points(&mut xs, Some(&mut det), 0.1, 0.6);
            (xs, det)
        })
    };
    let (a, da) = run(1);
    let (b, db) = run(3);
    assert_eq!(a, b);
    assert_eq!(
        da.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
        db.iter().map(|d| d.to_bits()).collect::<Vec<_>>()
    );
    // And equal to the serial map.
    for (x0, x) in start.iter().zip(&a) {
        assert_eq!(field.flow_map(x0, 0.1, 0.6).0, *x);
    }
    // No field: positions untouched, det 1.
    let mut xs = start.clone();
    let mut det = vec![0.5; xs.len()];
    Advection::<3>::None.flow_map_points(&mut xs, Some(&mut det), 0.0, 1.0);
    assert_eq!(xs, start);
    assert!(det.iter().all(|&d| d == 1.0));
}

#[test]
fn max_speed_bounds_the_velocity() {
    let rigid = rigid3([0.0, 3.0, 4.0], [0.1, 0.0, 0.0], [0.3, 0.0, -0.4]);
    let swirl2 = Advection::<2>::swirl(4.0, 1.5, Vector::<2>::new(0.2, 0.1), 2.0);
    let swirl3 = Advection::<3>::swirl(3.0, 1.5, Vector::<3>::zeros(), 2.0);
    let bc = Vector::<3>::new(0.0, 0.0, 0.1);
    let mut best = [0.0_f64; 3];
    for k in 0..20_000 {
        let a = k as f64;
        let d = Vector::<3>::new((a * 0.37).sin(), (a * 0.61).cos(), (a * 0.83).sin());
        let x = bc + d / d.norm().max(1.0);
        let t = (a * 0.1).fract() * 4.0;
        best[0] = best[0].max(rigid.velocity(&x, t).norm() / rigid.max_speed(&bc, 1.0, t));
        best[1] = best[1].max(
            swirl2.velocity(&Vector::<2>::new(x[0], x[1]), t).norm()
                / swirl2.max_speed(&Vector::zeros(), 1.0, t),
        );
        best[2] = best[2].max(swirl3.velocity(&x, t).norm() / swirl3.max_speed(&bc, 1.0, t));
    }
    for b in best {
        assert!(b <= 1.0 && b > 0.5, "{best:?}");
    }
    assert_eq!(Advection::<3>::None.max_speed(&bc, 1.0, 0.0), 0.0);
    // |omega| r + |v| for the paper's scenes: 4 * 0.5.
    let paper = rigid3([0.0, 0.0, 4.0], [0.0; 3], [0.0; 3]);
    assert_eq!(paper.max_speed(&Vector::zeros(), 0.5, 0.0), 2.0);
}

#[test]
fn validation_names_field_and_limit() {
    let e = Advection::<2>::Rigid {
        angular_velocity: [1.0, 0.0, 4.0],
        center: Vector::zeros(),
        velocity: Vector::zeros(),
    };
    assert_eq!(
        e.validate().unwrap_err().to_string(),
        "advection rigid: in 2-D the angular velocity must be about z, got x = 1 rad/s, y = 0 rad/s (must be 0)"
    );
    let e = rigid3([0.0, f64::NAN, 4.0], [0.0; 3], [0.0; 3]);
    assert_eq!(
        e.validate().unwrap_err().to_string(),
        "advection rigid: angular_velocity must be finite, got NaN"
    );
    let e = rigid3([0.0, 0.0, 4.0], [0.0; 3], [0.0, f64::INFINITY, 0.0]);
    assert_eq!(
        e.validate().unwrap_err().to_string(),
        "advection rigid: velocity must be finite, got inf"
    );
    let e = Advection::<3>::swirl(0.0, 1.0, Vector::zeros(), 1.0);
    assert_eq!(
        e.validate().unwrap_err().to_string(),
        "advection swirl: period must be > 0 s, got 0 s"
    );
    let e = Advection::<3>::swirl(1.0, 1.0, Vector::zeros(), -2.0);
    assert_eq!(
        e.validate().unwrap_err().to_string(),
        "advection swirl: scale must be > 0 m, got -2 m"
    );
    let e = Advection::<2>::Swirl {
        period: 1.0,
        amplitude: 1.0,
        center: Vector::zeros(),
        scale: 1.0,
        tolerance: 1e-16,
    };
    assert_eq!(
        e.validate().unwrap_err().to_string(),
        "advection swirl: tolerance must be in [1e-14, 1e-3], got 1e-16"
    );
    let e = Advection::<4>::swirl(1.0, 1.0, Vector::zeros(), 1.0);
    assert_eq!(
        e.validate().unwrap_err().to_string(),
        "advection swirl: only 2-D and 3-D scenes are supported, the scene is 4-D"
    );
    assert_eq!(Advection::<3>::None.validate(), Ok(()));
    assert_eq!(
        rigid3([0.0, 0.0, 4.0], [0.0; 3], [0.0; 3]).validate(),
        Ok(())
    );
    assert!(
        Advection::<2>::swirl(4.0, 1.0, Vector::zeros(), 1.0)
            .validate()
            .is_ok()
    );
}

/// Cost of the swirl map (run by the full test command; prints the numbers quoted in the
/// report): `cargo test --release --lib swirl_cost -- --ignored --nocapture`.
#[test]
#[ignore]
fn swirl_cost() {
    for tol in [1e-8, 1e-10, 1e-12] {
        let field = Advection::Swirl {
            period: 3.0,
            amplitude: 1.0,
            center: Vector::<3>::zeros(),
            scale: 1.0,
            tolerance: tol,
        };
        let pts = grid(Vector::<3>::zeros(), 1.0, 10);
        for steps in [2, 100, 1000] {
            let t = std::time::Instant::now();
            let (ret, det, evals) = swirl_return(&field, &pts, steps);
            let secs = t.elapsed().as_secs_f64();
            eprintln!(
                "3-D swirl tol {tol:e}, {steps:4} steps/period: return {ret:.1e}, |det-1| {det:.1e}, {evals:6.0} evals/point/period, {:.1} us/point/period ({:.0} ns/eval), 1 thread",
                secs / pts.len() as f64 * 1e6,
                secs / (evals * pts.len() as f64) * 1e9
            );
        }
    }
}

#[test]
fn non_finite_points_do_not_hang() {
    let field = Advection::<2>::swirl(4.0, 1.0, Vector::zeros(), 1.0);
    let (x, _) = field.flow_map(&Vector::<2>::new(f64::NAN, 0.0), 0.0, 1.0);
    assert!(x[0].is_nan());
}
