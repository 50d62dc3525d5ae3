//! Each AVX2 kernel against its scalar twin, bit for bit (in 3-D and 2-D).

use super::*;
use crate::solver::types::uniform_sequence;

/// Random slot data for the AVX2 tests: `k` shape-function values in [0, 1) and gradients
/// in [-30, 30)^D.
fn random_slots<const D: usize>(
    rnd: &mut impl FnMut() -> f64,
    k: usize,
) -> (Vec<f64>, Vec<Vector<D>>) {
    let n = (0..k).map(|_| rnd().abs()).collect();
    let grad = (0..k)
        .map(|_| Vector::<D>::from_fn(|_, _| rnd() * 30.0))
        .collect();
    (n, grad)
}

/// Whether two runs of numbers are equal bit for bit.
fn same_bits<'a>(
    a: impl IntoIterator<Item = &'a f64>,
    b: impl IntoIterator<Item = &'a f64>,
) -> bool {
    a.into_iter()
        .zip(b)
        .all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Runs an AVX2 test's check in 3-D and in 2-D with the AVX2 token, where the CPU has AVX2;
/// nothing elsewhere.
#[cfg(target_arch = "x86_64")]
fn on_avx2_in_3d_and_2d(check_3d: fn(Avx2), check_2d: fn(Avx2)) {
    if let Some(avx2) = Isa::detect().avx2() {
        check_3d(avx2);
        check_2d(avx2);
    }
}

/// The AVX2 sums of the update pass give the scalar loop's bits (`gathered_gradient_scalar`),
/// in 3-D and 2-D.
#[test]
#[cfg(target_arch = "x86_64")]
fn the_avx2_update_sums_are_the_scalar_ones() {
    fn check<const D: usize>(avx2: Avx2) {
        let mut rnd = uniform_sequence(11);
        let dx: Vec<Vector<D>> = (0..50)
            .map(|_| Vector::<D>::from_fn(|_, _| rnd() * 1e-3))
            .collect();
        let dx4: Vec<[f64; 4]> = dx
            .iter()
            .map(|d| std::array::from_fn(|c| if c < D { d[c] } else { 0.0 }))
            .collect();
        for k in [0usize, 1, 7, 77] {
            let nodes: Vec<u32> = (0..k).map(|i| ((i * 37) % 50) as u32).collect();
            let (n, grad) = random_slots::<D>(&mut rnd, k);
            let (disp, g) = gathered_gradient_scalar(&nodes, &n, &grad, None, &dx);
            let (sd, sg) = avx2::gathered_gradient(avx2, &nodes, &n, &grad, &dx4);
            assert!(same_bits(sd.iter(), disp.iter()));
            assert!(same_bits(sg.iter(), g.iter()));
        }
    }
    on_avx2_in_3d_and_2d(check::<3>, check::<2>);
}

/// The AVX2 flux sums give the scalar loop's bits, in 3-D and 2-D, over MPs that share
/// nodes (the same entry added to again).
#[test]
#[cfg(target_arch = "x86_64")]
fn the_avx2_flux_sums_are_the_scalar_ones() {
    fn check<const D: usize>(avx2: Avx2) {
        let mut rnd = uniform_sequence(5);
        let mut a = vec![
            NodeSums {
                mf: [0.0; 4],
                h: f64::INFINITY
            };
            40
        ];
        let mut b = a.clone();
        for p in 0..30 {
            let k = 1 + p % 9;
            let nbrs: Vec<u32> = (0..k).map(|i| ((p * 7 + i * 13) % 40) as u32).collect();
            let (n, grad) = random_slots::<D>(&mut rnd, k);
            let (m, h) = (0.5 + rnd().abs(), 0.01 + rnd().abs());
            avx2::accumulate(avx2, &mut a, &nbrs, &n, &grad, m, m * 0.0075, h);
            accumulate_scalar(&mut b, &nbrs, &n, &grad, m, m * 0.0075, h);
        }
        for (x, y) in a.iter().zip(&b) {
            assert!(same_bits(&x.mf, &y.mf));
            assert_eq!(x.h.to_bits(), y.h.to_bits());
        }
    }
    on_avx2_in_3d_and_2d(check::<3>, check::<2>);
}
