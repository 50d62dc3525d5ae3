//! `otm_sim histories`: the time histories the seed paper plots (average MP density and occupied
//! volume, Figs. 5 and 8; maximum node radius, Fig. 2) for the paper's scenes, run headless and
//! written to `docs/` as PNG plots (plotters, bitmap backend) and CSV, with the paper's
//! qualitative claims checked and printed (and written to `<out>/histories/<scene>.md`).
//!
//! Text needs a TrueType font: DejaVu Sans (`/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf`,
//! Debian/Ubuntu package `fonts-dejavu-core`; `--font` picks another file). Without one the plots
//! are drawn without any text (axes, grid and curves only) and a warning says so.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plotters::prelude::*;

use crate::config::scene::Scene;

/// Arguments of `otm_sim histories`.
#[derive(clap::Args, Debug, Clone)]
pub struct HistoriesArgs {
    /// Directory of the scene files.
    #[arg(long, default_value = "config/scenes")]
    pub scenes: PathBuf,
    /// Output directory (PNGs, CSVs and histories.md).
    #[arg(long, default_value = "docs")]
    pub out: PathBuf,
    /// Only these families (hollow_cylinder, bucket, annulus_2d, disc_2d, swirl); default all.
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Multiply every end time by this (e.g. 0.1 for a quick look).
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Samples per run.
    #[arg(long, default_value_t = 200)]
    pub samples: usize,
    /// TrueType font for the text.
    #[arg(
        long,
        default_value = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"
    )]
    pub font: PathBuf,
}

/// One run of a scene at one kappa.
struct Family {
    scene: &'static str,
    title: &'static str,
    kappas: &'static [f64],
    end_time: f64,
    /// Whether the paper claims two regimes (free spreading, then mixing).
    two_regimes: bool,
}

const FAMILIES: [Family; 5] = [
    Family {
        scene: "hollow_cylinder",
        title: "Hollow cylinder (paper Sec. 3.2, Fig. 5)",
        kappas: &[0.0, 0.001, 0.01],
        end_time: 20.0,
        two_regimes: false,
    },
    Family {
        scene: "bucket",
        title: "Bucket (paper Sec. 3.3, Fig. 8)",
        kappas: &[0.005, 0.0075, 0.01],
        end_time: 20.0,
        two_regimes: true,
    },
    Family {
        scene: "annulus_2d",
        title: "2-D annulus",
        kappas: &[0.0, 0.001, 0.01],
        end_time: 20.0,
        two_regimes: false,
    },
    Family {
        scene: "disc_2d",
        title: "2-D disc in a disc",
        kappas: &[0.0, 0.0075],
        end_time: 10.0,
        two_regimes: true,
    },
    Family {
        scene: "swirl",
        title: "Swirl (LeVeque), reversed at T/2",
        kappas: &[0.0],
        end_time: 4.0,
        two_regimes: false,
    },
];

/// A sampled time history.
#[derive(Default)]
struct History {
    kappa: f64,
    t: Vec<f64>,
    density: Vec<f64>,
    volume: Vec<f64>,
    node_radius: Vec<f64>,
    point_radius: Vec<f64>,
    steps: u64,
    points_projected: u64,
    max_spill: f64,
    under_resolved_samples: usize,
    neighborhood_growths: u64,
    newton_fallbacks: u64,
    wall_seconds: f64,
    failure: Option<String>,
}

fn run(scene: &Scene, kappa: f64, end: f64, samples: usize) -> Result<History> {
    let mut sc = scene.clone();
    sc.file.kappa = kappa;
    let mut s = sc.build()?;
    let mut h = History {
        kappa,
        ..Default::default()
    };
    let start = std::time::Instant::now();
    let tick = end / samples as f64;
    let record = |s: &crate::solver::AnySolver, h: &mut History| {
        let r = s.report();
        h.t.push(r.time);
        h.density.push(r.mean_density);
        h.volume.push(r.occupied_volume);
        h.node_radius.push(r.max_node_radius);
        h.point_radius.push(r.max_point_radius);
        h.steps = r.step;
        h.points_projected = r.points_projected;
        h.max_spill = h.max_spill.max(r.max_spill);
        h.under_resolved_samples += usize::from(r.under_resolved);
        h.neighborhood_growths = r.neighborhood_growths;
        h.newton_fallbacks = r.newton_fallbacks;
    };
    record(&s, &mut h);
    for _ in 0..samples {
        // A failed step ends the run, not the command: the history so far is plotted and the
        // failure is written into the summary.
        if let Err(e) = s.advance(tick) {
            h.failure = Some(e.to_string());
            break;
        }
        record(&s, &mut h);
    }
    h.wall_seconds = start.elapsed().as_secs_f64();
    Ok(h)
}

/// Counts of reversals of a monotone trend (`sign` = -1: should not increase) beyond round-off
/// (1e-12 relative), and the largest relative reversal.
fn reversals(v: &[f64], sign: f64) -> (usize, f64) {
    let mut n = 0;
    let mut worst = 0.0_f64;
    for w in v.windows(2) {
        let rel = sign * (w[1] - w[0]) / w[0].abs();
        if rel < -1e-12 {
            n += 1;
            worst = worst.max(-rel);
        }
    }
    (n, worst)
}

/// The paper's claims for one run, one sentence each.
fn claims(f: &Family, h: &History, wall_radius: f64) -> String {
    let mut out = String::new();
    if h.kappa == 0.0 {
        let dens_const = h.density.iter().all(|d| *d == h.density[0]);
        let vol_const = h.volume.iter().all(|v| *v == h.volume[0]);
        let _ = writeln!(
            out,
            "- kappa = 0: average density and occupied volume {} over {} samples \
             (claim: exactly constant for pure advection).",
            if dens_const && vol_const {
                "bitwise constant".to_string()
            } else {
                // A non-rigid field: volumes follow the integrated det F (1 to the tolerance).
                format!(
                    "constant to {:.1e} (density) and {:.1e} (volume) relative, the flow-map \
                     integrator's tolerance (not bitwise: det F of a non-rigid map is integrated)",
                    range(&h.density) / h.density[0],
                    range(&h.volume) / h.volume[0]
                )
            },
            h.t.len()
        );
        return out;
    }
    let (nd, wd) = reversals(&h.density, -1.0);
    let (nv, wv) = reversals(&h.volume, 1.0);
    let _ = writeln!(
        out,
        "- kappa = {}: density {:.4} -> {:.4}, volume {:.4e} -> {:.4e} m^D; density increases in \
         {nd} of {} intervals (largest {:.1e} relative), volume decreases in {nv} (largest \
         {:.1e}) (claim: density decreases and volume increases steadily).",
        h.kappa,
        h.density[0],
        h.density.last().copied().unwrap_or(f64::NAN),
        h.volume[0],
        h.volume.last().copied().unwrap_or(f64::NAN),
        h.t.len() - 1,
        wd,
        wv
    );
    if f.two_regimes {
        // Free spreading ends when the MPs reach the wall; compare the growth rate of the
        // occupied volume before and after.
        let hit = h.point_radius.iter().position(|r| *r >= 0.95 * wall_radius);
        match hit {
            Some(i) if i > 0 && i + 1 < h.t.len() => {
                let rate = |a: usize, b: usize| (h.volume[b] - h.volume[a]) / (h.t[b] - h.t[a]);
                let n = h.t.len() - 1;
                let mid = (i + n) / 2;
                let _ = writeln!(
                    out,
                    "  Two regimes: MPs reach the wall at t = {:.3} s; dV/dt = {:.3e} m^D/s before, \
                     {:.3e} just after (t = {:.3}-{:.3} s), {:.3e} late (t = {:.3}-{:.3} s).",
                    h.t[i],
                    rate(0, i),
                    rate(i, mid),
                    h.t[i],
                    h.t[mid],
                    rate(mid, n),
                    h.t[mid],
                    h.t[n]
                );
            }
            _ => {
                let _ = writeln!(
                    out,
                    "  Two regimes: the MPs did not reach the wall in this run."
                );
            }
        }
    }
    out
}

fn range(v: &[f64]) -> f64 {
    let (lo, hi) = v
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(*x), b.max(*x))
        });
    hi - lo
}

fn write_csv(path: &Path, h: &History) -> Result<()> {
    let mut w = csv::Writer::from_path(path)
        .with_context(|| format!("cannot create {}", path.display()))?;
    w.write_record([
        "time [s]",
        "mean_density [kg/m^D]",
        "occupied_volume [m^D]",
        "max_node_radius [m]",
        "max_point_radius [m]",
    ])?;
    for i in 0..h.t.len() {
        w.write_record([
            format!("{:e}", h.t[i]),
            format!("{:e}", h.density[i]),
            format!("{:e}", h.volume[i]),
            format!("{:e}", h.node_radius[i]),
            format!("{:e}", h.point_radius[i]),
        ])?;
    }
    w.flush()?;
    Ok(())
}

const COLORS: [RGBColor; 4] = [
    RGBColor(0, 0, 0),
    RGBColor(220, 50, 32),
    RGBColor(0, 90, 181),
    RGBColor(0, 150, 60),
];

/// Three panels: average density (log), occupied volume / container volume, max node radius.
fn plot(path: &Path, title: &str, runs: &[History], v_container: f64, text: bool) -> Result<()> {
    let root = BitMapBackend::new(path, (1500, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = if text {
        root.titled(title, ("sans-serif", 22))?
    } else {
        root
    };
    let panels = root.split_evenly((1, 3));
    let t_max = runs
        .iter()
        .flat_map(|h| h.t.last().copied())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    type Get = fn(&History, usize, f64) -> f64;
    let series: [(&str, Get, bool, SeriesLabelPosition); 3] = [
        (
            "average MP density M / sum v_p",
            |h, i, _| h.density[i],
            true,
            SeriesLabelPosition::LowerLeft,
        ),
        (
            "occupied volume sum v_p / container volume",
            |h, i, vc| h.volume[i] / vc,
            false,
            SeriesLabelPosition::UpperLeft,
        ),
        (
            "max node distance from the centre [m]",
            |h, i, _| h.node_radius[i],
            false,
            SeriesLabelPosition::LowerRight,
        ),
    ];
    for (panel, (name, get, log, legend)) in panels.iter().zip(series) {
        let vals: Vec<f64> = runs
            .iter()
            .flat_map(|h| (0..h.t.len()).map(move |i| get(h, i, v_container)))
            .filter(|v| v.is_finite() && *v > 0.0)
            .collect();
        // Axis range from the 1st to the 99th percentile: a run that blows up in its last samples
        // (a single over-expanded MP) must not flatten every other curve; it leaves the frame.
        let mut sorted = vals.clone();
        sorted.sort_by(f64::total_cmp);
        let pick = |q: f64| {
            sorted
                .get(((sorted.len().max(1) - 1) as f64 * q).round() as usize)
                .copied()
                .unwrap_or(1.0)
        };
        let (lo, hi) = (pick(0.01), pick(0.99));
        // A curve flat to rounding (a rigid rotation's max radius) gets a +-1 % frame.
        let (lo, hi) = if hi - lo > 1e-6 * hi.abs() {
            (lo, hi)
        } else {
            (lo * 0.99, hi * 1.01 + 1e-300)
        };
        let mut b = ChartBuilder::on(panel);
        b.margin(12);
        if text {
            b.caption(name, ("sans-serif", 16))
                .x_label_area_size(36)
                .y_label_area_size(64);
        }
        let labels = if text { 6 } else { 0 };
        let style = |h: usize| COLORS[h % COLORS.len()].stroke_width(2);
        macro_rules! draw {
            ($chart:expr) => {{
                let mut chart = $chart;
                chart
                    .configure_mesh()
                    .x_labels(labels)
                    .y_labels(labels)
                    .x_desc(if text { "t [s]" } else { "" })
                    .draw()?;
                for (k, h) in runs.iter().enumerate() {
                    let pts: Vec<(f64, f64)> = (0..h.t.len())
                        .map(|i| (h.t[i], get(h, i, v_container)))
                        .collect();
                    let s = chart.draw_series(LineSeries::new(pts, style(k)))?;
                    if text {
                        s.label(format!("kappa = {}", h.kappa))
                            .legend(move |(x, y)| {
                                PathElement::new(vec![(x, y), (x + 20, y)], style(k))
                            });
                    }
                }
                if text {
                    chart
                        .configure_series_labels()
                        .position(legend)
                        .background_style(WHITE.mix(0.8))
                        .border_style(BLACK)
                        .draw()?;
                }
            }};
        }
        if log {
            draw!(b.build_cartesian_2d(0.0..t_max, (lo * 0.9..hi * 1.1).log_scale())?);
        } else {
            let pad = 0.05 * (hi - lo);
            draw!(b.build_cartesian_2d(0.0..t_max, lo - pad..hi + pad)?);
        }
    }
    root.present()?;
    Ok(())
}

/// Registers the font; false (and a warning) when it cannot be read.
fn load_font(path: &Path) -> bool {
    match std::fs::read(path) {
        Ok(bytes) => {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            match plotters::style::register_font("sans-serif", FontStyle::Normal, bytes) {
                Ok(()) => true,
                Err(_) => {
                    eprintln!(
                        "warning: {} is not a usable font: plots without text",
                        path.display()
                    );
                    false
                }
            }
        }
        Err(e) => {
            eprintln!(
                "warning: no font at {} ({e}): plots without text (install fonts-dejavu-core or \
                 give --font)",
                path.display()
            );
            false
        }
    }
}

/// Runs `otm_sim histories`.
pub fn main(args: &HistoriesArgs) -> Result<()> {
    let text = load_font(&args.font);
    let data = args.out.join("histories");
    std::fs::create_dir_all(&data).with_context(|| format!("cannot create {}", data.display()))?;
    let mut summary = String::from(
        "# Time histories: the paper's claims checked (written by `otm_sim histories`)\n\n",
    );
    for f in FAMILIES.iter() {
        if !args.only.is_empty() && !args.only.iter().any(|o| o == f.scene) {
            continue;
        }
        let scene = Scene::load(args.scenes.join(format!("{}.yaml", f.scene)))?;
        let end = f.end_time * args.time_scale;
        let (v_container, wall_radius) = if scene.file.dimension == 2 {
            let c = scene.container::<2>()?;
            (c.volume(), c.bounding_radius())
        } else {
            let c = scene.container::<3>()?;
            // The bucket's wall radius (not the corner's distance).
            let r = match c {
                crate::solver::container::Container::Cylinder { radius, .. } => radius,
                _ => c.bounding_radius(),
            };
            (c.volume(), r)
        };
        let mut runs = Vec::new();
        let mut part = format!("## {}\n\n", f.title);
        for &kappa in f.kappas {
            eprintln!("{} kappa = {kappa} to t = {end} s ...", f.scene);
            let h = run(&scene, kappa, end, args.samples)?;
            write_csv(&data.join(format!("{}_kappa_{kappa}.csv", f.scene)), &h)?;
            let mut c = claims(f, &h, wall_radius);
            if let Some(e) = &h.failure {
                let _ = writeln!(
                    c,
                    "  **The run stopped at t = {:.3} s**: {e}",
                    h.t.last().copied().unwrap_or(0.0)
                );
            }
            let _ = writeln!(
                part,
                "{c}  ({} steps, {:.0} s wall; MPs put back on the wall: {}, largest move {:.2e} m; \
                 under-resolved samples: {}; shape-function fallbacks: {} widened or grown, {} at \
                 the centroid)",
                h.steps,
                h.wall_seconds,
                h.points_projected,
                h.max_spill,
                h.under_resolved_samples,
                h.neighborhood_growths,
                h.newton_fallbacks
            );
            runs.push(h);
        }
        part.push('\n');
        std::fs::write(data.join(format!("{}.md", f.scene)), &part)?;
        summary.push_str(&part);
        let png = args.out.join(format!("histories_{}.png", f.scene));
        plot(&png, f.title, &runs, v_container, text)?;
        eprintln!("wrote {}", png.display());
    }
    print!("{summary}");
    Ok(())
}
