//! Accuracy against the exact solution of a diffusing uniform ball: MP densities
//! against the closed form at each MP's position, MP positions against the exact Lagrangian
//! (mass-quantile) trajectories. Measures as in src/solver/metrics.rs.
//!
//! Thresholds are the values measured with `cargo run --release --example accuracy_table`
//! (docs/accuracy.md) plus 10 %: they catch a regression of the scheme or of the meshes, not
//! round-off. The prototype's numbers on its meshes (same scheme, about the same counts), the
//! target of the mesh retune: coarse 0.066 / 0.044, medium 0.052 / 0.050, fine 0.041 / 0.072 at
//! kappa t = 0.2 (density rms / position); test `paper_meshes_match_the_reference`.

use otm_sim::mesh::{self, BallMesh, PaperSize};
use otm_sim::solver::exact::DiffusingBall;
use otm_sim::solver::metrics::{BallErrors, ball_errors};
use otm_sim::solver::{advection::Advection, container::Container, *};

fn errors_at(kind: BallMesh, settings: Settings, times: &[f64]) -> Vec<BallErrors> {
    let disc = mesh::ball::<3>(Vector::<3>::zeros(), 1.0, &kind, 1).unwrap();
    let initial = disc.points.clone();
    let mut s = Solver::new(Setup {
        discretisation: disc,
        density: 1.0,
        kappa: 1.0,
        container: Container::Ball {
            center: Vector::<3>::zeros(),
            radius: 7.0,
        },
        advection: Advection::None,
        settings,
    })
    .unwrap();
    let exact = DiffusingBall::<3>::new(Vector::<3>::zeros(), 1.0, 1.0, 1.0).unwrap();
    times
        .iter()
        .map(|&t| {
            s.advance(t - s.time()).unwrap();
            ball_errors(&exact, t, &initial, s.points(), s.masses(), s.volumes())
        })
        .collect()
}

fn lumped() -> Settings {
    Settings::default()
}

fn floor() -> Settings {
    Settings {
        scheme: Scheme::LumpedFloor { floor: 0.1 },
        ..Settings::default()
    }
}

/// (mesh, settings name, [(t, density rms bound, position bound)])
fn check(kind: BallMesh, name: &str, settings: Settings, bounds: &[(f64, f64, f64)]) {
    let times: Vec<f64> = bounds.iter().map(|b| b.0).collect();
    let errs = errors_at(kind, settings, &times);
    for (e, &(t, rms, pos)) in errs.iter().zip(bounds) {
        assert!(
            e.density_rms <= rms && e.position_rms <= pos,
            "{kind:?} {name} kappa t = {t}: density rms {:.4} (bound {rms}), position {:.4} \
             (bound {pos})",
            e.density_rms,
            e.position_rms
        );
        assert!(e.density_rms.is_finite() && e.position_rms.is_finite());
    }
}

#[test]
fn paper_meshes_lumped() {
    // Measured (seed 1): coarse 0.083 / 0.069 and 0.053 / 0.044, medium 0.063 / 0.052 and
    // 0.040 / 0.043 (kappa t = 0.05 and 0.2). Before the meshes' retune the bounds
    // were 0.130 / 0.080, 0.105 / 0.062 (coarse) and 0.102 / 0.072, 0.075 / 0.066 (medium).
    for (size, bounds) in [
        (
            PaperSize::Coarse,
            [(0.05, 0.092, 0.076), (0.2, 0.059, 0.049)],
        ),
        (
            PaperSize::Medium,
            [(0.05, 0.070, 0.058), (0.2, 0.044, 0.048)],
        ),
    ] {
        check(BallMesh::Paper(size), "lumped", lumped(), &bounds);
    }
}

/// The paper scheme on our paper-size meshes is at least as accurate as the numpy
/// reference on its own meshes (same scheme, Table I-like counts; docs/numerics.md#meshes),
/// within 5 %: density rms 0.066 / 0.052 / 0.041, position 0.044 / 0.050 / 0.072 at
/// kappa t = 0.2 (coarse / medium / fine). Measured: 0.053 / 0.040 / 0.037 and
/// 0.044 / 0.043 / 0.058.
#[test]
fn paper_meshes_match_the_reference() {
    for (size, rho, pos) in [
        (PaperSize::Coarse, 0.066, 0.044),
        (PaperSize::Medium, 0.052, 0.050),
        (PaperSize::Fine, 0.041, 0.072),
    ] {
        check(
            BallMesh::Paper(size),
            "lumped",
            lumped(),
            &[(0.2, 1.05 * rho, 1.05 * pos)],
        );
    }
}

#[test]
fn paper_meshes_mass_floor() {
    // Coarse measured (seed 1): 0.083 / 0.069 and 0.053 / 0.045; before the meshes' retune
    // the bounds were 0.130 / 0.080 and 0.105 / 0.062.
    // The floor's gain is at the front: positions and occupied volume (see docs/accuracy.md).
    // Medium measured (seed 1): 0.063 / 0.053 and 0.040 / 0.038; before the meshes' retune
    // the bounds were 0.102 / 0.072 and 0.076 / 0.060.
    for (size, bounds) in [
        (
            PaperSize::Coarse,
            [(0.05, 0.092, 0.077), (0.2, 0.059, 0.050)],
        ),
        (
            PaperSize::Medium,
            [(0.05, 0.069, 0.058), (0.2, 0.044, 0.042)],
        ),
    ] {
        check(BallMesh::Paper(size), "floor", floor(), &bounds);
    }
}

/// On uniform-spacing meshes the error falls with the spacing (docs/numerics.md#meshes: meshes with the
/// paper's dense surface do not converge at the front).
#[test]
fn error_falls_with_spacing_on_uniform_meshes() {
    for (name, settings) in [("lumped", lumped()), ("floor", floor())] {
        let coarse = errors_at(
            BallMesh::Uniform { spacing: 0.25 },
            settings.clone(),
            &[0.05, 0.2],
        );
        let fine = errors_at(BallMesh::Uniform { spacing: 0.18 }, settings, &[0.05, 0.2]);
        for (i, t) in [0.05, 0.2].iter().enumerate() {
            let (c, f) = (coarse[i], fine[i]);
            // Measured ratios 0.73 / 0.80 (density) and 0.80 / 0.87 (position).
            assert!(
                f.density_rms < 0.9 * c.density_rms,
                "{name} t = {t}: density {:.4} -> {:.4}",
                c.density_rms,
                f.density_rms
            );
            assert!(
                f.position_rms < 0.95 * c.position_rms,
                "{name} t = {t}: position {:.4} -> {:.4}",
                c.position_rms,
                f.position_rms
            );
            assert!(
                f.density_rms <= 0.072 && f.position_rms <= 0.051,
                "{name} t = {t}: {f:?}"
            );
        }
    }
}

/// The mass floor keeps the front MPs from over-expanding: the occupied volume of the fine
/// paper mesh at kappa t = 0.2 is 2.0x the exact one with the plain scheme, 1.45x with the floor.
#[test]
fn mass_floor_tames_the_front() {
    let plain = errors_at(BallMesh::Paper(PaperSize::Fine), lumped(), &[0.2])[0];
    let fl = errors_at(BallMesh::Paper(PaperSize::Fine), floor(), &[0.2])[0];
    assert!(plain.volume_ratio > 1.8, "{plain:?}");
    assert!(fl.volume_ratio < 1.6, "{fl:?}");
    assert!(
        fl.position_rms < 0.9 * plain.position_rms,
        "{plain:?} vs {fl:?}"
    );
}
