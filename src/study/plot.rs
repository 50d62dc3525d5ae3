//! PNG plots of the study: error against wall time (log-log), one curve per knob, the Pareto
//! front in black, the baselines in grey. Drawn with `plotters` (bitmap backend); text uses
//! DejaVu Sans loaded at run time from the system fonts (Debian's fonts-dejavu-core). Without
//! that font the plots are drawn without any text (a warning says so); docs/accuracy.md
//! describes the curves either way.

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::prelude::*;

use super::{Results, Row, TIMES, pareto};

const FONT_PATHS: [&str; 2] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Registers DejaVu Sans as "sans-serif"; false when no font file was found.
fn fonts() -> bool {
    static ONCE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ONCE.get_or_init(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        eprintln!(
            "warning: DejaVu Sans not found (apt-get install fonts-dejavu-core); plots have no text"
        );
        false
    })
}

const COLORS: [RGBColor; 10] = [
    RGBColor(0, 0, 139),
    RGBColor(188, 189, 34),
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// All plots of a study into `out`.
pub fn all(res: &Results, out: &Path) -> Result<()> {
    for &t in &TIMES {
        for (name, f) in [
            ("density", (|r: &Row| r.density_rms) as fn(&Row) -> f64),
            ("position", |r: &Row| r.position_rms),
        ] {
            let path = out.join(format!("accuracy_{name}_t{t}.png"));
            one(res, t, name, f, &path)?;
        }
    }
    if !res.peclet.is_empty() {
        peclet(&res.peclet, &out.join("peclet.png"))?;
    }
    Ok(())
}

/// The high-Peclet study: relative L2 error against wall time, one panel per Pe, one curve
/// per method (runs in order of wall time).
pub fn peclet(rows: &[super::peclet::PecletRow], path: &Path) -> Result<()> {
    let text = fonts();
    let mut pes: Vec<f64> = rows.iter().map(|r| r.pe).collect();
    pes.sort_by(f64::total_cmp);
    pes.dedup();
    let methods = [
        ("otm", RGBColor(0, 0, 139)),
        ("fipy_upwind", RGBColor(214, 39, 40)),
        ("fipy_vanleer", RGBColor(255, 127, 14)),
        ("random_walk", RGBColor(44, 160, 44)),
        ("random_walk_oracle", RGBColor(150, 150, 150)),
    ];
    let ok: Vec<&super::peclet::PecletRow> = rows
        .iter()
        .filter(|r| r.status == "ok" && r.wall_s > 0.0 && r.l2 > 0.0 && r.l2.is_finite())
        .collect();
    if ok.is_empty() {
        return Ok(());
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, 0.0_f64, f64::INFINITY, 0.0_f64);
    for r in &ok {
        x0 = x0.min(r.wall_s);
        x1 = x1.max(r.wall_s);
        y0 = y0.min(r.l2);
        y1 = y1.max(r.l2);
    }
    let cols = pes.len().min(3);
    let nrows = pes.len().div_ceil(cols);
    let root =
        BitMapBackend::new(path, (480 * cols as u32, 420 * nrows as u32 + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let body = if text {
        let (top, body) = root.split_vertically(40);
        top.titled(
            "High Peclet: rotating, diffusing disc, one revolution: L2 density error vs wall time (one thread)",
            ("sans-serif", 18),
        )
        .map_err(|e| anyhow!("{e}"))?;
        body
    } else {
        root.clone()
    };
    let panels = body.split_evenly((nrows, cols));
    for (k, pe) in pes.iter().enumerate() {
        let mut b = ChartBuilder::on(&panels[k]);
        b.margin(10);
        if text {
            b.caption(format!("Pe = {pe:.0e}"), ("sans-serif", 18))
                .x_label_area_size(40)
                .y_label_area_size(55);
        }
        let mut chart = b
            .build_cartesian_2d(
                (x0 * 0.7..x1 * 1.4).log_scale(),
                (y0 * 0.7..y1 * 1.5).log_scale(),
            )
            .map_err(|e| anyhow!("{e}"))?;
        {
            let mut mesh = chart.configure_mesh();
            if text {
                mesh.x_desc("wall time [s]")
                    .y_desc("relative L2 error")
                    .label_style(("sans-serif", 13))
                    .x_label_formatter(&|v| format!("{v:.2}"))
                    .y_label_formatter(&|v| format!("{v:.3}"));
            } else {
                mesh.x_labels(0).y_labels(0);
            }
            mesh.draw().map_err(|e| anyhow!("{e}"))?;
        }
        for (m, color) in methods {
            let mut pts: Vec<(f64, f64)> = ok
                .iter()
                .filter(|r| r.pe == *pe && r.method == m)
                .map(|r| (r.wall_s, r.l2))
                .collect();
            if pts.is_empty() {
                continue;
            }
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let style = ShapeStyle::from(&color).stroke_width(2);
            let drawn = chart
                .draw_series(LineSeries::new(pts.clone(), style))
                .map_err(|e| anyhow!("{e}"))?;
            if text && k == 0 {
                drawn
                    .label(m)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            }
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))
                .map_err(|e| anyhow!("{e}"))?;
        }
        if text && k == 0 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerLeft)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .draw()
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

fn one(res: &Results, t: f64, name: &str, f: fn(&Row) -> f64, path: &Path) -> Result<()> {
    let text = fonts();
    let rows: Vec<&Row> = res
        .accuracy
        .iter()
        .filter(|r| r.t == t && r.status == "ok" && f(r).is_finite() && r.wall_s > 0.0)
        .collect();
    if rows.is_empty() {
        return Ok(());
    }
    // (label, points, baseline?)
    type Series = (String, Vec<(f64, f64)>, bool);
    let mut series: Vec<Series> = Vec::new();
    // The mesh knob is two families: the paper's meshes and the uniform ones.
    let key = |r: &Row| -> String {
        match (r.knob.as_str(), r.mesh.starts_with('u')) {
            ("mesh", true) => "mesh (uniform)".into(),
            ("mesh", false) => "mesh (paper)".into(),
            _ => r.knob.clone(),
        }
    };
    let mut knobs: Vec<String> = rows.iter().map(|r| key(r)).collect();
    knobs.dedup();
    let mut seen = Vec::new();
    for k in knobs {
        if seen.contains(&k) {
            continue;
        }
        seen.push(k.clone());
        // In sweep order (increasing knob value), not by wall time, which is noisy.
        let pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| key(r) == k)
            .map(|r| (r.wall_s, f(r)))
            .collect();
        series.push((k, pts, false));
    }
    if name == "density" {
        let mut methods: Vec<String> = res.baselines.iter().map(|b| b.method.clone()).collect();
        methods.sort();
        methods.dedup();
        for m in methods {
            let mut pts: Vec<(f64, f64)> = res
                .baselines
                .iter()
                .filter(|b| b.method == m && b.t == t && b.wall_s > 0.0 && b.density_rms > 0.0)
                .map(|b| (b.wall_s, b.density_rms))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            series.push((m, pts, true));
        }
    }
    let all_pts: Vec<(f64, f64)> = series.iter().flat_map(|s| s.1.iter().copied()).collect();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, 0.0_f64, f64::INFINITY, 0.0_f64);
    for &(x, y) in &all_pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let root = BitMapBackend::new(path, (1100, 750)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let mut b = ChartBuilder::on(&root);
    b.margin(15);
    if text {
        b.caption(
            format!("{name} error vs wall time, expanding sphere, kappa t = {t}"),
            ("sans-serif", 22),
        )
        .x_label_area_size(45)
        .y_label_area_size(70);
    }
    let mut chart = b
        .build_cartesian_2d(
            (x0 * 0.7..x1 * 1.4).log_scale(),
            (y0 * 0.8..y1 * 3.0).log_scale(),
        )
        .map_err(|e| anyhow!("{e}"))?;
    {
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("wall time of the stepping [s], one thread")
                .y_desc(if name == "density" {
                    "density RMS / peak"
                } else {
                    "position RMS / sqrt(6 kappa t)"
                })
                .label_style(("sans-serif", 15))
                .x_label_formatter(&|v| format!("{v:.3}"))
                .y_label_formatter(&|v| format!("{v:.3}"));
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(|e| anyhow!("{e}"))?;
    }
    const MUTED: [RGBColor; 4] = [
        RGBColor(60, 60, 60),
        RGBColor(150, 150, 150),
        RGBColor(150, 100, 50),
        RGBColor(90, 140, 90),
    ];
    let mut nb = 0;
    for (i, (label, pts, grey)) in series.iter().enumerate() {
        let color = if *grey {
            nb += 1;
            MUTED[(nb - 1) % MUTED.len()]
        } else {
            COLORS[i % COLORS.len()]
        };
        let style = ShapeStyle::from(&color).stroke_width(2);
        // Presets and combinations mix meshes: points only, no curve.
        let scattered = label.as_str() == "preset" || label.as_str() == "combo";
        let line: Vec<(f64, f64)> = if scattered { Vec::new() } else { pts.clone() };
        let drawn = chart
            .draw_series(LineSeries::new(line, style))
            .map_err(|e| anyhow!("{e}"))?;
        if text {
            drawn
                .label(label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
        if *grey {
            chart
                .draw_series(
                    pts.iter()
                        .map(|&p| TriangleMarker::new(p, 6, color.filled())),
                )
                .map_err(|e| anyhow!("{e}"))?;
        } else if scattered {
            chart
                .draw_series(pts.iter().map(|&p| Cross::new(p, 6, color.stroke_width(2))))
                .map_err(|e| anyhow!("{e}"))?;
        } else {
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    // Pareto front over the OTM runs.
    let pts: Vec<(f64, f64)> = rows.iter().map(|r| (r.wall_s, f(r))).collect();
    let front: Vec<(f64, f64)> = pareto(&pts).into_iter().map(|i| pts[i]).collect();
    let style = ShapeStyle::from(&BLACK).stroke_width(1);
    let drawn = chart
        .draw_series(LineSeries::new(front.iter().copied(), style))
        .map_err(|e| anyhow!("{e}"))?;
    if text {
        drawn
            .label("Pareto front (OTM)")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    }
    chart
        .draw_series(
            front
                .iter()
                .map(|&p| Circle::new(p, 8, ShapeStyle::from(&BLACK).stroke_width(2))),
        )
        .map_err(|e| anyhow!("{e}"))?;
    if text {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}
