//! The FiPy finite-volume baseline: sets up its venv and runs `tools/study/fipy_baseline.py`.
//!
//! The venv lives in `target/pyenv-study` and is (re)built from `tools/study/requirements-study.txt`
//! when the pins change (a sha256 stamp, as tests/run_all.sh does for target/pyenv). The script
//! prints the FV densities at the cell centres; they are scored here against the same exact
//! solution as the OTM runs, with the same mass-weighted measure (cell mass = rho V).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use sha2::{Digest, Sha256};

use super::{AdvectionRow, BaselineRow, TIMES};
use crate::solver::Vector;
use crate::solver::exact::DiffusingBall;

/// Builds (if needed) the study venv and returns its python.
pub fn ensure_venv(root: &Path) -> Result<PathBuf> {
    let req = root.join("tools/study/requirements-study.txt");
    let venv = root.join("target/pyenv-study");
    let py = venv.join("bin/python");
    let stamp = venv.join(".requirements.sha256");
    let digest =
        Sha256::digest(std::fs::read(&req).with_context(|| format!("reading {}", req.display()))?);
    let want: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    if py.exists() && std::fs::read_to_string(&stamp).ok().as_deref() == Some(want.as_str()) {
        return Ok(py);
    }
    eprintln!("setting up {} from {}", venv.display(), req.display());
    let _ = std::fs::remove_dir_all(&venv);
    let ok = Command::new("python3")
        .args(["-m", "venv"])
        .arg(&venv)
        .status()
        .context("running python3 -m venv")?
        .success();
    if !ok {
        bail!("python3 -m venv {} failed", venv.display());
    }
    let ok = Command::new(venv.join("bin/pip"))
        .args(["install", "-q", "--disable-pip-version-check", "-r"])
        .arg(&req)
        .status()
        .context("running pip")?
        .success();
    if !ok {
        bail!("pip install -r {} failed", req.display());
    }
    std::fs::write(&stamp, want)?;
    Ok(py)
}

fn script(py: &Path, root: &Path, args: &[String]) -> Result<String> {
    let out = Command::new(py)
        .arg(root.join("tools/study/fipy_baseline.py"))
        .args(args)
        // One thread, like every other method of the study.
        .env("OMP_NUM_THREADS", "1")
        .env("OPENBLAS_NUM_THREADS", "1")
        .output()
        .context("running tools/study/fipy_baseline.py")?;
    if !out.status.success() {
        bail!(
            "fipy_baseline.py {} failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(String::from_utf8(out.stdout)?)
}

/// Scores FV densities `(t, wall, x, rho, vol)` against the ball.
fn score(method: &str, size: usize, steps: usize, h: f64, text: &str) -> Result<Vec<BaselineRow>> {
    let exact = DiffusingBall::<3>::new(Vector::<3>::zeros(), 1.0, 1.0, 1.0)?;
    let mut rows = Vec::new();
    for &t in &TIMES {
        let mut wall = 0.0;
        let (mut m, mut s2, mut mx) = (0.0, 0.0, 0.0_f64);
        for line in text.lines().skip(1) {
            let f: Vec<f64> = line
                .split(',')
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect();
            if f.len() != 7 || f[0] != t {
                continue;
            }
            wall = f[1];
            let r = Vector::<3>::new(f[2], f[3], f[4]).norm();
            let e = (f[5] - exact.density(r, t)).abs();
            let mass = f[5].abs() * f[6];
            m += mass;
            s2 += mass * e * e;
            mx = mx.max(e);
        }
        let peak = exact.density(0.0, t);
        rows.push(BaselineRow {
            method: method.into(),
            size,
            steps,
            length: h,
            t,
            wall_s: wall,
            density_rms: (s2 / m).sqrt() / peak,
            density_max: mx / peak,
        });
    }
    Ok(rows)
}

/// FiPy on the diffusing ball: 1-D spherical grids and 3-D Cartesian grids.
pub fn sphere_rows(py: &Path, root: &Path, quick: bool) -> Result<Vec<BaselineRow>> {
    let times = TIMES.map(|t| t.to_string()).join(",");
    let one_d: &[(usize, usize)] = if quick {
        &[(50, 10)]
    } else {
        &[
            (25, 5),
            (50, 10),
            (100, 20),
            (200, 40),
            (400, 80),
            (800, 160),
        ]
    };
    let three_d: &[(usize, usize)] = if quick {
        &[]
    } else {
        &[(16, 5), (24, 10), (32, 20), (48, 40)]
    };
    let mut rows = Vec::new();
    for &(n, steps) in one_d {
        eprintln!("fipy sphere1d {n} cells, {steps} steps");
        let out = script(
            py,
            root,
            &[
                "sphere1d".into(),
                n.to_string(),
                steps.to_string(),
                times.clone(),
            ],
        )?;
        rows.extend(score("fipy_sphere1d", n, steps, 7.0 / n as f64, &out)?);
    }
    for &(n, steps) in three_d {
        eprintln!("fipy sphere3d {n}^3 cells, {steps} steps");
        let out = script(
            py,
            root,
            &[
                "sphere3d".into(),
                n.to_string(),
                steps.to_string(),
                times.clone(),
            ],
        )?;
        rows.extend(score(
            "fipy_sphere3d",
            n * n * n,
            steps,
            8.0 / n as f64,
            &out,
        )?);
    }
    Ok(rows)
}

/// FiPy's implicit upwind on the hollow-cylinder advection.
pub fn ring_rows(py: &Path, root: &Path, quick: bool) -> Result<Vec<AdvectionRow>> {
    let sizes: &[usize] = if quick { &[16] } else { &[32, 64, 96] };
    let mut rows = Vec::new();
    for &n in sizes {
        eprintln!("fipy ring {n}^2 upwind");
        let out = script(py, root, &["ring".into(), n.to_string(), "upwind".into()])?;
        let f: Vec<f64> = out
            .trim()
            .split(',')
            .map(|v| v.parse().unwrap_or(f64::NAN))
            .collect();
        if f.len() != 4 {
            bail!("fipy_baseline.py ring printed {out:?}");
        }
        rows.push(AdvectionRow {
            method: "fipy_upwind".into(),
            size: n * n,
            wall_s: f[0],
            peak: f[1],
            density_rms: f[2],
            position_rms: f64::NAN,
            mass_drift: f[3],
        });
    }
    Ok(rows)
}

/// FiPy on the high-Peclet problem ([`super::peclet`]): one grid, scheme and Courant number,
/// scored on `probes` against the exact densities `exact_rho`.
#[allow(clippy::too_many_arguments)]
pub fn peclet_row(
    py: &Path,
    root: &Path,
    scheme: &str,
    cells: usize,
    cfl: f64,
    pe: f64,
    kappa: f64,
    probes: &super::peclet::Probes,
    exact_rho: &[f64],
) -> Result<super::peclet::PecletRow> {
    use super::peclet::{ARM, END_TIME, OMEGA, RADIUS};
    let args: Vec<String> = [
        "peclet".to_string(),
        cells.to_string(),
        scheme.to_string(),
        format!("{cfl:e}"),
        format!("{kappa:e}"),
        format!("{OMEGA:e}"),
        format!("{END_TIME:e}"),
        format!("{RADIUS:e}"),
        format!("{ARM:e}"),
        format!("{:e}", probes.half_width),
        probes.n.to_string(),
    ]
    .into();
    let out = script(py, root, &args)?;
    let mut lines = out.lines();
    let head: Vec<f64> = lines
        .next()
        .unwrap_or_default()
        .split(',')
        .map(|v| v.parse().unwrap_or(f64::NAN))
        .collect();
    if head.len() != 6 {
        bail!("fipy_baseline.py peclet printed {:?}", out.lines().next());
    }
    let f: Vec<f64> = lines.map(|v| v.parse().unwrap_or(f64::NAN)).collect();
    if f.len() != exact_rho.len() {
        bail!(
            "fipy_baseline.py peclet printed {} probe values, expected {}",
            f.len(),
            exact_rho.len()
        );
    }
    let c = super::peclet::center_at(END_TIME);
    let steps = head[1] as u64;
    Ok(super::peclet::PecletRow {
        pe,
        kappa,
        method: format!("fipy_{scheme}"),
        resolution: format!("{cells}^2 cfl {cfl}"),
        size: cells * cells,
        steps,
        cfl,
        wall_s: head[0],
        work: (cells * cells) as f64 * steps as f64,
        l2: super::peclet::relative_l2(&f, exact_rho),
        own_rms: f64::NAN,
        com: ((head[3] - c[0]).powi(2) + (head[4] - c[1]).powi(2)).sqrt() / RADIUS,
        peak: head[5],
        mass_drift: head[2],
        status: "ok".into(),
    })
}
