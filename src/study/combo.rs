//! `otm_sim study --only matrix`: the combinations of issue 12 item 3 (`matrix.csv`).
//!
//! Every combination of {point, consistent} integration x {fixed, diffusion} max-ent width x
//! {lumped, floor 0.1} x gamma {1.2, 1.8}, on the three paper meshes and two uniform ones, in
//! three setups:
//! * `free`: the expanding sphere of the study (container radius 7), measured at kappa t = 0.05,
//!   0.2 and 0.5 against the diffusing ball ([`metrics::ball_errors`]);
//! * `walled`: the same ball in a ball container of radius 1.25 (the front reaches the wall by
//!   kappa t ~ 0.01), measured at kappa t = 0.5 against the uniform limit `M / |container|`:
//!   density RMS / max of `m_p / v_p - rho_u` over `rho_u`, and `sum v_p / |container|` as the
//!   volume ratio. The slowest radial mode of the Neumann ball, `j0'(k a) = 0` with `k a = 4.49`,
//!   has decayed to `exp(-kappa k^2 t) = 1.5e-3` of its start by then, far below the errors
//!   measured, so the uniform limit is the exact solution to that accuracy;
//! * `advected`: the free sphere under a rigid rotation (4 rad/s about the axis (1, 2, 3) through
//!   its centre) while it diffuses: the MPs rotated back by the exact rotation are measured as in
//!   `free`. Rotation commutes with diffusion, so the errors must equal `free`'s to round-off.
//!
//! Cost: MP-steps (deterministic) and the wall time of the stepping (one thread; under load).
//! `com` = the MP centre of mass's displacement over R (exact invariant: 0 in free space).

use std::time::Instant;

use anyhow::Result;
use serde::{Deserialize, Serialize};

use super::{COARSE, FINE, MEDIUM, MeshChoice, SEED};
use crate::mesh::{self, BallMesh};
use crate::solver::advection::Advection;
use crate::solver::container::Container;
use crate::solver::exact::DiffusingBall;
use crate::solver::{BetaSchedule, Integration, Scheme, Settings, Setup, Solver, Vector, metrics};

/// Measurement times of the free and advected setups, kappa t \[s\].
pub const TIMES: [f64; 3] = [0.05, 0.2, 0.5];
/// Measurement time of the walled setup \[s\].
pub const WALLED_TIME: f64 = 0.5;
/// Container radius of the walled setup \[m\].
pub const WALLED_RADIUS: f64 = 1.25;

/// One CSV row of `matrix.csv`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MatrixRow {
    /// free, walled or advected.
    pub setup: String,
    /// Mesh name.
    pub mesh: String,
    /// MPs.
    pub points: usize,
    /// point or consistent.
    pub integration: String,
    /// fixed or diffusion.
    pub beta: String,
    /// lumped or floor=F.
    pub scheme: String,
    /// gamma.
    pub gamma: f64,
    /// kappa t \[s\].
    pub t: f64,
    /// Steps from t = 0.
    pub steps: u64,
    /// MP-steps from t = 0.
    pub mp_steps: u64,
    /// Wall time of the stepping from t = 0 \[s\].
    pub wall_s: f64,
    /// Density RMS / peak (walled: over the uniform limit).
    pub density_rms: f64,
    /// Density max / peak (walled: over the uniform limit).
    pub density_max: f64,
    /// Position RMS / sqrt(6 kappa t) (NaN walled).
    pub position_rms: f64,
    /// sum v_p over its exact value (walled: over the container's volume).
    pub volume_ratio: f64,
    /// Centre-of-mass displacement / R.
    pub com: f64,
    /// (M - M0) / M0.
    pub mass_drift: f64,
    /// Smallest det F over the run so far.
    pub min_det_f: f64,
    /// Rejected steps so far.
    pub rejected_steps: u64,
    /// "ok" or the error.
    pub status: String,
}

/// One combination of the matrix.
#[derive(Clone, Copy, Debug)]
pub struct Combo {
    /// Gradient integration.
    pub integration: Integration,
    /// Width schedule.
    pub beta: BetaSchedule,
    /// Velocity scheme.
    pub scheme: Scheme,
    /// gamma.
    pub gamma: f64,
}

impl Combo {
    /// The settings of the combination (everything else the defaults).
    pub fn settings(&self, threads: usize) -> Settings {
        Settings {
            integration: self.integration,
            beta_schedule: self.beta,
            scheme: self.scheme,
            gamma: self.gamma,
            threads,
            ..Settings::default()
        }
    }
    fn names(&self) -> (String, String, String) {
        (
            match self.integration {
                Integration::Point => "point",
                Integration::Consistent => "consistent",
                Integration::Walls => "walls",
            }
            .into(),
            match self.beta {
                BetaSchedule::Fixed => "fixed".into(),
                b if b == BetaSchedule::DIFFUSION => "diffusion".into(),
                BetaSchedule::Diffusion {
                    width,
                    gamma_max,
                    first_dt,
                } => format!("diffusion(c={width},gmax={gamma_max},dt0={first_dt})"),
            },
            super::scheme_name(&self.scheme),
        )
    }
}

/// The 20 combinations measured, the paper's first: point and consistent integration with
/// either width schedule, `walls` with the fixed one; each with or without the floor, gamma 1.8
/// and 1.2.
pub fn combos() -> Vec<Combo> {
    let mut v = Vec::new();
    for integration in [
        Integration::Point,
        Integration::Consistent,
        Integration::Walls,
    ] {
        for beta in [BetaSchedule::Fixed, BetaSchedule::DIFFUSION] {
            if integration == Integration::Walls && beta != BetaSchedule::Fixed {
                // `walls` is `point` in free space and `consistent` once walled: only the
                // fixed width is measured with it (`precise`'s).
                continue;
            }
            for scheme in [Scheme::Lumped, Scheme::LumpedFloor { floor: 0.1 }] {
                for gamma in [1.8, 1.2] {
                    v.push(Combo {
                        integration,
                        beta,
                        scheme,
                        gamma,
                    });
                }
            }
        }
    }
    v
}

/// The meshes of the free setup (quick: coarse only).
pub fn meshes(quick: bool) -> Vec<MeshChoice> {
    if quick {
        return vec![COARSE];
    }
    vec![
        COARSE,
        MEDIUM,
        FINE,
        MeshChoice {
            name: "u0.25",
            kind: BallMesh::Uniform { spacing: 0.25 },
        },
        MeshChoice {
            name: "u0.18",
            kind: BallMesh::Uniform { spacing: 0.18 },
        },
    ]
}

/// Which setup a run is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SetupKind {
    /// Free space.
    Free,
    /// A container of radius [`WALLED_RADIUS`].
    Walled,
    /// Free space, rotating.
    Advected,
}

const AXIS: [f64; 3] = [1.0, 2.0, 3.0];
const OMEGA: f64 = 4.0;

/// Runs one combination on one mesh in one setup.
pub fn run(
    mesh: &MeshChoice,
    combo: &Combo,
    kind: SetupKind,
    threads: usize,
) -> Result<Vec<MatrixRow>> {
    let disc = mesh::ball::<3>(Vector::<3>::zeros(), 1.0, &mesh.kind, SEED)?;
    let initial = disc.points.clone();
    let points = initial.len();
    let axis = Vector::<3>::from(AXIS).normalize();
    let (container, advection) = match kind {
        SetupKind::Walled => (
            Container::Ball {
                center: Vector::<3>::zeros(),
                radius: WALLED_RADIUS,
            },
            Advection::None,
        ),
        SetupKind::Free | SetupKind::Advected => (
            Container::Ball {
                center: Vector::<3>::zeros(),
                radius: super::CONTAINER_RADIUS,
            },
            if kind == SetupKind::Advected {
                Advection::Rigid {
                    angular_velocity: (axis * OMEGA).into(),
                    center: Vector::<3>::zeros(),
                    velocity: Vector::<3>::zeros(),
                }
            } else {
                Advection::None
            },
        ),
    };
    let mut s = Solver::new(Setup {
        discretisation: disc,
        density: 1.0,
        kappa: 1.0,
        container,
        advection,
        settings: combo.settings(threads),
    })?;
    let exact = DiffusingBall::<3>::new(Vector::<3>::zeros(), 1.0, 1.0, 1.0)?;
    let mass: f64 = s.masses().iter().sum();
    let com = |s: &Solver<3>| {
        s.points()
            .iter()
            .zip(s.masses())
            .fold(Vector::<3>::zeros(), |acc, (x, m)| acc + x * *m)
            / mass
    };
    let com0 = com(&s);
    let times: Vec<f64> = match kind {
        SetupKind::Walled => vec![WALLED_TIME],
        _ => TIMES.to_vec(),
    };
    let (ni, nb, ns) = combo.names();
    let setup = match kind {
        SetupKind::Free => "free",
        SetupKind::Walled => "walled",
        SetupKind::Advected => "advected",
    };
    let mut rows = Vec::new();
    let (mut wall, mut mp_steps, mut min_det) = (0.0, 0u64, f64::INFINITY);
    let mut failed: Option<String> = None;
    for t in times {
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
        let nan = f64::NAN;
        let (rms, max, pos, vol, c) = if failed.is_some() {
            (nan, nan, nan, nan, nan)
        } else {
            match kind {
                SetupKind::Walled => {
                    let volume = 4.0 / 3.0 * std::f64::consts::PI * WALLED_RADIUS.powi(3);
                    let rho_u = mass / volume;
                    let (mut acc, mut mx) = (0.0, 0.0f64);
                    for (m, v) in s.masses().iter().zip(s.volumes()) {
                        let e = (m / v - rho_u) / rho_u;
                        acc += m * e * e;
                        mx = mx.max(e.abs());
                    }
                    let sum_v: f64 = s.volumes().iter().sum();
                    (
                        (acc / mass).sqrt(),
                        mx,
                        nan,
                        sum_v / volume,
                        (com(&s) - com0).norm(),
                    )
                }
                SetupKind::Free | SetupKind::Advected => {
                    let back: Vec<Vector<3>> = if kind == SetupKind::Advected {
                        let q = nalgebra::Rotation3::from_axis_angle(
                            &nalgebra::Unit::new_normalize(axis),
                            -OMEGA * s.time(),
                        );
                        s.points().iter().map(|x| q * x).collect()
                    } else {
                        s.points().to_vec()
                    };
                    let e =
                        metrics::ball_errors(&exact, t, &initial, &back, s.masses(), s.volumes());
                    let cm = back
                        .iter()
                        .zip(s.masses())
                        .fold(Vector::<3>::zeros(), |acc, (x, m)| acc + x * *m)
                        / mass;
                    (
                        e.density_rms,
                        e.density_max,
                        e.position_rms,
                        e.volume_ratio,
                        (cm - com0).norm(),
                    )
                }
            }
        };
        let r = s.report();
        rows.push(MatrixRow {
            setup: setup.into(),
            mesh: mesh.name.into(),
            points,
            integration: ni.clone(),
            beta: nb.clone(),
            scheme: ns.clone(),
            gamma: combo.gamma,
            t,
            steps: r.step,
            mp_steps,
            wall_s: wall,
            density_rms: rms,
            density_max: max,
            position_rms: pos,
            volume_ratio: vol,
            com: c,
            mass_drift: r.mass_drift,
            min_det_f: min_det,
            rejected_steps: r.rejected_steps,
            status: failed.clone().unwrap_or_else(|| "ok".into()),
        });
    }
    Ok(rows)
}

/// The whole matrix: every combination on every mesh free, and on the medium mesh (quick: coarse)
/// walled and advected, cheapest meshes first. `progress(rows so far)` is called after each
/// mesh and setup (the study writes the CSV there, so that an interrupted run keeps its rows).
pub fn rows(
    quick: bool,
    threads: usize,
    mut progress: impl FnMut(&[MatrixRow]) -> Result<()>,
) -> Result<Vec<MatrixRow>> {
    let combos = combos();
    let meshes = meshes(quick);
    let side = if quick { COARSE } else { MEDIUM };
    let mut jobs: Vec<(MeshChoice, SetupKind)> = Vec::new();
    for m in meshes.iter().filter(|m| m.name != "fine") {
        jobs.push((*m, SetupKind::Free));
        if m.name == side.name {
            jobs.push((side, SetupKind::Walled));
            jobs.push((side, SetupKind::Advected));
        }
    }
    if let Some(f) = meshes.iter().find(|m| m.name == "fine") {
        jobs.push((*f, SetupKind::Free));
    }
    let combos: Vec<Combo> = if quick {
        combos.into_iter().step_by(5).collect()
    } else {
        combos
    };
    let total = jobs.len() * combos.len();
    let mut out = Vec::new();
    let mut i = 0;
    for (mesh, kind) in jobs {
        for c in &combos {
            i += 1;
            let start = Instant::now();
            let rows = run(&mesh, c, kind, threads)?;
            let at = rows
                .iter()
                .find(|r| (r.t - 0.2).abs() < 1e-12)
                .or(rows.last());
            if let Some(r) = at {
                eprintln!(
                    "[{i}/{total}] matrix {kind:?} {} {} {} {} g{} t={}: rms {:.4} pos {:.4} ({:.1} s)",
                    mesh.name,
                    r.integration,
                    r.beta,
                    r.scheme,
                    r.gamma,
                    r.t,
                    r.density_rms,
                    r.position_rms,
                    start.elapsed().as_secs_f64()
                );
            }
            out.extend(rows);
        }
        progress(&out)?;
    }
    Ok(out)
}

/// `otm_sim study --only tuning` (`tuning.csv`): the schedule's three values one at a time
/// around the study's (c = 1, gamma_max = 8, first_dt = 0.005), on the medium mesh (quick:
/// coarse) with point integration, the floor 0.1 and gamma 1.2, free space.
pub fn tuning_rows(quick: bool, threads: usize) -> Result<Vec<MatrixRow>> {
    let mesh = if quick { COARSE } else { MEDIUM };
    let mut variants = vec![(1.0, 8.0, 0.005)];
    if !quick {
        variants.extend([
            (0.7, 8.0, 0.005),
            (1.4, 8.0, 0.005),
            (2.0, 8.0, 0.005),
            (1.0, 4.0, 0.005),
            (1.0, 16.0, 0.005),
            (1.0, 8.0, 0.001),
            (1.0, 8.0, 0.02),
        ]);
    }
    let mut out = Vec::new();
    for (i, (width, gamma_max, first_dt)) in variants.iter().copied().enumerate() {
        let c = Combo {
            integration: Integration::Point,
            beta: BetaSchedule::Diffusion {
                width,
                gamma_max,
                first_dt,
            },
            scheme: Scheme::LumpedFloor { floor: 0.1 },
            gamma: 1.2,
        };
        let rows = run(&mesh, &c, SetupKind::Free, threads)?;
        if let Some(r) = rows.iter().find(|r| (r.t - 0.2).abs() < 1e-12) {
            eprintln!(
                "[{}/{}] tuning {} c={width} gmax={gamma_max} dt0={first_dt}: rms {:.4} pos {:.4} steps {}",
                i + 1,
                variants.len(),
                mesh.name,
                r.density_rms,
                r.position_rms,
                r.steps
            );
        }
        out.extend(rows);
    }
    Ok(out)
}

/// The markdown table of `tuning.csv` in `study_tables.md`.
pub fn tuning_table(s: &mut String, rows: &[MatrixRow]) {
    use std::fmt::Write as _;
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "\n## Width schedule values (point, floor 0.1, gamma 1.2, {} mesh)\n\nDensity RMS / position RMS (density max) and steps at kappa t = 0.05 / 0.2 / 0.5. From `tuning.csv`.\n\n| schedule | 0.05 | 0.2 | 0.5 | steps to 0.2 |\n|---|---|---|---|---|",
        rows[0].mesh
    );
    let mut keys: Vec<String> = Vec::new();
    for r in rows {
        if !keys.contains(&r.beta) {
            keys.push(r.beta.clone());
        }
    }
    for k in keys {
        let at = |t: f64| rows.iter().find(|r| r.beta == k && (r.t - t).abs() < 1e-12);
        let cell = |t: f64| {
            at(t).map_or("-".to_string(), |r| {
                format!(
                    "{:.4} / {:.4} ({:.3})",
                    r.density_rms, r.position_rms, r.density_max
                )
            })
        };
        let _ = writeln!(
            s,
            "| {k} | {} | {} | {} | {} |",
            cell(0.05),
            cell(0.2),
            cell(0.5),
            at(0.2).map_or("-".into(), |r| r.steps.to_string())
        );
    }
}

/// The markdown table of `study_tables.md`: one line per combination, free-space errors at
/// kappa t = 0.2 per mesh, cost in MP-steps relative to the paper's combination (point, fixed,
/// lumped, gamma 1.8) on the same mesh.
pub fn table(s: &mut String, rows: &[MatrixRow]) {
    use std::fmt::Write as _;
    if rows.is_empty() {
        return;
    }
    let key = |r: &MatrixRow| format!("{} {} {} g{}", r.integration, r.beta, r.scheme, r.gamma);
    let mut keys: Vec<String> = Vec::new();
    for r in rows {
        let k = key(r);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    let mut meshes: Vec<String> = Vec::new();
    for r in rows.iter().filter(|r| r.setup == "free") {
        if !meshes.contains(&r.mesh) {
            meshes.push(r.mesh.clone());
        }
    }
    let find = |setup: &str, mesh: &str, k: &str, t: f64| {
        rows.iter()
            .find(|r| r.setup == setup && r.mesh == mesh && key(r) == k && (r.t - t).abs() < 1e-12)
    };
    let paper = "point fixed lumped g1.8";
    for &t in &TIMES {
        let _ = writeln!(
            s,
            "\n## Combinations, free space, kappa t = {t}\n\nDensity RMS / position RMS (density max in brackets) and MP-steps relative to `{paper}` on the same mesh. From `matrix.csv`.\n"
        );
        let mut head = "| combination |".to_string();
        let mut sep = "|---|".to_string();
        for m in &meshes {
            let _ = write!(head, " {m} |");
            sep.push_str("---|");
        }
        let _ = writeln!(s, "{head}\n{sep}");
        for k in &keys {
            let mut line = format!("| {k} |");
            for m in &meshes {
                let cell = match (find("free", m, k, t), find("free", m, paper, t)) {
                    (Some(r), Some(p)) if r.status == "ok" => format!(
                        " {:.3} / {:.3} ({:.2}) x{:.2} |",
                        r.density_rms,
                        r.position_rms,
                        r.density_max,
                        r.mp_steps as f64 / p.mp_steps.max(1) as f64
                    ),
                    (Some(r), _) => format!(" {} |", r.status),
                    _ => " - |".into(),
                };
                line.push_str(&cell);
            }
            let _ = writeln!(s, "{line}");
        }
    }
    let side: Vec<&MatrixRow> = rows.iter().filter(|r| r.setup != "free").collect();
    if side.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "\n## Combinations with a wall and with advection\n\nwalled: ball in a container of radius {WALLED_RADIUS}, kappa t = {WALLED_TIME}, density RMS / max against the uniform limit M / |container| (over it), volume = sum v_p / |container|. advected: rotating at {OMEGA} rad/s about (1, 2, 3) while diffusing, MPs rotated back, kappa t = 0.2; |d rms| = difference from the free run's density RMS. com = centre-of-mass displacement / R (advected: of the rotated-back MPs).\n\n| combination | mesh | walled rms / max | walled volume | walled MP-steps | walled com | advected rms / pos | advected \\|d rms\\| | advected com | free com (t = 0.5) |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for k in &keys {
        let mesh = side.first().map(|r| r.mesh.clone()).unwrap_or_default();
        let w = find("walled", &mesh, k, WALLED_TIME);
        let a = find("advected", &mesh, k, 0.2);
        let f = find("free", &mesh, k, 0.2);
        let f5 = find("free", &mesh, k, 0.5);
        let g = |x: f64| super::fmt_g(x);
        let _ = writeln!(
            s,
            "| {k} | {mesh} | {} | {} | {} | {} | {} | {} | {} | {} |",
            w.map_or("-".into(), |r| format!(
                "{:.4} / {:.3}",
                r.density_rms, r.density_max
            )),
            w.map_or("-".into(), |r| format!("{:.3}", r.volume_ratio)),
            w.map_or("-".into(), |r| format!("{:.1e}", r.mp_steps as f64)),
            w.map_or("-".into(), |r| g(r.com)),
            a.map_or("-".into(), |r| format!(
                "{:.3} / {:.3}",
                r.density_rms, r.position_rms
            )),
            match (a, f) {
                (Some(a), Some(f)) => g((a.density_rms - f.density_rms).abs()),
                _ => "-".into(),
            },
            a.map_or("-".into(), |r| g(r.com)),
            f5.map_or("-".into(), |r| g(r.com)),
        );
    }
}
