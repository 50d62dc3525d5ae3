use super::*;

/// A jittered lattice of `n^D` points in `[0, 1]^D` (jitter 0.3 of the spacing, fixed seed) with
/// volumes that vary by a factor 2, so the weights are not uniform.
fn cloud<const D: usize>(n: usize, seed: u64) -> (Vec<[f64; D]>, Vec<f64>) {
    let mut rng = fastrand::Rng::with_seed(seed);
    let h = 1.0 / n as f64;
    let mut pts = Vec::new();
    let total = n.pow(D as u32);
    for c in 0..total {
        let mut x = [0.0; D];
        let mut r = c;
        for xi in x.iter_mut() {
            *xi = ((r % n) as f64 + 0.5 + 0.3 * (rng.f64() - 0.5)) * h;
            r /= n;
        }
        pts.push(x);
    }
    let vols = (0..total)
        .map(|_| h.powi(D as i32) * (0.7 + 0.7 * rng.f64()))
        .collect();
    (pts, vols)
}

fn masses_of<const D: usize>(
    pts: &[[f64; D]],
    vols: &[f64],
    f: impl Fn(&[f64; D]) -> f64,
) -> Vec<f64> {
    pts.iter().zip(vols).map(|(x, v)| f(x) * v).collect()
}

fn quadratic3(x: &[f64; 3]) -> f64 {
    2.0 + 0.5 * x[0] - 0.3 * x[1] + 0.2 * x[2] + 0.4 * x[0] * x[0] - 0.6 * x[0] * x[1]
        + 0.25 * x[1] * x[2]
        + 0.3 * x[2] * x[2]
        - 0.2 * x[1] * x[1]
        + 0.1 * x[0] * x[2]
}

fn quadratic2(x: &[f64; 2]) -> f64 {
    2.0 + 0.5 * x[0] - 0.3 * x[1] + 0.4 * x[0] * x[0] - 0.6 * x[0] * x[1] - 0.2 * x[1] * x[1]
}

/// Largest |estimate - exact| / exact over all MPs, and the fits used.
fn worst<const D: usize>(
    pts: &[[f64; D]],
    vols: &[f64],
    k: usize,
    f: impl Fn(&[f64; D]) -> f64 + Copy,
) -> (f64, Vec<Fit>) {
    let m = masses_of(pts, vols, f);
    let at: Vec<usize> = (0..pts.len()).collect();
    let out = smoothed_density_with_kind(pts, &m, vols, k, &at);
    let err = out
        .iter()
        .zip(pts)
        .map(|((v, _), x)| ((v - f(x)) / f(x)).abs())
        .fold(0.0, f64::max);
    (err, out.into_iter().map(|(_, k)| k).collect())
}

/// Round-off tolerance of the polynomial reproduction (relative). The Jacobi-scaled normal
/// matrices of these lattices have condition numbers below about 1e4; with 40 terms per sum the
/// error is a few 1e-13, so 1e-10 leaves room and still fails for any fit that is not exact
/// (a wrong basis term or weight gives 1e-3 and more).
const ROUND_OFF: f64 = 1e-10;

#[test]
fn reproduces_quadratic_and_linear_fields_in_3d() {
    let (pts, vols) = cloud::<3>(8, 1);
    let (e, kinds) = worst(&pts, &vols, DEFAULT_NEIGHBORS, quadratic3);
    assert!(e < ROUND_OFF, "quadratic field: max relative error {e:e}");
    assert!(kinds.iter().all(|&k| k == Fit::Quadratic));
    let (e, _) = worst(&pts, &vols, DEFAULT_NEIGHBORS, |x: &[f64; 3]| {
        1.0 + 2.0 * x[0] - x[1] + 0.5 * x[2]
    });
    assert!(e < ROUND_OFF, "linear field: max relative error {e:e}");
    // Not exact for a cubic: the test would see a fit that is not a quadratic one.
    let (e, _) = worst(&pts, &vols, DEFAULT_NEIGHBORS, |x: &[f64; 3]| {
        1.0 + x[0] * x[0] * x[0] * 3.0
    });
    assert!(e > 1e-6, "a cubic is not reproduced ({e:e})");
}

#[test]
fn reproduces_quadratic_and_linear_fields_in_2d() {
    let (pts, vols) = cloud::<2>(20, 2);
    let (e, kinds) = worst(&pts, &vols, DEFAULT_NEIGHBORS, quadratic2);
    assert!(e < ROUND_OFF, "quadratic field: max relative error {e:e}");
    assert!(kinds.iter().all(|&k| k == Fit::Quadratic));
    let (e, _) = worst(&pts, &vols, 12, |x: &[f64; 2]| 1.0 + 2.0 * x[0] - x[1]);
    assert!(
        e < ROUND_OFF,
        "linear field, K = 12: max relative error {e:e}"
    );
}

#[test]
fn constant_field_is_exact() {
    // Every m_q / v_q bitwise equal: the estimate is that value bitwise, in 3-D and 2-D.
    let (pts, vols) = cloud::<3>(6, 3);
    let out = smoothed_density_all(&pts, &vec![2.5; pts.len()], &vec![1.0; pts.len()], 40);
    assert!(
        out.iter().all(|&v| v == 2.5),
        "3-D constant field not exact"
    );
    let (pts2, _) = cloud::<2>(10, 4);
    let out2 = smoothed_density_all(&pts2, &vec![0.75; pts2.len()], &vec![1.0; pts2.len()], 8);
    assert!(
        out2.iter().all(|&v| v == 0.75),
        "2-D constant field not exact"
    );
    // Masses 3 v_q with varying v_q: m / v is 3 to the last bit, not bitwise constant, so the
    // solve runs and returns 3 to round-off.
    let m: Vec<f64> = vols.iter().map(|v| 3.0 * v).collect();
    let out = smoothed_density_all(&pts, &m, &vols, DEFAULT_NEIGHBORS);
    let e = out
        .iter()
        .map(|v| (v - 3.0).abs() / 3.0)
        .fold(0.0, f64::max);
    assert!(e < ROUND_OFF, "{e:e}");
}

#[test]
fn degenerate_neighbourhoods_fall_back_and_stay_finite() {
    let field = |x: &[f64; 3]| 1.0 + x[0] + 0.5 * x[1] * x[1];
    // Coplanar MPs in 3-D: neither the quadratic nor the linear basis is independent -> raw.
    let plane: Vec<[f64; 3]> = (0..100)
        .map(|i| [(i % 10) as f64 * 0.1, (i / 10) as f64 * 0.1, 0.0])
        .collect();
    let vols = vec![1e-3; plane.len()];
    let m = masses_of(&plane, &vols, field);
    let at: Vec<usize> = (0..plane.len()).collect();
    let out = smoothed_density_with_kind(&plane, &m, &vols, DEFAULT_NEIGHBORS, &at);
    for (p, (v, kind)) in out.iter().enumerate() {
        assert_eq!(*kind, Fit::Raw, "coplanar MP {p}");
        assert_eq!(*v, m[p] / vols[p]);
    }
    // MPs on a sphere: x.x = 1 makes the quadratic basis dependent, the linear one is fine.
    let mut rng = fastrand::Rng::with_seed(5);
    let sphere: Vec<[f64; 3]> = (0..300)
        .map(|_| {
            loop {
                let x = [
                    rng.f64() * 2.0 - 1.0,
                    rng.f64() * 2.0 - 1.0,
                    rng.f64() * 2.0 - 1.0,
                ];
                let r = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
                if r > 0.1 && r <= 1.0 {
                    break [x[0] / r, x[1] / r, x[2] / r];
                }
            }
        })
        .collect();
    let vols = vec![1e-2; sphere.len()];
    let lin = |x: &[f64; 3]| 2.0 + x[0] - x[2];
    let (e, kinds) = worst(&sphere, &vols, DEFAULT_NEIGHBORS, lin);
    assert!(kinds.iter().all(|&k| k == Fit::Linear), "sphere: {kinds:?}");
    assert!(e < ROUND_OFF, "sphere, linear field: {e:e}");
    // Too few MPs for a quadratic (10 < 20) but enough for a linear fit (>= 8).
    let (few, vols) = cloud::<3>(2, 6);
    let few: Vec<[f64; 3]> = few
        .into_iter()
        .chain([[0.3, 0.7, 0.1], [0.9, 0.2, 0.4]])
        .collect();
    let vols: Vec<f64> = vols.into_iter().chain([0.1, 0.1]).collect();
    let (e, kinds) = worst(&few, &vols, DEFAULT_NEIGHBORS, lin);
    assert!(kinds.iter().all(|&k| k == Fit::Linear), "10 MPs: {kinds:?}");
    assert!(e < ROUND_OFF, "10 MPs, linear field: {e:e}");
    // Three MPs: raw.
    let three = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.5]];
    let out = smoothed_density_with_kind(&three, &[1.0, 2.0, 3.0], &[1.0; 3], 40, &[0, 1, 2]);
    assert_eq!(out, vec![(1.0, Fit::Raw), (2.0, Fit::Raw), (3.0, Fit::Raw)]);
    // Coincident MPs, a zero volume, a non-finite coordinate: finite everywhere.
    let same = vec![[0.5, 0.5, 0.5]; 50];
    let masses: Vec<f64> = (0..50).map(|i| 1.0 + i as f64).collect();
    let mut vols = vec![1.0; 50];
    vols[3] = 0.0;
    let out = smoothed_density_all(&same, &masses, &vols, 40);
    assert!(out.iter().all(|v| v.is_finite()), "{out:?}");
    assert_eq!(out[7], 8.0);
    assert_eq!(out[3], 0.0, "m / 0 gives 0, not inf");
    let mut bad = plane.clone();
    bad[4][2] = f64::NAN;
    let m = vec![1.0; bad.len()];
    let out = smoothed_density_all(&bad, &m, &vec![0.5; bad.len()], 40);
    assert!(out.iter().all(|&v| v == 2.0));
    assert!(smoothed_density_all::<3>(&[], &[], &[], 40).is_empty());
}

#[test]
fn negative_fit_is_clipped_and_subset_matches() {
    // A steep step: density 1 in x < 0.5, 0 beyond. A quadratic overshoots below 0 near it.
    let (pts, vols) = cloud::<2>(24, 7);
    let m = masses_of(&pts, &vols, |x| if x[0] < 0.5 { 1.0 } else { 1e-6 });
    let all = smoothed_density_all(&pts, &m, &vols, DEFAULT_NEIGHBORS);
    assert!(all.iter().all(|&v| v >= 0.0 && v.is_finite()));
    assert!(all.contains(&0.0), "some fit overshoots and is clipped");
    // Evaluating at a subset gives the full evaluation's values there, bitwise.
    let at: Vec<usize> = (0..pts.len()).step_by(7).collect();
    let sub = smoothed_density(&pts, &m, &vols, DEFAULT_NEIGHBORS, &at);
    for (i, &p) in at.iter().enumerate() {
        assert_eq!(sub[i].to_bits(), all[p].to_bits());
    }
}

#[test]
fn independent_of_thread_count() {
    let (pts, vols) = cloud::<3>(12, 8);
    let m = masses_of(&pts, &vols, |x| (3.0 * x[0]).sin() + 2.0 + x[1] * x[2]);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| smoothed_density_all(&pts, &m, &vols, DEFAULT_NEIGHBORS))
    };
    let one = run(1);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&one), bits(&run(2)));
    assert_eq!(bits(&one), bits(&run(5)));
}
