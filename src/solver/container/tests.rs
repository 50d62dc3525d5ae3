//! Tests of `solver/container.rs`.

use super::*;
use proptest::prelude::*;

fn ring() -> Container<3> {
    // The paper's channel (Sec. 3.2): radii 0.25 to 0.5, height 0.25.
    Container::SquareRing {
        inner_radius: 0.25,
        outer_radius: 0.5,
        z_min: -0.125,
        z_max: 0.125,
    }
}
fn bucket() -> Container<3> {
    Container::Cylinder {
        radius: 0.5,
        z_min: -0.125,
        z_max: 0.125,
    }
}
fn sphere() -> Container<3> {
    Container::Ball {
        center: Vector::<3>::new(0.1, -0.2, 0.3),
        radius: 7.0,
    }
}
fn box3() -> Container<3> {
    Container::Box {
        min: Vector::<3>::new(-1.0, 0.0, 2.0),
        max: Vector::<3>::new(1.0, 0.5, 3.0),
    }
}
fn disc() -> Container<2> {
    Container::Ball {
        center: Vector::<2>::new(0.3, 0.1),
        radius: 0.5,
    }
}
fn annulus() -> Container<2> {
    Container::Annulus {
        center: Vector::<2>::new(0.3, -0.2),
        inner_radius: 0.25,
        outer_radius: 0.5,
    }
}
fn box2() -> Container<2> {
    Container::Box {
        min: Vector::<2>::new(0.0, 0.0),
        max: Vector::<2>::new(1.0, 2.0),
    }
}

/// Everything `project` promises, checked at one point `x`, against `samples` points of the
/// container (the closest-point oracle by brute force).
fn check_projection<const D: usize>(c: &Container<D>, x: Vector<D>, samples: &[Vector<D>]) {
    let p = c.project(&x);
    assert!(
        c.contains(&p),
        "{}: project({x:?}) = {p:?} is outside",
        c.kind()
    );
    if c.contains(&x) {
        // Bitwise identity inside.
        assert_eq!(p, x);
        return;
    }
    // Idempotent: the projected point is inside, hence returned unchanged.
    assert_eq!(c.project(&p), p);
    let dist = (x - p).norm();
    let scale = 1.0 + x.norm();
    // The projection realises the exact signed distance (to rounding: 1e-12 of the scale).
    let sd = c.signed_distance(&x);
    assert!(
        sd > 0.0,
        "{}: sd({x:?}) = {sd} for a point outside",
        c.kind()
    );
    assert!(
        (dist - sd).abs() <= 1e-12 * scale,
        "{}: |x - P x| = {dist}, sd = {sd}",
        c.kind()
    );
    // No sampled container point is nearer than the projection (rounding as above).
    for y in samples {
        assert!(
            (x - y).norm() >= dist - 1e-12 * scale,
            "{}: {y:?} nearer to {x:?} than {p:?}",
            c.kind()
        );
    }
    // The outward normal points from the wall to x.
    let n = c.outward_normal(&x);
    assert!((n.norm() - 1.0).abs() < 1e-14);
    if dist > 1e-9 * scale {
        let e = (x - p) / dist;
        assert!((n - e).norm() < 1e-8, "{}: normal {n:?} vs {e:?}", c.kind());
    }
}

/// Deterministic sample of points inside the container, by rejection from its bounding box.
fn inside_samples<const D: usize>(c: &Container<D>, n: usize) -> Vec<Vector<D>> {
    let (ctr, r) = (c.center(), c.bounding_radius());
    let mut state = 0x9E37_79B9_7F4A_7C15_u64;
    let mut next = || {
        // xorshift64*: reproducible, good enough for a sample.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let y = Vector::<D>::from_fn(|k, _| ctr[k] + r * (2.0 * next() - 1.0));
        if c.contains(&y) {
            out.push(y);
        }
    }
    out
}

/// `contains`'s shortcut from the squared distance answers as the `hypot` comparison does:
/// at distances a few ulps to `1e-11` relative from the radius on both sides, exactly on
/// it, far inside and outside, for radii from 1e-150 to 1e150 and points whose squares
/// underflow, overflow or are NaN.
#[test]
fn the_squared_shortcut_decides_as_the_exact_distance() {
    let mut next = crate::solver::types::uniform_sequence(7);
    let rel = [
        0.0, 1e-16, 2e-16, 5e-16, 1e-15, 1e-14, 1e-13, 5e-13, 1e-12, 2e-12, 1e-11, 0.5,
    ];
    let mut checked = 0;
    for r in [1e-150, 1e-20, 0.0375, 0.5, 1.0, 3.0, 1e20, 1e150] {
        for _ in 0..400 {
            let u = Vector::<3>::from_fn(|_, _| next());
            let u = u / norm(&u);
            for e in rel {
                for sign in [-1.0, 1.0] {
                    let v = u * (r * (1.0 + sign * e));
                    let side = Side {
                        s: v.norm_squared(),
                    };
                    assert_eq!(side.at_most(r, || norm(&v)), norm(&v) <= r, "{v:?} {r}");
                    assert_eq!(side.at_least(r, || norm(&v)), norm(&v) >= r, "{v:?} {r}");
                    let w = Vector::<2>::new(v[0], v[1]);
                    let side = Side {
                        s: radial_squared(&w),
                    };
                    let exact = radial(&w);
                    assert_eq!(side.at_most(r, || exact), exact <= r);
                    assert_eq!(side.at_least(r, || exact), exact >= r);
                    checked += 1;
                }
            }
        }
    }
    assert!(checked > 70_000);
    for v in [
        Vector::<3>::new(1e-170, 0.0, 0.0),
        Vector::<3>::new(1e170, 1e170, 0.0),
        Vector::<3>::new(f64::NAN, 0.0, 0.0),
        Vector::<3>::new(f64::INFINITY, 0.0, 0.0),
    ] {
        for r in [1e-160, 1e-150, 1.0, 1e150, 1e160] {
            let side = Side {
                s: v.norm_squared(),
            };
            assert_eq!(side.at_most(r, || norm(&v)), norm(&v) <= r, "{v:?} {r}");
            assert_eq!(side.at_least(r, || norm(&v)), norm(&v) >= r, "{v:?} {r}");
        }
    }
}

fn vec3(scale: f64) -> impl Strategy<Value = Vector<3>> {
    prop::array::uniform3(-scale..scale).prop_map(Vector::<3>::from)
}
fn vec2(scale: f64) -> impl Strategy<Value = Vector<2>> {
    prop::array::uniform2(-scale..scale).prop_map(Vector::<2>::from)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn projection_3d(x in vec3(2.0), far in vec3(1e6)) {
        for c in [ring(), bucket(), box3()] {
            let s = inside_samples(&c, 2000);
            check_projection(&c, x, &s);
            check_projection(&c, far, &s);
        }
        let c = sphere();
        let s = inside_samples(&c, 2000);
        check_projection(&c, x * 10.0, &s);
        check_projection(&c, far, &s);
    }

    #[test]
    fn projection_2d(x in vec2(2.0), far in vec2(1e6)) {
        for c in [disc(), annulus(), box2()] {
            let s = inside_samples(&c, 2000);
            check_projection(&c, x, &s);
            check_projection(&c, far, &s);
        }
    }

    /// On the axis and in the hole of the ring, beyond the planes.
    #[test]
    fn projection_on_axis(z in -1e3..1e3f64, eps in 0.0..1e-6f64) {
        for c in [ring(), bucket()] {
            let s = inside_samples(&c, 500);
            check_projection(&c, Vector::<3>::new(0.0, 0.0, z), &s);
            check_projection(&c, Vector::<3>::new(eps, -eps, z), &s);
            check_projection(&c, Vector::<3>::new(0.0, 0.0, z * 1e-4), &s);
        }
    }

    /// Signed distance: sign agrees with `contains`, and it is 1-Lipschitz.
    #[test]
    fn distance_signs(x in vec3(1.0), y in vec3(1.0)) {
        for c in [ring(), bucket(), box3(), sphere()] {
            let (dx, dy) = (c.signed_distance(&x), c.signed_distance(&y));
            prop_assert_eq!(dx <= 0.0, c.contains(&x), "{} at {:?}: {}", c.kind(), x, dx);
            prop_assert!((dx - dy).abs() <= (x - y).norm() * (1.0 + 1e-12) + 1e-15);
        }
    }
}

/// Points a few ulps from the walls, corners and edges: the nudge in `settle` must put every
/// projection inside.
#[test]
fn projection_at_walls_edges_and_corners() {
    let c = ring();
    let s = inside_samples(&c, 500);
    let ulp = |v: f64, k: f64| v + k * v.abs().max(1e-300) * f64::EPSILON;
    for &theta in &[0.0, 0.3, 1.0, 2.5, -2.0, std::f64::consts::FRAC_PI_4] {
        let (co, si) = (f64::cos(theta), f64::sin(theta));
        for &r in &[
            0.0,
            1e-300,
            0.1,
            ulp(0.25, -3.0),
            0.25,
            ulp(0.25, 3.0),
            ulp(0.5, -3.0),
            0.5,
            ulp(0.5, 3.0),
            0.7,
            1e8,
        ] {
            for &z in &[
                -1e8,
                -0.2,
                ulp(-0.125, 3.0),
                -0.125,
                ulp(-0.125, -3.0),
                0.0,
                0.125,
                ulp(0.125, 3.0),
                3.0,
            ] {
                let x = Vector::<3>::new(r * co, r * si, z);
                check_projection(&c, x, &s);
                check_projection(&bucket(), x, &s);
            }
        }
    }
    // A ball far from the origin with a small radius: rounding of c + d s is large relative
    // to the radius.
    let b = Container::Ball {
        center: Vector::<3>::new(1e6, -3e5, 7e5),
        radius: 1e-3,
    };
    for k in 0..50 {
        let a = k as f64;
        let x = Vector::<3>::new(
            1e6 + (a * 0.7).cos(),
            -3e5 + (a * 1.3).sin(),
            7e5 + a.cos() * 1e-3,
        );
        let p = b.project(&x);
        assert!(b.contains(&p));
    }
    let an = annulus();
    let s = inside_samples(&an, 500);
    check_projection(&an, Vector::<2>::new(0.3, -0.2), &s);
    check_projection(&an, Vector::<2>::new(0.3 + 1e-9, -0.2), &s);
}

#[test]
fn normals_at_faces() {
    let c = ring();
    // Inside, nearer the inner wall: the outward normal points to the axis.
    let n = c.outward_normal(&Vector::<3>::new(0.0, 0.26, 0.0));
    assert!((n - Vector::<3>::new(0.0, -1.0, 0.0)).norm() < 1e-15);
    let n = c.outward_normal(&Vector::<3>::new(0.49, 0.0, 0.0));
    assert!((n - Vector::<3>::new(1.0, 0.0, 0.0)).norm() < 1e-15);
    let n = c.outward_normal(&Vector::<3>::new(0.0, 0.375, 0.12));
    assert!((n - Vector::<3>::new(0.0, 0.0, 1.0)).norm() < 1e-15);
    let n = bucket().outward_normal(&Vector::<3>::new(0.0, 0.0, -0.1));
    assert!((n - Vector::<3>::new(0.0, 0.0, -1.0)).norm() < 1e-15);
    // Distances at known points.
    assert!((c.signed_distance(&Vector::<3>::new(0.0, 0.0, 0.0)) - 0.25).abs() < 1e-15);
    assert!((c.signed_distance(&Vector::<3>::new(0.375, 0.0, 0.0)) + 0.125).abs() < 1e-15);
    assert!((bucket().signed_distance(&Vector::<3>::new(0.0, 0.0, 0.0)) + 0.125).abs() < 1e-15);
    assert!((sphere().signed_distance(&Vector::<3>::new(0.1, -0.2, 0.3)) + 7.0).abs() < 1e-15);
}

#[test]
fn validation_names_field_and_limit() {
    let msg = |e: ContainerError| e.to_string();
    let e = Container::<3>::Ball {
        center: Vector::zeros(),
        radius: -1.0,
    }
    .validate()
    .unwrap_err();
    assert_eq!(msg(e), "container ball: radius must be > 0 m, got -1 m");
    let e = Container::<3>::SquareRing {
        inner_radius: 0.5,
        outer_radius: 0.25,
        z_min: 0.0,
        z_max: 1.0,
    }
    .validate()
    .unwrap_err();
    assert_eq!(
        msg(e),
        "container square_ring: inner_radius = 0.5 m must be < outer_radius = 0.25 m"
    );
    let e = Container::<3>::Cylinder {
        radius: 1.0,
        z_min: 1.0,
        z_max: 1.0,
    }
    .validate()
    .unwrap_err();
    assert_eq!(
        msg(e),
        "container cylinder: z_min = 1 m must be < z_max = 1 m"
    );
    let e = Container::<2>::Cylinder {
        radius: 1.0,
        z_min: 0.0,
        z_max: 1.0,
    }
    .validate()
    .unwrap_err();
    assert_eq!(
        msg(e),
        "container cylinder exists only in 3-D, the scene is 2-D"
    );
    let e = Container::<3>::Annulus {
        center: Vector::zeros(),
        inner_radius: 1.0,
        outer_radius: 2.0,
    }
    .validate()
    .unwrap_err();
    assert_eq!(
        msg(e),
        "container annulus exists only in 2-D, the scene is 3-D"
    );
    let e = Container::<2>::Box {
        min: Vector::<2>::new(0.0, 1.0),
        max: Vector::<2>::new(1.0, f64::NAN),
    }
    .validate()
    .unwrap_err();
    assert_eq!(msg(e), "container box: max.y must be finite, got NaN");
    let e = Container::<2>::Box {
        min: Vector::<2>::new(0.0, 1.0),
        max: Vector::<2>::new(1.0, 0.5),
    }
    .validate()
    .unwrap_err();
    assert_eq!(msg(e), "container box: min.y = 1 m must be < max.y = 0.5 m");
    let e = Container::<2>::Ball {
        center: Vector::<2>::new(f64::INFINITY, 0.0),
        radius: 1.0,
    }
    .validate()
    .unwrap_err();
    assert_eq!(msg(e), "container ball: center must be finite, got inf");
    for c in [ring(), bucket(), sphere(), box3(), Container::Unbounded] {
        assert_eq!(c.validate(), Ok(()));
    }
    for c in [disc(), annulus(), box2()] {
        assert_eq!(c.validate(), Ok(()));
    }
}

#[test]
fn volumes_feature_sizes_and_radii() {
    use std::f64::consts::PI;
    // Exact formulas, checked against a Monte Carlo estimate (1e5 samples: 1-sigma ~0.3 %
    // of the bounding cube, so 2 % is > 5 sigma).
    fn mc<const D: usize>(c: &Container<D>) -> f64 {
        let n = 100_000;
        let (ctr, r) = (c.center(), c.bounding_radius());
        let mut state = 12345_u64;
        let mut hits = 0;
        for _ in 0..n {
            let y = Vector::<D>::from_fn(|k, _| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ctr[k] + r * (2.0 * ((state >> 11) as f64 / (1u64 << 53) as f64) - 1.0)
            });
            hits += usize::from(c.contains(&y));
        }
        hits as f64 / n as f64 * (2.0 * r).powi(D as i32)
    }
    assert!((ring().volume() - PI * (0.25 - 0.0625) * 0.25).abs() < 1e-15);
    assert!((sphere().volume() - 4.0 / 3.0 * PI * 343.0).abs() < 1e-12);
    assert!((disc().volume() - PI * 0.25).abs() < 1e-15);
    assert!((box3().volume() - 1.0).abs() < 1e-15);
    for (v, e) in [
        (ring().volume(), mc(&ring())),
        (bucket().volume(), mc(&bucket())),
        (sphere().volume(), mc(&sphere())),
    ] {
        assert!((v - e).abs() < 0.02 * v, "{v} vs {e}");
    }
    for (v, e) in [
        (annulus().volume(), mc(&annulus())),
        (box2().volume(), mc(&box2())),
    ] {
        assert!((v - e).abs() < 0.02 * v, "{v} vs {e}");
    }
    assert_eq!(ring().min_concave_radius(), Some(0.25));
    assert_eq!(annulus().min_concave_radius(), Some(0.25));
    assert_eq!(bucket().min_concave_radius(), None);
    assert_eq!(sphere().min_concave_radius(), None);
    assert_eq!(box3().min_concave_radius(), None);
    // The bounding radius bounds every point of the container.
    for y in inside_samples(&ring(), 1000) {
        assert!((y - ring().center()).norm() <= ring().bounding_radius());
    }
    assert_eq!(
        Container::<3>::Unbounded.project(&Vector::<3>::new(1e9, 0.0, 0.0)),
        Vector::<3>::new(1e9, 0.0, 0.0)
    );
}

#[test]
fn project_points_counts_and_matches_serial() {
    let c = ring();
    let mut xs: Vec<Vector<3>> = (0..1000)
        .map(|i| {
            let a = i as f64 * 0.1;
            Vector::<3>::new(
                0.6 * a.cos() * (i % 3) as f64 / 2.0,
                0.6 * a.sin(),
                0.2 * (a * 0.7).sin(),
            )
        })
        .collect();
    let serial: Vec<Vector<3>> = xs.iter().map(|x| c.project(x)).collect();
    let moved = xs.iter().filter(|x| !c.contains(x)).count() as u64;
    assert!(moved > 0);
    assert_eq!(c.project_points(&mut xs), moved);
    assert_eq!(xs, serial);
}
