//! `otm_sim study`: the measured speed/accuracy map of the solver's knobs, with baselines.
//!
//! Problem: the expanding sphere (docs/numerics.md): kappa = 1 m^2/s, a ball of radius R = 1 m and
//! density 1 kg/m^3 in a spherical container of radius 7 m, measured at kappa t = 0.05 and 0.2
//! against the closed form ([`crate::solver::exact::DiffusingBall`]) with the measures of
//! [`crate::solver::metrics::ball_errors`].
//!
//! * One knob at a time around [`Settings::default`] on the medium paper mesh: mesh (the paper's
//!   three and uniform ones), time-step factor `c`, `gamma`, neighbour tolerance, rebuild
//!   tolerance, scheme; plus the named presets on the three paper meshes.
//! * Per run: wall time of the stepping (mesh generation and error measurement excluded),
//!   steps, MP-steps, density RMS / max over the peak, position RMS over `sqrt(6 kappa t)`,
//!   second-moment growth error (information), volume ratio, the position error after a pure
//!   rigid rotation of the ball about an axis through its centre (kappa = 0: exact to
//!   round-off), mass drift, the smallest `det F` of the run, rejected and shortened steps.
//! * Stability: the largest `c` without a rejected step, per scheme and gamma, with the
//!   displacement limiter off (the raw scheme) and on (what the solver does).
//! * Baselines ([`random_walk`], [`fipy`]): random-walk particle tracking with KDE densities,
//!   and FiPy finite volumes (diffusion; the hollow-cylinder pure advection).
//!
//! Output (in `--out`, default `docs/`): `accuracy.csv`, `baselines.csv`, `stability.csv`,
//! `advection.csv`, `study_tables.md` (the tables docs/accuracy.md quotes) and PNG plots
//! ([`plot`]). Everything runs on one thread per solver (`--threads`), so that wall times of
//! all methods compare as ratios on the same core.

mod cases;
pub mod combo;
pub mod fipy;
pub mod peclet;
pub mod plot;
pub mod random_walk;
mod tables;

use cases::{COARSE, FINE, MEDIUM};
pub use cases::{Case, MeshChoice, cases};
pub use tables::tables;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use crate::mesh::{self, BallMesh};
use crate::solver::advection::Advection;
use crate::solver::container::Container;
use crate::solver::exact::DiffusingBall;
use crate::solver::{Scheme, Settings, Setup, Solver, Vector, metrics};

/// Measurement times kappa t \[s\] (kappa = 1 m^2/s).
pub const TIMES: [f64; 2] = [0.05, 0.2];
/// Container radius \[m\].
pub const CONTAINER_RADIUS: f64 = 7.0;
/// Mesh seed of every run.
const SEED: u64 = 1;

/// Options of the study command.
#[derive(Clone, Debug)]
pub struct Options {
    /// A tiny sweep (seconds): coarse mesh, few knob values, no FiPy.
    pub quick: bool,
    /// Output directory.
    pub out: PathBuf,
    /// Skip the FiPy baseline.
    pub no_fipy: bool,
    /// Only these knobs (empty: all).
    pub knobs: Vec<String>,
    /// Threads per solver (1: every method on one core).
    pub threads: usize,
    /// Repository root (for tools/ and target/).
    pub root: PathBuf,
    /// Only re-read the CSVs in `out` and redraw the tables and plots.
    pub replot: bool,
}

/// One CSV row of `accuracy.csv`: a run measured at one time.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Row {
    /// Knob varied.
    pub knob: String,
    /// Its value.
    pub value: String,
    /// Mesh name.
    pub mesh: String,
    /// Nodes.
    pub nodes: usize,
    /// MPs.
    pub points: usize,
    /// Scheme (lumped or floor=F).
    pub scheme: String,
    /// Time-step factor c.
    pub dt_factor: f64,
    /// gamma.
    pub gamma: f64,
    /// Neighbour tolerance.
    pub neighbor_tolerance: f64,
    /// Rebuild tolerance.
    pub rebuild_tolerance: f64,
    /// Measurement time kappa t \[s\].
    pub t: f64,
    /// Wall time of the stepping from t = 0 \[s\].
    pub wall_s: f64,
    /// Steps from t = 0.
    pub steps: u64,
    /// MP-steps from t = 0.
    pub mp_steps: u64,
    /// Density RMS / peak.
    pub density_rms: f64,
    /// Density max / peak.
    pub density_max: f64,
    /// Density RMS / peak over the MPs that started at r0 < 0.9 R (73 % of the mass).
    pub density_rms_bulk: f64,
    /// Density RMS / peak over the MPs that started at r0 >= 0.9 R (the front).
    pub density_rms_edge: f64,
    /// Density RMS / peak of the node-smoothed MP density (a post-processing diagnostic, see
    /// [`smoothed_densities`]).
    pub density_rms_smoothed: f64,
    /// Density RMS / peak of the cloud's `density_smoothed` (the quadratic weighted least-squares
    /// fit of `crate::solver::smoothing`, 40 neighbours). NaN in a CSV written before it existed.
    #[serde(default = "nan")]
    pub density_rms_wls: f64,
    /// Density max error / peak of the same.
    #[serde(default = "nan")]
    pub density_max_wls: f64,
    /// Position RMS / sqrt(6 kappa t).
    pub position_rms: f64,
    /// Second-moment growth error (information only).
    pub second_moment_error: f64,
    /// sum v_p over its exact value.
    pub volume_ratio: f64,
    /// RMS position error after the rigid rotation, over R.
    pub rotation_error: f64,
    /// Density error after the rigid rotation (max |rho - 1|).
    pub rotation_density_error: f64,
    /// Mass drift (M - M0) / M0.
    pub mass_drift: f64,
    /// Smallest det F over all steps so far.
    pub min_det_f: f64,
    /// Rejected steps so far.
    pub rejected_steps: u64,
    /// Steps shortened by the displacement limit so far.
    pub shortened_steps: u64,
    /// Mean neighbours per MP at this time.
    pub neighbors_mean: f64,
    /// "ok" or the error.
    pub status: String,
}

/// Column names of `accuracy.csv` (the tests check them).
pub const ACCURACY_COLUMNS: [&str; 32] = [
    "knob",
    "value",
    "mesh",
    "nodes",
    "points",
    "scheme",
    "dt_factor",
    "gamma",
    "neighbor_tolerance",
    "rebuild_tolerance",
    "t",
    "wall_s",
    "steps",
    "mp_steps",
    "density_rms",
    "density_max",
    "density_rms_bulk",
    "density_rms_edge",
    "density_rms_smoothed",
    "density_rms_wls",
    "density_max_wls",
    "position_rms",
    "second_moment_error",
    "volume_ratio",
    "rotation_error",
    "rotation_density_error",
    "mass_drift",
    "min_det_f",
    "rejected_steps",
    "shortened_steps",
    "neighbors_mean",
    "status",
];

fn scheme_name(s: &Scheme) -> String {
    match s {
        Scheme::Lumped => "lumped".into(),
        Scheme::LumpedFloor { floor } => format!("floor={floor}"),
    }
}

fn build(mesh: &MeshChoice) -> Result<crate::solver::Discretisation<3>> {
    mesh::ball::<3>(Vector::<3>::zeros(), 1.0, &mesh.kind, SEED)
        .with_context(|| format!("meshing {}", mesh.name))
}

fn sphere_solver(
    disc: crate::solver::Discretisation<3>,
    settings: &Settings,
) -> Result<Solver<3>, crate::solver::SolverError> {
    Solver::new(Setup {
        discretisation: disc,
        density: 1.0,
        kappa: 1.0,
        container: Container::Ball {
            center: Vector::<3>::zeros(),
            radius: CONTAINER_RADIUS,
        },
        advection: Advection::None,
        settings: settings.clone(),
    })
}

/// Position error (RMS over MPs, / R) and density error (max |rho - 1|) after rotating the
/// ball rigidly by 2 rad about a tilted axis through its centre in 8 advances (kappa = 0).
pub fn rotation_error(
    disc: &crate::solver::Discretisation<3>,
    settings: &Settings,
) -> Result<(f64, f64)> {
    let axis = Vector::<3>::new(1.0, 2.0, 3.0).normalize();
    let omega = 4.0;
    let mut s = Solver::new(Setup {
        discretisation: disc.clone(),
        density: 1.0,
        kappa: 0.0,
        container: Container::Ball {
            center: Vector::<3>::zeros(),
            radius: CONTAINER_RADIUS,
        },
        advection: Advection::Rigid {
            angular_velocity: (axis * omega).into(),
            center: Vector::<3>::zeros(),
            velocity: Vector::<3>::zeros(),
        },
        settings: settings.clone(),
    })?;
    let t = 0.5;
    for _ in 0..8 {
        s.advance(t / 8.0)?;
    }
    let rot = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), omega * t);
    let n = disc.points.len() as f64;
    let pos = (disc
        .points
        .iter()
        .zip(s.points())
        .map(|(x0, x)| (x - rot * x0).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    let rho = s
        .densities()
        .iter()
        .map(|r| (r - 1.0).abs())
        .fold(0.0, f64::max);
    Ok((pos, rho))
}

/// A node-smoothed MP density: nodal densities `rho_a = sum_p N_a(x_p) m_p / sum_p N_a(x_p)
/// v_p` interpolated back, `rho_p = sum_a N_a(x_p) rho_a`, with the shape functions of the last
/// step. A post-processing diagnostic of how much of the density error is per-MP noise of the
/// one-point volume update (docs/numerics.md#volumes); mass is not involved, nothing is fed back.
pub fn smoothed_densities<const D: usize>(s: &Solver<D>) -> Vec<f64> {
    let n = s.nodes().len();
    let (mut mn, mut vn) = (vec![0.0; n], vec![0.0; n]);
    let (m, v) = (s.masses(), s.volumes());
    for p in 0..m.len() {
        let (idx, na, _) = s.shape_functions(p);
        for (&a, &w) in idx.iter().zip(na) {
            mn[a as usize] += w * m[p];
            vn[a as usize] += w * v[p];
        }
    }
    (0..m.len())
        .map(|p| {
            let (idx, na, _) = s.shape_functions(p);
            if idx.is_empty() {
                return m[p] / v[p];
            }
            idx.iter()
                .zip(na)
                .map(|(&a, &w)| w * mn[a as usize] / vn[a as usize].max(f64::MIN_POSITIVE))
                .sum()
        })
        .collect()
}

fn nan() -> f64 {
    f64::NAN
}

/// The ball errors of the cloud's `density_smoothed` (`solver::smoothing` with its default 40
/// neighbours, the node's and the headless bag's default) in place of `m_p / v_p`: the density
/// columns of the result are the fit's (its volumes are `m_p / fit_p`; only the density errors
/// mean anything).
pub fn wls_errors(
    exact: &DiffusingBall<3>,
    t: f64,
    initial: &[Vector<3>],
    s: &Solver<3>,
) -> metrics::BallErrors {
    let pts: Vec<[f64; 3]> = s.points().iter().map(|x| (*x).into()).collect();
    let fit = crate::solver::smoothing::smoothed_density_all(
        &pts,
        s.masses(),
        s.volumes(),
        crate::solver::smoothing::DEFAULT_NEIGHBORS,
    );
    let vols: Vec<f64> = s.masses().iter().zip(&fit).map(|(m, r)| m / r).collect();
    metrics::ball_errors(exact, t, initial, s.points(), s.masses(), &vols)
}

/// Density RMS / peak split by initial radius: (r0 < 0.9 R, r0 >= 0.9 R).
fn split_density_rms(
    exact: &DiffusingBall<3>,
    t: f64,
    initial: &[Vector<3>],
    points: &[Vector<3>],
    masses: &[f64],
    volumes: &[f64],
) -> (f64, f64) {
    let peak = exact.density(0.0, t);
    let mut acc = [(0.0, 0.0); 2];
    for p in 0..points.len() {
        let e = masses[p] / volumes[p] - exact.density(points[p].norm(), t);
        let k = usize::from(initial[p].norm() >= 0.9);
        acc[k].0 += masses[p] * e * e;
        acc[k].1 += masses[p];
    }
    let f = |(s, m): (f64, f64)| (s / m).sqrt() / peak;
    (f(acc[0]), f(acc[1]))
}

/// Runs one case to every time in `times`; a failed run gives rows with status = the error.
pub fn run_case(case: &Case, times: &[f64]) -> Result<Vec<Row>> {
    let disc = build(&case.mesh)?;
    let (nodes, points) = (disc.nodes.len(), disc.points.len());
    let (rot, rot_rho) = rotation_error(&disc, &case.settings)?;
    let initial = disc.points.clone();
    let exact = DiffusingBall::<3>::new(Vector::<3>::zeros(), 1.0, 1.0, 1.0)?;
    let mut s = sphere_solver(disc, &case.settings)?;
    let mut rows = Vec::new();
    let mut wall = 0.0;
    let mut mp_steps: u64 = 0;
    let mut min_det = f64::INFINITY;
    let mut failed: Option<String> = None;
    for &t in times {
        if failed.is_none() {
            let start = Instant::now();
            while s.time() < t {
                match s.step_until(t) {
                    Ok(r) => {
                        min_det = min_det.min(r.min_det_f);
                        mp_steps += r.point_count as u64;
                    }
                    Err(e) => {
                        failed = Some(e.to_string());
                        break;
                    }
                }
            }
            wall += start.elapsed().as_secs_f64();
        }
        let r = s.report();
        let e = if failed.is_none() {
            metrics::ball_errors(&exact, t, &initial, s.points(), s.masses(), s.volumes())
        } else {
            metrics::BallErrors {
                density_rms: f64::NAN,
                density_max: f64::NAN,
                position_rms: f64::NAN,
                volume_ratio: f64::NAN,
                second_moment_error: f64::NAN,
            }
        };
        let (wls_rms, wls_max) = if failed.is_none() {
            let e = wls_errors(&exact, t, &initial, &s);
            (e.density_rms, e.density_max)
        } else {
            (f64::NAN, f64::NAN)
        };
        let (bulk, edge, smooth) = if failed.is_none() {
            let (b, e) =
                split_density_rms(&exact, t, &initial, s.points(), s.masses(), s.volumes());
            let rho_s = smoothed_densities(&s);
            let sm = metrics::ball_errors(
                &exact,
                t,
                &initial,
                s.points(),
                s.masses(),
                &s.masses()
                    .iter()
                    .zip(&rho_s)
                    .map(|(m, r)| m / r)
                    .collect::<Vec<_>>(),
            )
            .density_rms;
            (b, e, sm)
        } else {
            (f64::NAN, f64::NAN, f64::NAN)
        };
        let st = &case.settings;
        rows.push(Row {
            knob: case.knob.clone(),
            value: case.value.clone(),
            mesh: case.mesh.name.into(),
            nodes,
            points,
            scheme: scheme_name(&st.scheme),
            dt_factor: st.dt_factor,
            gamma: st.gamma,
            neighbor_tolerance: st.neighbor_tolerance,
            rebuild_tolerance: st.rebuild_tolerance,
            t,
            wall_s: wall,
            steps: r.step,
            mp_steps,
            density_rms: e.density_rms,
            density_max: e.density_max,
            density_rms_bulk: bulk,
            density_rms_edge: edge,
            density_rms_smoothed: smooth,
            density_rms_wls: wls_rms,
            density_max_wls: wls_max,
            position_rms: e.position_rms,
            second_moment_error: e.second_moment_error,
            volume_ratio: e.volume_ratio,
            rotation_error: rot,
            rotation_density_error: rot_rho,
            mass_drift: r.mass_drift,
            min_det_f: min_det,
            rejected_steps: r.rejected_steps,
            shortened_steps: r.shortened_steps,
            neighbors_mean: r.neighbors_mean,
            status: failed.clone().unwrap_or_else(|| "ok".into()),
        });
    }
    Ok(rows)
}

/// Indices of the rows on the Pareto front of (wall, error): no other row is both faster and
/// more accurate. NaN errors are never on it.
pub fn pareto(points: &[(f64, f64)]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].0.is_finite() && points[i].1.is_finite())
        .collect();
    idx.sort_by(|&a, &b| points[a].0.total_cmp(&points[b].0));
    let mut best = f64::INFINITY;
    let mut front = Vec::new();
    for i in idx {
        if points[i].1 < best {
            best = points[i].1;
            front.push(i);
        }
    }
    front
}

/// Log-log interpolation of `y(x)` along a curve given in order of resolution: the first
/// segment whose x values bracket `x` (the curve need not be monotone in x: wall times are
/// noisy). None when no segment brackets `x`: no extrapolation.
pub fn loglog_interp(curve: &[(f64, f64)], x: f64) -> Option<f64> {
    let c: Vec<(f64, f64)> = curve
        .iter()
        .copied()
        .filter(|(a, b)| a.is_finite() && b.is_finite() && *a > 0.0 && *b > 0.0)
        .collect();
    c.windows(2).find_map(|w| {
        let (a, b) = (w[0], w[1]);
        let (lo, hi) = (a.0.min(b.0), a.0.max(b.0));
        if !(lo..=hi).contains(&x) {
            return None;
        }
        if a.0 == b.0 {
            return Some(a.1.min(b.1));
        }
        let s = (b.1.ln() - a.1.ln()) / (b.0.ln() - a.0.ln());
        Some((a.1.ln() + s * (x.ln() - a.0.ln())).exp())
    })
}

/// Inverse of [`loglog_interp`]: the x where y(x) = target, along the curve's order.
pub fn loglog_solve(curve: &[(f64, f64)], target: f64) -> Option<f64> {
    let swapped: Vec<(f64, f64)> = curve.iter().map(|&(a, b)| (b, a)).collect();
    loglog_interp(&swapped, target)
}

/// One row of `baselines.csv`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BaselineRow {
    /// Method (random_walk_silverman, random_walk_oracle, fipy_sphere1d, fipy_sphere3d).
    pub method: String,
    /// Resolution: particles, or cells.
    pub size: usize,
    /// Steps to the last time.
    pub steps: usize,
    /// Bandwidth \[m\] (KDE) or cell size \[m\] (FV).
    pub length: f64,
    /// Time kappa t \[s\].
    pub t: f64,
    /// Wall time from t = 0 \[s\].
    pub wall_s: f64,
    /// Density RMS / peak (mass-weighted).
    pub density_rms: f64,
    /// Density max / peak.
    pub density_max: f64,
}

/// Random-walk baseline: for each particle count, one row per time and bandwidth rule.
pub fn random_walk_rows(
    sizes: &[usize],
    times: &[f64],
    threads: usize,
) -> Result<Vec<BaselineRow>> {
    // The KDE runs on `threads` threads, like the OTM solver, so that wall times compare.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("random-walk thread pool")?;
    Ok(pool.install(|| random_walk_rows_here(sizes, times)))
}

fn random_walk_rows_here(sizes: &[usize], times: &[f64]) -> Vec<BaselineRow> {
    let exact = DiffusingBall::<3>::new(Vector::<3>::zeros(), 1.0, 1.0, 1.0).expect("valid");
    let dt = 0.01;
    let mut rows = Vec::new();
    for &n in sizes {
        let mut rw =
            random_walk::RandomWalk::<3>::uniform_ball(n, 1.0, 1.0, 1.0, CONTAINER_RADIUS, 7);
        let mut wall_walk = 0.0;
        for &t in times {
            let start = Instant::now();
            rw.advance_to(t, dt);
            wall_walk += start.elapsed().as_secs_f64();
            let steps = (t / dt).ceil() as usize;
            let peak = exact.density(0.0, t);
            let score = |rho: &[f64]| -> (f64, f64) {
                let mut s2 = 0.0;
                let mut mx: f64 = 0.0;
                for (x, r) in rw.positions.iter().zip(rho) {
                    let e = (r - exact.density(x.norm(), t)).abs();
                    s2 += e * e;
                    mx = mx.max(e);
                }
                ((s2 / n as f64).sqrt() / peak, mx / peak)
            };
            let h0 = random_walk::silverman_bandwidth(&rw.positions);
            let start = Instant::now();
            let rho = random_walk::kde_at_particles(&rw.positions, rw.mass, h0);
            let kde_wall = start.elapsed().as_secs_f64();
            let (rms, mx) = score(&rho);
            rows.push(BaselineRow {
                method: "random_walk_silverman".into(),
                size: n,
                steps,
                length: h0,
                t,
                wall_s: wall_walk + kde_wall,
                density_rms: rms,
                density_max: mx,
            });
            // Oracle: the best of a few multiples of Silverman's bandwidth (in hindsight).
            let mut best = (f64::INFINITY, f64::NAN, f64::NAN, f64::NAN);
            for f in [0.5, 0.7, 1.0, 1.4, 2.0] {
                let start = Instant::now();
                let rho = random_walk::kde_at_particles(&rw.positions, rw.mass, h0 * f);
                let w = start.elapsed().as_secs_f64();
                let (rms, mx) = score(&rho);
                if rms < best.0 {
                    best = (rms, mx, h0 * f, w);
                }
            }
            rows.push(BaselineRow {
                method: "random_walk_oracle".into(),
                size: n,
                steps,
                length: best.2,
                t,
                wall_s: wall_walk + best.3,
                density_rms: best.0,
                density_max: best.1,
            });
        }
    }
    rows
}

/// Stability of large time steps: one row per scheme, gamma, c and limiter setting.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StabilityRow {
    /// Scheme.
    pub scheme: String,
    /// gamma.
    pub gamma: f64,
    /// Time-step factor c.
    pub dt_factor: f64,
    /// Displacement limiter: on (max_displacement 0.5) or off.
    pub limiter: String,
    /// ok or the error.
    pub status: String,
    /// Steps to t.
    pub steps: u64,
    /// Rejected steps (an MP would have inverted).
    pub rejected_steps: u64,
    /// Steps shortened by the displacement limit.
    pub shortened_steps: u64,
    /// Smallest det F.
    pub min_det_f: f64,
    /// Density RMS / peak at t.
    pub density_rms: f64,
    /// Position RMS / diffusion length at t (NaN past kappa t = 1, where the wall matters).
    pub position_rms: f64,
    /// Smallest `dt / (c h^2 / kappa)` over the steps: 1 = eq. 46 alone, < 1 = clamped.
    pub dt_over_diffusive: f64,
    /// Time reached \[s\].
    pub t: f64,
    /// Wall time \[s\].
    pub wall_s: f64,
}

/// The stability sweep on the medium mesh: `steps` steps of the largest size the settings allow
/// (no end time, so that large c takes several large steps: the failure mode is a fold in the
/// second step, docs/numerics.md#stability).
pub fn stability_rows(quick: bool, threads: usize, steps: usize) -> Result<Vec<StabilityRow>> {
    let mesh = if quick { COARSE } else { MEDIUM };
    let disc0 = build(&mesh)?;
    let exact = DiffusingBall::<3>::new(Vector::<3>::zeros(), 1.0, 1.0, 1.0)?;
    let schemes: &[Scheme] = if quick {
        &[Scheme::Lumped]
    } else {
        &[Scheme::Lumped, Scheme::LumpedFloor { floor: 0.1 }]
    };
    let gammas: &[f64] = if quick { &[1.8] } else { &[1.2, 1.8, 2.5] };
    let cs: &[f64] = if quick {
        &[1.0, 8.0]
    } else {
        &[0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0]
    };
    let mut rows = Vec::new();
    for sch in schemes {
        for &g in gammas {
            for &c in cs {
                for (lim, md) in [("off", 1e12), ("on", Settings::default().max_displacement)] {
                    let settings = Settings {
                        scheme: *sch,
                        gamma: g,
                        dt_factor: c,
                        max_displacement: md,
                        threads,
                        ..Settings::default()
                    };
                    let mut s = sphere_solver(disc0.clone(), &settings)?;
                    let start = Instant::now();
                    let mut min_det = f64::INFINITY;
                    let mut status = "ok".to_string();
                    let mut clamp = f64::INFINITY;
                    for _ in 0..steps {
                        match s.step() {
                            Ok(r) => {
                                min_det = min_det.min(r.min_det_f);
                                clamp = clamp.min(r.dt / r.dt_limit_diffusive);
                            }
                            Err(e) => {
                                status = e.to_string();
                                break;
                            }
                        }
                    }
                    let wall = start.elapsed().as_secs_f64();
                    let mut e = metrics::ball_errors(
                        &exact,
                        s.time().max(1e-300),
                        &disc0.points,
                        s.points(),
                        s.masses(),
                        s.volumes(),
                    );
                    if s.time() > 1.0 {
                        e.density_rms = f64::NAN;
                        e.position_rms = f64::NAN;
                    }
                    let r = s.report();
                    rows.push(StabilityRow {
                        scheme: scheme_name(sch),
                        gamma: g,
                        dt_factor: c,
                        limiter: lim.into(),
                        status,
                        steps: r.step,
                        rejected_steps: r.rejected_steps,
                        shortened_steps: r.shortened_steps,
                        min_det_f: min_det,
                        density_rms: e.density_rms,
                        position_rms: e.position_rms,
                        dt_over_diffusive: clamp,
                        t: s.time(),
                        wall_s: wall,
                    });
                }
            }
        }
    }
    Ok(rows)
}

/// One row of `advection.csv`: the hollow-cylinder pure advection after one revolution.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AdvectionRow {
    /// Method (otm, fipy_upwind, fipy_vanleer).
    pub method: String,
    /// MPs, or cells per axis.
    pub size: usize,
    /// Wall time \[s\].
    pub wall_s: f64,
    /// Largest density over the initial peak.
    pub peak: f64,
    /// Mass-weighted RMS density error over the peak.
    pub density_rms: f64,
    /// RMS position error over the blob radius (OTM only; NaN for FV).
    pub position_rms: f64,
    /// Mass drift.
    pub mass_drift: f64,
}

/// Our side of the hollow-cylinder advection: a disc of radius 0.125 m at radius 0.375 m in the
/// annulus 0.25-0.5 m, rigid rotation omega = 4 rad/s, kappa = 0, one revolution in `steps`.
pub fn otm_ring(mesh: BallMesh, steps: usize, threads: usize) -> Result<AdvectionRow> {
    let c0 = Vector::<2>::new(0.375, 0.0);
    // The volume scaling (module doc of `mesh`) puts boundary nodes slightly beyond the radius;
    // shrink the disc so that they stay inside the ring's walls at 0.25 and 0.5 m.
    let trial = mesh::ball::<2>(c0, 0.125, &mesh, SEED)?;
    let rmax = trial
        .nodes
        .iter()
        .map(|x| (x - c0).norm())
        .fold(0.0, f64::max);
    let disc = mesh::ball::<2>(c0, 0.125 * 0.125 / rmax * (1.0 - 1e-9), &mesh, SEED)?;
    let initial = disc.points.clone();
    let n = disc.points.len();
    let omega = 4.0;
    let mut s = Solver::new(Setup {
        discretisation: disc,
        density: 1.0,
        kappa: 0.0,
        container: Container::Annulus {
            center: Vector::<2>::zeros(),
            inner_radius: 0.25,
            outer_radius: 0.5,
        },
        advection: Advection::Rigid {
            angular_velocity: [0.0, 0.0, omega],
            center: Vector::<2>::zeros(),
            velocity: Vector::<2>::zeros(),
        },
        settings: Settings {
            threads,
            ..Settings::default()
        },
    })?;
    let period = 2.0 * std::f64::consts::PI / omega;
    let start = Instant::now();
    for _ in 0..steps {
        s.advance(period / steps as f64)?;
    }
    let wall = start.elapsed().as_secs_f64();
    let rho = s.densities();
    let m = s.masses();
    let total: f64 = m.iter().sum();
    let rms = (rho
        .iter()
        .zip(m)
        .map(|(r, m)| m * (r - 1.0).powi(2))
        .sum::<f64>()
        / total)
        .sqrt();
    let pos = (initial
        .iter()
        .zip(s.points())
        .map(|(a, b)| (a - b).norm_squared())
        .sum::<f64>()
        / n as f64)
        .sqrt()
        / 0.125;
    Ok(AdvectionRow {
        method: "otm".into(),
        size: n,
        wall_s: wall,
        peak: rho.iter().copied().fold(0.0, f64::max),
        density_rms: rms,
        position_rms: pos,
        mass_drift: s.report().mass_drift,
    })
}

fn write_csv<T: Serialize>(path: &Path, rows: &[T]) -> Result<()> {
    let mut w =
        csv::Writer::from_path(path).with_context(|| format!("creating {}", path.display()))?;
    for r in rows {
        w.serialize(r)?;
    }
    w.flush()?;
    Ok(())
}

/// Everything the study measured.
#[derive(Clone, Debug, Default)]
pub struct Results {
    /// accuracy.csv rows.
    pub accuracy: Vec<Row>,
    /// baselines.csv rows.
    pub baselines: Vec<BaselineRow>,
    /// stability.csv rows.
    pub stability: Vec<StabilityRow>,
    /// advection.csv rows.
    pub advection: Vec<AdvectionRow>,
    /// peclet.csv rows (the high-Peclet study, [`peclet`]).
    pub peclet: Vec<peclet::PecletRow>,
    /// matrix.csv rows (the combinations of [`combo`]).
    pub matrix: Vec<combo::MatrixRow>,
    /// tuning.csv rows (the width schedule's values, [`combo::tuning_rows`]).
    pub tuning: Vec<combo::MatrixRow>,
}

fn read_csv<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Vec<T>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let mut r =
        csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    r.deserialize()
        .map(|x| x.with_context(|| format!("parsing {}", path.display())))
        .collect()
}

/// Re-reads the CSVs of a study in `out` and rewrites its tables and plots (no runs).
pub fn replot(out: &Path) -> Result<Results> {
    let res = Results {
        accuracy: read_csv(&out.join("accuracy.csv"))?,
        baselines: read_csv(&out.join("baselines.csv"))?,
        stability: read_csv(&out.join("stability.csv"))?,
        advection: read_csv(&out.join("advection.csv"))?,
        peclet: read_csv(&out.join("peclet.csv"))?,
        matrix: read_csv(&out.join("matrix.csv"))?,
        tuning: read_csv(&out.join("tuning.csv"))?,
    };
    std::fs::write(out.join("study_tables.md"), tables(&res))?;
    plot::all(&res, out)?;
    Ok(res)
}

/// Runs the study and writes its outputs into `opts.out`. With `--only`, the sections not run
/// keep their CSVs in `out` (read back, so that the tables and plots stay complete).
pub fn run(opts: &Options) -> Result<Results> {
    if opts.replot {
        return replot(&opts.out);
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let wanted = |k: &str| opts.knobs.is_empty() || opts.knobs.iter().any(|w| w == k);
    let mut res = Results::default();
    let all = cases(opts.quick, opts.threads);
    let total = all.iter().filter(|c| wanted(&c.knob)).count();
    for (i, case) in all.iter().filter(|c| wanted(&c.knob)).enumerate() {
        let start = Instant::now();
        let rows = run_case(case, &TIMES)?;
        let last = rows
            .last()
            .map(|r| (r.density_rms, r.position_rms))
            .unwrap_or_default();
        eprintln!(
            "[{}/{}] {}={} on {}: rms {:.4} pos {:.4} ({:.1} s)",
            i + 1,
            total,
            case.knob,
            case.value,
            case.mesh.name,
            last.0,
            last.1,
            start.elapsed().as_secs_f64()
        );
        res.accuracy.extend(rows);
    }
    if total > 0 {
        write_csv(&opts.out.join("accuracy.csv"), &res.accuracy)?;
    } else {
        res.accuracy = read_csv(&opts.out.join("accuracy.csv"))?;
    }

    let py = if opts.no_fipy || !(wanted("baselines") || wanted("peclet")) {
        None
    } else {
        Some(fipy::ensure_venv(&opts.root)?)
    };
    if wanted("baselines") {
        let sizes: Vec<usize> = if opts.quick {
            vec![600]
        } else {
            vec![600, 1250, 5000, 10000, 30000]
        };
        eprintln!("random walk: {sizes:?} particles");
        res.baselines = random_walk_rows(&sizes, &TIMES, opts.threads)?;
        if let Some(py) = &py {
            let mut f = fipy::sphere_rows(py, &opts.root, opts.quick)?;
            res.baselines.append(&mut f);
            res.advection = fipy::ring_rows(py, &opts.root, opts.quick)?;
        }
        let ring_mesh = if opts.quick { 0.02 } else { 0.005 };
        res.advection.push(otm_ring(
            BallMesh::Uniform { spacing: ring_mesh },
            100,
            opts.threads,
        )?);
        write_csv(&opts.out.join("baselines.csv"), &res.baselines)?;
        write_csv(&opts.out.join("advection.csv"), &res.advection)?;
    } else {
        res.baselines = read_csv(&opts.out.join("baselines.csv"))?;
        res.advection = read_csv(&opts.out.join("advection.csv"))?;
    }
    if wanted("stability") {
        eprintln!("stability sweep");
        res.stability = stability_rows(opts.quick, opts.threads, 8)?;
        write_csv(&opts.out.join("stability.csv"), &res.stability)?;
    } else {
        res.stability = read_csv(&opts.out.join("stability.csv"))?;
    }
    if wanted("peclet") {
        eprintln!("high-Peclet study");
        res.peclet = peclet::rows(
            opts.quick,
            opts.threads,
            py.as_deref().map(|p| (p, opts.root.as_path())),
        )?;
        write_csv(&opts.out.join("peclet.csv"), &res.peclet)?;
    } else {
        res.peclet = read_csv(&opts.out.join("peclet.csv"))?;
    }
    if wanted("matrix") {
        eprintln!("combination matrix (study/combo.rs)");
        let path = opts.out.join("matrix.csv");
        res.matrix = combo::rows(opts.quick, opts.threads, |rows| write_csv(&path, rows))?;
    } else {
        res.matrix = read_csv(&opts.out.join("matrix.csv"))?;
    }
    if wanted("tuning") {
        eprintln!("width schedule values");
        res.tuning = combo::tuning_rows(opts.quick, opts.threads)?;
        write_csv(&opts.out.join("tuning.csv"), &res.tuning)?;
    } else {
        res.tuning = read_csv(&opts.out.join("tuning.csv"))?;
    }
    let md = tables(&res);
    std::fs::write(opts.out.join("study_tables.md"), md)?;
    plot::all(&res, &opts.out)?;
    Ok(res)
}

/// A number for the tables: 3 decimals, or 2 significant digits in exponent form when tiny or
/// huge; "-" when not finite.
fn fmt_g(x: f64) -> String {
    if !x.is_finite() {
        "-".into()
    } else if x != 0.0 && (x.abs() < 1e-3 || x.abs() >= 1e4) {
        format!("{x:.1e}")
    } else {
        format!("{x:.3}")
    }
}
