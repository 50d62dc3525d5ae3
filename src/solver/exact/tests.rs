use super::*;

fn ball(kappa: f64) -> DiffusingBall<3> {
    DiffusingBall::new(Vector::<3>::zeros(), 1.0, 1.0, kappa).expect("valid")
}

fn disc(kappa: f64) -> DiffusingBall<2> {
    DiffusingBall::new(Vector::<2>::zeros(), 1.0, 1.0, kappa).expect("valid")
}

/// Direct 3-D convolution: the heat kernel integrated over the ball in spherical coordinates
/// about the axis through the evaluation point (nested adaptive quadrature).
fn convolve_ball(r: f64, s: f64) -> f64 {
    let norm = (PI * s * s).powf(-1.5);
    let outer = |q: f64| {
        let inner = |theta: f64| {
            let d2 = r * r + q * q - 2.0 * r * q * theta.cos();
            2.0 * PI * q * q * theta.sin() * (-d2 / (s * s)).exp()
        };
        adaptive(&inner, 0.0, PI, 1e-14)
    };
    norm * adaptive(&outer, 0.0, 1.0, 1e-13)
}

/// Direct 2-D convolution over the unit disc in polar coordinates about the origin.
fn convolve_disc(r: f64, s: f64) -> f64 {
    let norm = 1.0 / (PI * s * s);
    let outer = |q: f64| {
        let inner = |theta: f64| {
            let d2 = r * r + q * q - 2.0 * r * q * theta.cos();
            2.0 * q * (-d2 / (s * s)).exp()
        };
        adaptive(&inner, 0.0, PI, 1e-14)
    };
    norm * adaptive(&outer, 0.0, 1.0, 1e-13)
}

const KAPPA_T: [f64; 6] = [0.001, 0.01, 0.05, 0.2, 1.0, 5.0];
const RADII: [f64; 9] = [0.0, 0.2, 0.7, 0.95, 1.0, 1.05, 1.5, 2.5, 4.0];

#[test]
fn quadrature_rules_are_exact_where_they_should_be() {
    // K15 integrates degree-22 polynomials exactly (round-off only).
    let (k, _) = kronrod(&|x: f64| x.powi(22), 0.0, 1.0);
    assert!((k - 1.0 / 23.0).abs() < 1e-16);
    let e = adaptive(&|x: f64| (-x * x).exp(), -10.0, 10.0, 1e-14);
    assert!((e - PI.sqrt()).abs() < 1e-14);
}

#[test]
fn bessel_i0e_matches_reference_values() {
    // Reference values of I0 (Abramowitz & Stegun Table 9.8 / mpmath, 16 digits).
    for (z, i0) in [
        (1.0, 1.266_065_877_752_008_4),
        (10.0, 2_815.716_628_466_254_4),
        (30.0, 781_672_297_823.977_4),
    ] {
        let got = bessel_i0e(z) * f64::exp(z);
        assert!((got / i0 - 1.0).abs() < 1e-14, "I0({z}) = {got}, want {i0}");
    }
    // Series and asymptotic branches meet at z = 25 (both ~1e-15): across the switch the
    // value moves by the function's own slope d ln I0e / dz ~ -1/(2 z) = -0.02 only.
    let lo = bessel_i0e(25.0);
    let hi = bessel_i0e(25.0 + 1e-9);
    assert!((hi / lo - 1.0 + 0.0202 * 1e-9).abs() < 1e-14, "{lo} {hi}");
}

#[test]
fn ball_density_matches_numerical_convolution() {
    let b = ball(1.0);
    let mut worst: f64 = 0.0;
    for kt in KAPPA_T {
        let s = (4.0 * kt).sqrt();
        for r in RADII {
            let want = convolve_ball(r, s);
            let got = b.density(r, kt);
            if want < 1e-280 {
                // Both underflow (kernel below exp(-650)).
                assert!(got < 1e-270, "kappa t {kt} r {r}: {got} vs {want}");
                continue;
            }
            let err = (got - want).abs() / want;
            worst = worst.max(err);
            // Both sides are ~1e-13 accurate; 1e-9 is the bar.
            assert!(err < 1e-9, "kappa t {kt} r {r}: {got} vs {want}");
        }
    }
    println!("3-D density vs convolution: worst relative error {worst:.1e}");
}

#[test]
fn ball_density_branches_agree() {
    let mut worst: f64 = 0.0;
    for h in [0.5, 0.8, 1.0, 1.3] {
        for i in 0..=60 {
            let m = 0.2 * i as f64;
            let a = ball_density_series(h, m);
            let c = ball_density_closed(h, m);
            if c < 1e-250 {
                continue;
            }
            let err = ((a - c) / c).abs();
            worst = worst.max(err);
            // Closed form loses ~ r/R + (s/R)^2 digits-factors here, the series none.
            assert!(err < 1e-12, "h {h} m {m}: series {a} closed {c}");
        }
    }
    println!("series vs closed form: worst relative difference {worst:.1e}");
}

#[test]
fn ball_density_limits() {
    let b = ball(1.0);
    // t = 0 and kappa = 0: the initial indicator.
    assert_eq!(b.density(0.5, 0.0), 1.0);
    assert_eq!(b.density(1.0, 0.0), 1.0);
    assert_eq!(b.density(1.0 + 1e-15, 0.0), 0.0);
    assert_eq!(ball(0.0).density(0.3, 10.0), 1.0);
    // r -> 0 is smooth (no 0/0): density(1e-300) equals density(0) to round-off.
    for kt in KAPPA_T {
        let d0 = b.density(0.0, kt);
        assert!(d0.is_finite() && d0 > 0.0);
        assert!((b.density(1e-300, kt) / d0 - 1.0).abs() < 1e-15);
        assert!((b.density(1e-6, kt) / d0 - 1.0).abs() < 1e-10);
    }
    // Point-source limit far away: rho -> M G(r, t) when R << s.
    let kt: f64 = 1e4;
    let s = (4.0 * kt).sqrt();
    let g = b.total_mass() * (PI * s * s).powf(-1.5) * (-(3.0 * s).powi(2) / (s * s)).exp();
    assert!((b.density(3.0 * s, kt) / g - 1.0).abs() < 1e-3);
    assert!(b.density(1.0, -1.0).is_nan());
}

#[test]
fn ball_mass_and_second_moment_are_exact() {
    let b = ball(1.0);
    let m = b.total_mass();
    for kt in [0.001f64, 0.05, 0.2, 1.0, 5.0, 100.0] {
        let s = (4.0 * kt).sqrt();
        let end = 1.0 + WINDOW * s;
        let breaks = [0.0, 0.5, 1.0, 1.0 + s, end];
        let integrate = |p: i32| -> f64 {
            breaks
                .windows(2)
                .map(|w| {
                    adaptive(
                        &|r: f64| 4.0 * PI * r.powi(p) * b.density(r, kt),
                        w[0],
                        w[1],
                        1e-14,
                    )
                })
                .sum()
        };
        let mass = integrate(2);
        // Mass conserved: 1e-10 (issue); seen ~1e-14.
        assert!((mass / m - 1.0).abs() < 1e-10, "kappa t {kt}: mass {mass}");
        let i2 = integrate(4);
        assert!(
            (i2 / b.second_moment(kt) - 1.0).abs() < 1e-10,
            "kappa t {kt}: I2 {i2} vs {}",
            b.second_moment(kt)
        );
        // Enclosed mass: closed form against the quadrature of the density.
        for r in [0.1, 0.5, 1.0, 1.3, 3.0] {
            let q: f64 = [0.0, 0.5 * r, r]
                .windows(2)
                .map(|w| {
                    adaptive(
                        &|x: f64| 4.0 * PI * x * x * b.density(x, kt),
                        w[0],
                        w[1],
                        1e-14,
                    )
                })
                .sum();
            let closed = b.enclosed_mass(r, kt);
            assert!(
                (closed - q).abs() < 1e-12 * m,
                "kappa t {kt} r {r}: {closed} vs {q}"
            );
        }
        assert_eq!(b.enclosed_mass(f64::INFINITY, kt), m);
        assert!((b.enclosed_mass(1e6, kt) / m - 1.0).abs() < 1e-15);
    }
    assert_eq!(b.enclosed_mass(0.5, 0.0), m * 0.125);
}

fn check_trajectories<const D: usize>(b: &DiffusingBall<D>) {
    let r0: Vec<f64> = (0..40)
        .map(|i| (i as f64 + 0.5) / 40.0 * b.radius)
        .collect();
    // t = 0: the initial positions, exactly.
    assert_eq!(b.lagrangian_radii(&r0, 0.0), r0);
    let x0 = Vector::<D>::from_fn(|i, _| 0.3 / (i + 1) as f64);
    assert_eq!(b.trajectory(x0, 0.0), x0);
    let m = b.total_mass();
    let mut previous_dev = f64::INFINITY;
    let mut worst: f64 = 0.0;
    for kt in [0.2f64, 0.05, 0.01, 1e-4, 1e-6] {
        let t = kt / b.kappa;
        let r = b.lagrangian_radii(&r0, t);
        // Monotone in r0.
        assert!(r.windows(2).all(|w| w[0] < w[1]), "kappa t {kt}: {r:?}");
        // Same enclosed mass as at t = 0: the root finder stops at 1e-14 s in radius; seen
        // 6e-15 of M in 2-D and 3-D, 1e-13 leaves room for the quadrature's 1e-13.
        for (a, b0) in r.iter().zip(&r0) {
            let want = m * (b0 / b.radius).powi(D as i32);
            let got = b.enclosed_mass(*a, t);
            worst = worst.max((got - want).abs() / m);
            assert!((got - want).abs() < 1e-13 * m, "r0 {b0}: M {got} vs {want}");
        }
        // r(t) -> r0 as t -> 0.
        let dev = r
            .iter()
            .zip(&r0)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            dev < previous_dev && dev < 3.0 * (4.0 * kt).sqrt(),
            "kappa t {kt}: {dev}"
        );
        previous_dev = dev;
    }
    println!("{D}-D trajectories: worst |M(r(t), t) - M(r0, 0)| / M = {worst:.1e}");
    // The single-point API agrees with the batch; trajectories keep their direction.
    let t = 0.2 / b.kappa;
    let single = b.lagrangian_radius(r0[10], t);
    assert!((single - b.lagrangian_radii(&r0, t)[10]).abs() < 1e-12);
    let x = b.trajectory(b.center + x0, t) - b.center;
    assert!((x.normalize() - x0.normalize()).norm() < 1e-15);
    assert!(b.lagrangian_radius(b.radius, t).is_infinite());
    // Just inside R: finite (or huge), never a hang.
    let edge = b.lagrangian_radius(b.radius * (1.0 - f64::EPSILON), t);
    assert!(edge > b.radius, "{edge}");
}

#[test]
fn ball_trajectories() {
    check_trajectories(&ball(1.0));
    check_trajectories(
        &DiffusingBall::new(Vector::<3>::new(1.0, 2.0, 3.0), 2.0, 3.0, 1e-3).expect("valid"),
    );
}

#[test]
fn disc_density_matches_numerical_convolution() {
    let d = disc(1.0);
    let mut worst: f64 = 0.0;
    for kt in KAPPA_T {
        let s = (4.0 * kt).sqrt();
        for r in RADII {
            let want = convolve_disc(r, s);
            let got = d.density(r, kt);
            if want < 1e-280 {
                // Both underflow (kernel below exp(-650)).
                assert!(got < 1e-270, "kappa t {kt} r {r}: {got} vs {want}");
                continue;
            }
            let err = (got - want).abs() / want;
            worst = worst.max(err);
            assert!(err < 1e-9, "kappa t {kt} r {r}: {got} vs {want}");
        }
    }
    println!("2-D density vs convolution: worst relative error {worst:.1e}");
    assert_eq!(d.density(0.5, 0.0), 1.0);
    assert_eq!(d.density(1.5, 0.0), 0.0);
}

#[test]
fn disc_mass_and_second_moment_are_exact() {
    let d = disc(1.0);
    let m = d.total_mass();
    for kt in [0.001f64, 0.05, 0.2, 1.0, 5.0] {
        let s = (4.0 * kt).sqrt();
        let end = 1.0 + WINDOW * s;
        let breaks = [0.0, 0.5, 1.0, 1.0 + s, end];
        let integrate = |p: i32| -> f64 {
            breaks
                .windows(2)
                .map(|w| {
                    adaptive(
                        &|r: f64| 2.0 * PI * r.powi(p) * d.density(r, kt),
                        w[0],
                        w[1],
                        1e-13,
                    )
                })
                .sum()
        };
        let mass = integrate(1);
        assert!((mass / m - 1.0).abs() < 1e-10, "kappa t {kt}: mass {mass}");
        let i2 = integrate(3);
        assert!(
            (i2 / d.second_moment(kt) - 1.0).abs() < 1e-10,
            "kappa t {kt}: I2 {i2}"
        );
        assert!((d.enclosed_mass(end, kt) / m - 1.0).abs() < 1e-12);
    }
}

#[test]
fn disc_trajectories() {
    check_trajectories(&disc(1.0));
}

#[test]
fn bad_parameters_are_refused() {
    let z = Vector::<3>::zeros();
    assert_eq!(
        DiffusingBall::new(z, 0.0, 1.0, 1.0).unwrap_err(),
        ExactError::InvalidRadius { radius: 0.0 }
    );
    assert!(DiffusingBall::new(z, 1.0, -1.0, 1.0).is_err());
    assert!(DiffusingBall::new(z, 1.0, 1.0, f64::NAN).is_err());
    assert!(DiffusingBall::new(Vector::<4>::zeros(), 1.0, 1.0, 1.0).is_err());
    let e = DiffusingBall::new(z, 1.0, 1.0, -2.0).unwrap_err();
    assert!(e.to_string().contains("-2"));
}

/// Cost of the exact trajectories of a fine paper mesh's MPs:
/// `cargo test --release --lib solver::exact::tests::time_trajectories -- --ignored --nocapture`.
#[test]
#[ignore]
fn time_trajectories() {
    use crate::mesh::{BallMesh, PaperSize, ball as mesh_ball};
    let d3 = mesh_ball::<3>(
        Vector::<3>::zeros(),
        1.0,
        &BallMesh::Paper(PaperSize::Fine),
        0,
    )
    .expect("mesh");
    let d2 = mesh_ball::<2>(
        Vector::<2>::zeros(),
        1.0,
        &BallMesh::Paper(PaperSize::Fine),
        0,
    )
    .expect("mesh");
    let r3: Vec<f64> = d3.points.iter().map(|x| x.norm()).collect();
    let r2: Vec<f64> = d2.points.iter().map(|x| x.norm()).collect();
    for kt in [0.001, 0.05, 0.2, 2.0] {
        let t0 = std::time::Instant::now();
        let a = ball(1.0).lagrangian_radii(&r3, kt);
        let e3 = t0.elapsed().as_secs_f64();
        let t0 = std::time::Instant::now();
        let b = disc(1.0).lagrangian_radii(&r2, kt);
        let e2 = t0.elapsed().as_secs_f64();
        let t0 = std::time::Instant::now();
        let rho: f64 = r3.iter().map(|&r| ball(1.0).density(r, kt)).sum();
        let ed = t0.elapsed().as_secs_f64();
        println!(
            "kappa t {kt}: 3-D {} MPs {e3:.3} s (max r {:.3}), 2-D {} MPs {e2:.3} s (max r {:.3}), 3-D density {ed:.4} s ({rho:.3})",
            r3.len(),
            a.iter().cloned().fold(0.0, f64::max),
            r2.len(),
            b.iter().cloned().fold(0.0, f64::max)
        );
    }
}

#[test]
fn gauss_legendre_is_exact_to_degree_2n_minus_1() {
    let (x, w) = gauss_legendre::<LEGENDRE_N>();
    for p in 0..(2 * LEGENDRE_N as i32) {
        let got: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(p)).sum();
        let want = if p % 2 == 0 {
            2.0 / (p + 1) as f64
        } else {
            0.0
        };
        assert!((got - want).abs() < 1e-14, "degree {p}: {got} vs {want}");
    }
}

#[test]
fn error_norms_of_exact_and_perturbed_particles() {
    use crate::mesh::{BallMesh, PaperSize, ball as mesh_ball};
    let c = Vector::<3>::new(0.5, 0.0, -1.0);
    let b = DiffusingBall::new(c, 1.0, 2.0, 1.0).expect("valid");
    let d = mesh_ball::<3>(c, 1.0, &BallMesh::Paper(PaperSize::Coarse), 0).expect("mesh");
    let masses: Vec<f64> = d.volumes.iter().map(|v| 2.0 * v).collect();
    // The mesh carries the ball's mass (volume scaling, mesh module) to round-off.
    let total: f64 = masses.iter().sum();
    assert!((total / b.total_mass() - 1.0).abs() < 1e-12);
    // t = 0: density exact inside the ball, positions exact.
    let e = b.density_errors(&d.points, &masses, &d.volumes, 0.0);
    assert_eq!((e.rms, e.max), (0.0, 0.0));
    // MPs put on their exact trajectories have zero position error; shifting every MP by
    // 0.1 of the diffusion length gives exactly 0.1.
    let t = 0.2;
    let moved: Vec<Vector<3>> = d.points.iter().map(|x| b.trajectory(*x, t)).collect();
    let e = b.position_errors(&d.points, &moved, &masses, t);
    assert!(e.max < 1e-12, "{e:?}");
    let shift = Vector::<3>::new(0.0, 0.1 * (6.0 * t).sqrt(), 0.0);
    let shifted: Vec<Vector<3>> = moved.iter().map(|x| x + shift).collect();
    let e = b.position_errors(&d.points, &shifted, &masses, t);
    assert!(
        (e.rms - 0.1).abs() < 1e-12 && (e.max - 0.1).abs() < 1e-12,
        "{e:?}"
    );
    // Densities equal to the exact value at each MP have zero error; 1 % too dense everywhere
    // gives 0.01 rho(x_p)/rho(0) per MP.
    let exact_v: Vec<f64> = moved
        .iter()
        .zip(&masses)
        .map(|(x, m)| m / b.density_at(*x, t))
        .collect();
    let e = b.density_errors(&moved, &masses, &exact_v, t);
    assert!(e.max < 1e-12, "{e:?}");
    let dense_v: Vec<f64> = exact_v.iter().map(|v| v / 1.01).collect();
    let e = b.density_errors(&moved, &masses, &dense_v, t);
    assert!(e.max <= 0.01 + 1e-12 && e.max > 0.009, "{e:?}");
}
