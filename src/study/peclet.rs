//! The high-Peclet study: a disc rotating about an axis outside it while it
//! diffuses, where a Lagrangian method with exact rigid advection should beat grid methods.
//!
//! # Problem
//! A disc of radius `R` = 1 m and density 1 kg/m^2, centred at `(L, 0)` with `L` = 2 m, in
//! rigid rotation about the origin (the axis, outside the disc) at `omega` = 2 pi rad/s, and
//! diffusing with `kappa`, for one revolution (`T` = 1 s). `Pe = omega R L / kappa` (10 to
//! 1e5), so `kappa = 4 pi / Pe` m^2/s and `kappa T` runs from 1.26 down to 1.3e-4 m^2. Exact
//! solution: the diffusing disc ([`DiffusingBall<2>`]) about the rotated centre (diffusion
//! commutes with a rigid rotation); after one revolution the centre is back at `(L, 0)`.
//! Every method sees free space: the walls (OTM's container, FiPy's box) are at
//! `W = L + R + 5 sqrt(2 kappa T)` or beyond, where the exact density is below 4e-6 of the
//! peak.
//!
//! # Methods
//! * `otm`: our solver with [`Advection::Rigid`] (closed-form rotation, no advective step
//!   limit), 2-D paper-size and uniform meshes, the named presets on the medium mesh.
//! * `fipy_upwind` / `fipy_vanleer`: FiPy finite volumes on the Cartesian grid `[-W, W]^2`
//!   (tools/study/fipy_baseline.py `peclet`): implicit upwind convection, or FiPy's explicit van Leer
//!   TVD convection, with implicit diffusion, `N^2` cells, `dt = CFL h / (omega W)`.
//! * `random_walk` / `random_walk_oracle`: random-walk particle tracking, exact rotation plus
//!   Gaussian steps `sqrt(2 kappa dt)` (100 steps per revolution; the walk is exact in
//!   distribution for any step), KDE densities with Silverman's bandwidth, or the best of a few
//!   multiples of it in hindsight (the oracle needs the exact solution: an optimistic bound).
//!
//! # Measures
//! * `l2`: relative L2 error `||rho_h - rho|| / ||rho||` over the plane, by the midpoint rule on
//!   the same `PROBES^2` probe grid covering `[-W, W]^2` (the whole orbit) for every method. Each
//!   method's density field: FV, bilinear interpolation of the cell values; random walk, the KDE
//!   at the probe; OTM, the MP densities `m_p / v_p` interpolated linearly over the Delaunay
//!   triangulation of the MPs, the nearest MP's between the MPs' hull and the boundary polygon
//!   of the initial mesh through the moved nodes (the region the material occupies), and 0
//!   outside that polygon.
//! * `own_rms`: the sphere study's measure, the mass-weighted RMS of `|rho_i - rho(x_i)|` at the
//!   method's own points (MPs, particles) over the exact peak (NaN for FV).
//! * `com`: distance of the centre of mass from the exact one (the rotated centre), over `R`.
//! * `wall_s`: the stepping only, one thread (the study's convention); for the random walk also
//!   the KDE at the particles (its density output, what OTM's `m_p / v_p` is for free). The
//!   probe evaluation is measurement and not timed for any method.
//! * `work`: MP-steps, cell-steps or particle-steps (independent of the machine's load and of
//!   FiPy's per-step interpreter overhead).

use std::time::Instant;

use anyhow::{Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::random_walk;
use crate::mesh::{self, BallMesh, PaperSize};
use crate::solver::advection::Advection;
use crate::solver::container::Container;
use crate::solver::exact::DiffusingBall;
use crate::solver::{Settings, Setup, Solver, Vector};

/// Disc radius R \[m\].
pub const RADIUS: f64 = 1.0;
/// Distance L of the disc's centre from the rotation axis \[m\].
pub const ARM: f64 = 2.0;
/// Angular speed omega \[rad/s\].
pub const OMEGA: f64 = 2.0 * std::f64::consts::PI;
/// End time T \[s\]: one revolution.
pub const END_TIME: f64 = 1.0;
/// Peclet numbers of the full sweep.
pub const PECLETS: [f64; 5] = [10.0, 1e2, 1e3, 1e4, 1e5];
/// Peclet numbers of `--quick`.
pub const QUICK_PECLETS: [f64; 1] = [1e4];
/// Probes per axis of the error grid.
pub const PROBES: usize = 400;
/// Random-walk steps per revolution.
pub const WALK_STEPS: usize = 100;
/// Mesh seed.
const SEED: u64 = 1;

/// The diffusivity of a Peclet number [m^2/s]: `omega R L / Pe`.
pub fn kappa_of(pe: f64) -> f64 {
    OMEGA * RADIUS * ARM / pe
}

/// Half-width W \[m\] of the square that holds the whole orbit: `L + R + 5 sqrt(2 kappa T)`.
pub fn half_width(kappa: f64) -> f64 {
    ARM + RADIUS + 5.0 * (2.0 * kappa * END_TIME).sqrt()
}

/// The disc's centre at time `t` \[m\].
pub fn center_at(t: f64) -> Vector<2> {
    let (s, c) = (OMEGA * t).sin_cos();
    Vector::<2>::new(c * ARM, s * ARM)
}

/// The exact solution at `T`: the diffusing disc about the rotated centre.
pub fn exact(kappa: f64) -> Result<DiffusingBall<2>> {
    Ok(DiffusingBall::<2>::new(
        center_at(END_TIME),
        RADIUS,
        1.0,
        kappa,
    )?)
}

/// The probe grid: `PROBES^2` cell midpoints of `[-W, W]^2`, x fastest.
#[derive(Clone, Debug)]
pub struct Probes {
    /// Half-width W \[m\].
    pub half_width: f64,
    /// Probes per axis.
    pub n: usize,
}

impl Probes {
    /// Spacing \[m\].
    pub fn spacing(&self) -> f64 {
        2.0 * self.half_width / self.n as f64
    }
    /// All probe points.
    pub fn points(&self) -> Vec<Vector<2>> {
        let d = self.spacing();
        let w = self.half_width;
        (0..self.n * self.n)
            .map(|k| {
                let (i, j) = (k % self.n, k / self.n);
                Vector::<2>::new(-w + (i as f64 + 0.5) * d, -w + (j as f64 + 0.5) * d)
            })
            .collect()
    }
    /// Exact densities at the probes.
    pub fn exact(&self, ex: &DiffusingBall<2>) -> Vec<f64> {
        self.points()
            .par_iter()
            .map(|x| ex.density_at(*x, END_TIME))
            .collect()
    }
}

/// Relative L2 error of `f` against `e` on the probes (midpoint rule; the weights cancel).
pub fn relative_l2(f: &[f64], e: &[f64]) -> f64 {
    let num: f64 = f.iter().zip(e).map(|(a, b)| (a - b) * (a - b)).sum();
    let den: f64 = e.iter().map(|b| b * b).sum();
    (num / den).sqrt()
}

/// One row of `peclet.csv`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PecletRow {
    /// Peclet number omega R L / kappa.
    pub pe: f64,
    /// Diffusivity [m^2/s].
    pub kappa: f64,
    /// otm, fipy_upwind, fipy_vanleer, random_walk, random_walk_oracle.
    pub method: String,
    /// Resolution label (mesh name and preset; cells per axis; particles).
    pub resolution: String,
    /// MPs, cells or particles.
    pub size: usize,
    /// Steps.
    pub steps: u64,
    /// FV Courant number on omega W (NaN for the others).
    pub cfl: f64,
    /// Wall time \[s\], one thread.
    pub wall_s: f64,
    /// MP-steps, cell-steps or particle-steps.
    pub work: f64,
    /// Relative L2 density error on the probes.
    pub l2: f64,
    /// Density RMS / exact peak at the method's own points, mass-weighted (the measure of the
    /// sphere study: MPs for OTM, particles for the random walk; NaN for FV).
    pub own_rms: f64,
    /// Centre-of-mass error / R.
    pub com: f64,
    /// Largest density (the exact peak is below 1).
    pub peak: f64,
    /// Relative mass drift.
    pub mass_drift: f64,
    /// "ok" or the error.
    pub status: String,
}

/// Centre-of-mass error / R of weighted points.
fn com_error(points: &[Vector<2>], weights: &[f64]) -> f64 {
    let m: f64 = weights.iter().sum();
    let c: Vector<2> = points
        .iter()
        .zip(weights)
        .map(|(x, w)| x * *w)
        .sum::<Vector<2>>()
        / m;
    (c - center_at(END_TIME)).norm() / RADIUS
}

/// Mass-weighted RMS of `|rho_i - rho(x_i)|` over the exact peak at the points `x_i`.
fn own_rms(ex: &DiffusingBall<2>, points: &[Vector<2>], weights: &[f64], rho: &[f64]) -> f64 {
    let (mut s2, mut m) = (0.0, 0.0);
    for ((x, w), r) in points.iter().zip(weights).zip(rho) {
        let e = r - ex.density_at(*x, END_TIME);
        s2 += w * e * e;
        m += w;
    }
    (s2 / m).sqrt() / ex.density(0.0, END_TIME)
}

/// Is `x` inside the closed polygon given by segments (pairs of indices into `nodes`)?
/// Crossing-number test.
fn inside_polygon(x: &Vector<2>, nodes: &[Vector<2>], segments: &[usize]) -> bool {
    let mut inside = false;
    for s in segments.chunks_exact(2) {
        let (a, b) = (nodes[s[0]], nodes[s[1]]);
        if (a[1] > x[1]) != (b[1] > x[1]) {
            let xc = a[0] + (x[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if x[0] < xc {
                inside = !inside;
            }
        }
    }
    inside
}

/// OTM's density field at the probes (module doc): linear over the Delaunay triangulation of
/// the MPs, the nearest MP's outside their hull, 0 outside the boundary polygon.
pub fn otm_field(
    points: &[Vector<2>],
    densities: &[f64],
    nodes: &[Vector<2>],
    boundary: &[usize],
    probes: &[Vector<2>],
) -> Result<Vec<f64>> {
    use spade::{DelaunayTriangulation, FloatTriangulation, Point2, Triangulation};
    let pts: Vec<Point2<f64>> = points.iter().map(|x| Point2::new(x[0], x[1])).collect();
    let tri = DelaunayTriangulation::<Point2<f64>>::bulk_load_stable(pts)
        .map_err(|e| anyhow::anyhow!("triangulating the MPs: {e}"))?;
    anyhow::ensure!(
        tri.num_vertices() == points.len(),
        "{} MPs coincide",
        points.len() - tri.num_vertices()
    );
    let (mut lo, mut hi) = (
        Vector::<2>::repeat(f64::INFINITY),
        Vector::<2>::repeat(-f64::INFINITY),
    );
    for s in boundary {
        lo = lo.inf(&nodes[*s]);
        hi = hi.sup(&nodes[*s]);
    }
    let bary = tri.barycentric();
    Ok(probes
        .iter()
        .map(|x| {
            if x[0] < lo[0] || x[0] > hi[0] || x[1] < lo[1] || x[1] > hi[1] {
                return 0.0;
            }
            if !inside_polygon(x, nodes, boundary) {
                return 0.0;
            }
            let p = Point2::new(x[0], x[1]);
            bary.interpolate(|v| densities[v.fix().index()], p)
                .or_else(|| tri.nearest_neighbor(p).map(|v| densities[v.fix().index()]))
                .unwrap_or(0.0)
        })
        .collect())
}

/// A named OTM configuration.
#[derive(Clone, Debug)]
pub struct OtmCase {
    /// Label (mesh/preset).
    pub name: String,
    /// The mesh.
    pub mesh: BallMesh,
    /// The settings.
    pub settings: Settings,
}

/// The OTM configurations at Peclet number `pe`: the 2-D paper meshes and two uniform ones at
/// the defaults, the presets on medium. A mesh runs only from the Pe where its step count is
/// affordable: the diffusive step is `c h_min^2 / kappa`, so at Pe 10 the fine paper mesh takes
/// ~4,000 steps (145 s here) and the uniform 0.05 mesh ~7,000 (600 s).
pub fn otm_cases(quick: bool, threads: usize, pe: f64) -> Vec<OtmCase> {
    let base = Settings {
        threads,
        ..Settings::default()
    };
    let mesh_case = |name: &str, mesh: BallMesh| OtmCase {
        name: name.into(),
        mesh,
        settings: base.clone(),
    };
    if quick {
        return vec![mesh_case("coarse", BallMesh::Paper(PaperSize::Coarse))];
    }
    let mut v = vec![
        mesh_case("coarse", BallMesh::Paper(PaperSize::Coarse)),
        mesh_case("medium", BallMesh::Paper(PaperSize::Medium)),
    ];
    if pe >= 1e2 {
        v.push(mesh_case("fine", BallMesh::Paper(PaperSize::Fine)));
    }
    if pe >= 1e3 {
        v.push(mesh_case("u0.05", BallMesh::Uniform { spacing: 0.05 }));
    }
    if pe >= 1e4 {
        v.push(mesh_case("u0.025", BallMesh::Uniform { spacing: 0.025 }));
    }
    for p in ["draft", "precise"] {
        if let Some(s) = Settings::preset(p) {
            v.push(OtmCase {
                name: format!("medium/{p}"),
                mesh: BallMesh::Paper(PaperSize::Medium),
                settings: Settings { threads, ..s },
            });
        }
    }
    v
}

/// Runs OTM on one case at diffusivity `kappa`; the row is scored on `probes` against `exact`.
pub fn otm_row(
    case: &OtmCase,
    pe: f64,
    kappa: f64,
    probes: &Probes,
    exact_rho: &[f64],
) -> Result<PecletRow> {
    let disc = mesh::ball::<2>(center_at(0.0), RADIUS, &case.mesh, SEED)
        .with_context(|| format!("meshing {}", case.name))?;
    let boundary = disc.boundary.clone();
    let n = disc.points.len();
    let mut s = Solver::new(Setup {
        discretisation: disc,
        density: 1.0,
        kappa,
        container: Container::Ball {
            center: Vector::<2>::zeros(),
            radius: half_width(kappa) + 1.0,
        },
        advection: Advection::Rigid {
            angular_velocity: [0.0, 0.0, OMEGA],
            center: Vector::<2>::zeros(),
            velocity: Vector::<2>::zeros(),
        },
        settings: case.settings.clone(),
    })?;
    let mut work = 0.0;
    let mut status = "ok".to_string();
    let start = Instant::now();
    while s.time() < END_TIME {
        match s.step_until(END_TIME) {
            Ok(r) => work += r.point_count as f64,
            Err(e) => {
                status = e.to_string();
                break;
            }
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let rho = s.densities();
    let (l2, own, com) = if status == "ok" {
        let f = otm_field(s.points(), &rho, s.nodes(), &boundary, &probes.points())?;
        (
            relative_l2(&f, exact_rho),
            own_rms(&exact(kappa)?, s.points(), s.masses(), &rho),
            com_error(s.points(), s.masses()),
        )
    } else {
        (f64::NAN, f64::NAN, f64::NAN)
    };
    Ok(PecletRow {
        pe,
        kappa,
        method: "otm".into(),
        resolution: case.name.clone(),
        size: n,
        steps: s.report().step,
        cfl: f64::NAN,
        wall_s: wall,
        work,
        l2,
        own_rms: own,
        com,
        peak: rho.iter().copied().fold(0.0, f64::max),
        mass_drift: s.report().mass_drift,
        status,
    })
}

/// Random walk with `n` particles: a Silverman row and an oracle row.
pub fn random_walk_rows(
    n: usize,
    pe: f64,
    kappa: f64,
    probes: &Probes,
    exact_rho: &[f64],
) -> Vec<PecletRow> {
    let mut rw =
        random_walk::RandomWalk::<2>::uniform_ball(n, RADIUS, 1.0, kappa, f64::INFINITY, 7);
    let c0 = center_at(0.0);
    for x in &mut rw.positions {
        *x += c0;
    }
    let start = Instant::now();
    rw.advance_rotating_to(END_TIME, END_TIME / WALK_STEPS as f64, OMEGA);
    let h0 = random_walk::silverman_bandwidth(&rw.positions);
    let own = random_walk::kde_at_particles(&rw.positions, rw.mass, h0);
    let wall = start.elapsed().as_secs_f64();
    let masses = vec![rw.mass; n];
    let com = com_error(&rw.positions, &masses);
    let own_err = exact(kappa)
        .map(|ex| own_rms(&ex, &rw.positions, &masses, &own))
        .unwrap_or(f64::NAN);
    let pts = probes.points();
    let total = rw.mass * n as f64;
    let exact_mass = std::f64::consts::PI * RADIUS * RADIUS;
    let row = |method: &str, f: f64, l2: f64| PecletRow {
        pe,
        kappa,
        method: method.into(),
        resolution: format!("{n} (h x {f})"),
        size: n,
        steps: WALK_STEPS as u64,
        cfl: f64::NAN,
        wall_s: wall,
        work: (n * WALK_STEPS) as f64,
        l2,
        own_rms: own_err,
        com,
        peak: own.iter().copied().fold(0.0, f64::max),
        mass_drift: (total - exact_mass) / exact_mass,
        status: "ok".into(),
    };
    let at = |f: f64| {
        relative_l2(
            &random_walk::kde_at(&rw.positions, rw.mass, h0 * f, &pts),
            exact_rho,
        )
    };
    let mut rows = vec![row("random_walk", 1.0, at(1.0))];
    let mut best = (f64::INFINITY, 1.0);
    for f in [0.25, 0.35, 0.5, 0.7, 1.0] {
        let e = at(f);
        if e < best.0 {
            best = (e, f);
        }
    }
    rows.push(row("random_walk_oracle", best.1, best.0));
    rows
}

/// FiPy's grids: (scheme, cells per axis, CFL).
pub fn fipy_cases(quick: bool) -> Vec<(&'static str, usize, f64)> {
    if quick {
        return vec![("upwind", 24, 1.0), ("vanleer", 24, 0.5)];
    }
    // FiPy costs ~0.05-0.1 s per step at these sizes on the loaded 2-core machine (its Python
    // term assembly dominates), and a revolution takes pi N / CFL steps, so the grids stop at
    // 64^2 (128^2 would take 3-6 min per run and Pe).
    vec![
        ("upwind", 32, 1.0),
        ("upwind", 64, 1.0),
        ("upwind", 64, 4.0),
        ("vanleer", 32, 0.5),
        ("vanleer", 64, 0.5),
    ]
}

/// Random-walk particle counts.
pub fn walk_sizes(quick: bool) -> Vec<usize> {
    if quick {
        vec![2000]
    } else {
        vec![1000, 10_000, 30_000]
    }
}

/// The whole sweep (FiPy only with `py`).
pub fn rows(
    quick: bool,
    threads: usize,
    py: Option<(&std::path::Path, &std::path::Path)>,
) -> Result<Vec<PecletRow>> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("peclet thread pool")?;
    let peclets: &[f64] = if quick { &QUICK_PECLETS } else { &PECLETS };
    let mut out = Vec::new();
    for &pe in peclets {
        let kappa = kappa_of(pe);
        let probes = Probes {
            half_width: half_width(kappa),
            n: if quick { 160 } else { PROBES },
        };
        let ex = exact(kappa)?;
        let exact_rho = probes.exact(&ex);
        for case in otm_cases(quick, threads, pe) {
            let r = otm_row(&case, pe, kappa, &probes, &exact_rho)?;
            eprintln!(
                "peclet {pe:e}: otm {} {} MPs, {} steps: l2 {:.4} com {:.1e} ({:.2} s)",
                r.resolution, r.size, r.steps, r.l2, r.com, r.wall_s
            );
            out.push(r);
        }
        for n in walk_sizes(quick) {
            let rows = pool.install(|| random_walk_rows(n, pe, kappa, &probes, &exact_rho));
            for r in &rows {
                eprintln!(
                    "peclet {pe:e}: {} {}: l2 {:.4} com {:.1e} ({:.2} s)",
                    r.method, r.resolution, r.l2, r.com, r.wall_s
                );
            }
            out.extend(rows);
        }
        if let Some((py, root)) = py {
            for (scheme, cells, cfl) in fipy_cases(quick) {
                let r = super::fipy::peclet_row(
                    py, root, scheme, cells, cfl, pe, kappa, &probes, &exact_rho,
                )?;
                eprintln!(
                    "peclet {pe:e}: {} {}^2 cfl {}: {} steps, l2 {:.4} com {:.1e} ({:.2} s)",
                    r.method, cells, cfl, r.steps, r.l2, r.com, r.wall_s
                );
                out.push(r);
            }
        }
    }
    Ok(out)
}

/// The methods that compete in the winner table (the oracle needs the exact solution).
pub const COMPETITORS: [&str; 4] = ["otm", "fipy_upwind", "fipy_vanleer", "random_walk"];

/// Wall-time budgets of the winner table \[s\].
pub const BUDGETS: [f64; 8] = [0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 100.0];

/// For one Pe and budget: each competitor's smallest `l2` among its runs within the budget,
/// sorted best first (methods with no run that cheap are left out).
pub fn best_within(rows: &[PecletRow], pe: f64, budget: f64) -> Vec<(String, f64)> {
    let mut v: Vec<(String, f64)> = COMPETITORS
        .iter()
        .filter_map(|m| {
            rows.iter()
                .filter(|r| {
                    r.pe == pe
                        && r.method == *m
                        && r.status == "ok"
                        && r.wall_s <= budget
                        && r.l2.is_finite()
                })
                .map(|r| r.l2)
                .min_by(f64::total_cmp)
                .map(|e| (m.to_string(), e))
        })
        .collect();
    v.sort_by(|a, b| a.1.total_cmp(&b.1));
    v
}
