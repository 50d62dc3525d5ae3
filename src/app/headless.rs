//! The headless runner: a scene to an end time with no network, printing the step report as it
//! goes and writing the diagnostics time series and the final MP state as CSV.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};

use crate::config::model::{ParamStore, Physics, Resolved, SimError, resolve};
use crate::config::scene::Scene;
use crate::solver::{AnySolver, StepReport};

/// Arguments of `otm_sim headless`.
#[derive(clap::Args, Debug, Clone)]
pub struct HeadlessArgs {
    /// Scene file (YAML, see config/scenes/).
    #[arg(long)]
    pub scene: PathBuf,
    /// End time in seconds of simulated time (default: the scene's `end_time`).
    #[arg(long, allow_negative_numbers = true)]
    pub until: Option<f64>,
    /// Write the step reports as a CSV time series to this file.
    #[arg(long)]
    pub diagnostics_csv: Option<PathBuf>,
    /// Write the final MP state (x, y, z, density, volume, mass) as CSV to this file.
    #[arg(long)]
    pub final_csv: Option<PathBuf>,
    /// Print a step report line every N steps (0: only the last).
    #[arg(long, default_value_t = 0)]
    pub report_every: u64,
    /// Record a rosbag2 MCAP bag into this directory (as `ros2 bag record -o DIR`).
    #[arg(long)]
    pub bag: Option<PathBuf>,
    /// Simulated time between two recorded snapshots, in seconds (default: end time / 100).
    #[arg(long, allow_negative_numbers = true)]
    pub snapshot_every: Option<f64>,
    /// Split the bag into a new file once the current one holds this many bytes (as
    /// `ros2 bag record --max-bag-size`; default: the `recording.max_bag_size` parameter, 0 = never).
    #[arg(long)]
    pub max_bag_size: Option<u64>,
    /// Split the bag into a new file once the current one spans this many seconds of log time
    /// (as `ros2 bag record --max-bag-duration`; default: the `recording.max_bag_duration`
    /// parameter, 0 = never).
    #[arg(long)]
    pub max_bag_duration: Option<u64>,
    /// When the recording fails (a full disk), go on to the end time without the bag instead of
    /// stopping at once (the exit status still says the recording failed).
    #[arg(long)]
    pub continue_without_bag: bool,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Parameter overrides after `--ros-args` (`-p name:=value`, `--params-file F`), as for the
    /// node (filled from the command line, not by clap).
    #[arg(skip)]
    pub overrides: Vec<crate::config::params_file::ParamOverride>,
}

/// The scene and the physics a headless run starts with: the scene file, then `-p` /
/// `--params-file` through the parameter model exactly as the node resolves them
/// ([`crate::config::model::resolve`]); node-only parameters are checked and have no effect.
/// Undeclared names are refused (a headless run has no later chance to say so).
pub fn prepare(args: &HeadlessArgs) -> Result<(Scene, ParamStore), SimError> {
    let scene = Scene::load(&args.scene)?;
    if args.overrides.iter().any(|o| o.name == "scene") {
        return Err(SimError::Parameter(
            "parameter 'scene': the headless runner takes the scene file from --scene".into(),
        ));
    }
    let Resolved { params, unknown } = resolve(&scene, &args.overrides)?;
    if let Some(name) = unknown.first() {
        return Err(SimError::Parameter(format!(
            "parameter '{name}' is not declared (see the README's parameter list)"
        )));
    }
    Ok((scene, params))
}

/// Column names of the diagnostics CSV, in order (units in brackets).
pub const DIAGNOSTICS_COLUMNS: [&str; 35] = [
    "time [s]",
    "step",
    "dt [s]",
    "dt_limit_diffusive [s]",
    "dt_limit_displacement [s]",
    "dt_limit_advective [s]",
    "dt_limit_wall [s]",
    "dt_limited_by",
    "h_min [m]",
    "kappa [m^2/s]",
    "total_mass [kg]",
    // The mass ledger [kg] (headers without a unit suffix: docs/numerics.md, "Decay and the
    // mass ledger").
    "mass_injected",
    "mass_removed",
    "mass_decayed",
    "mass_drift",
    "mean_density [kg/m^D]",
    "occupied_volume [m^D]",
    "max_node_radius [m]",
    "max_point_radius [m]",
    "second_moment [kg m^2]",
    "min_det_f",
    "newton_iterations_max",
    "newton_iterations_mean",
    "newton_fallbacks",
    "neighborhood_growths",
    "rebuilds",
    "rejected_steps",
    "points_outside",
    "nodes_projected",
    "points_projected",
    "max_spill [m]",
    "spill_ratio",
    "spill_measured",
    "under_resolved",
    "wall_time [s]",
];

fn diagnostics_row(r: &StepReport, wall: f64) -> Vec<String> {
    vec![
        format!("{:e}", r.time),
        r.step.to_string(),
        format!("{:e}", r.dt),
        format!("{:e}", r.dt_limit_diffusive),
        format!("{:e}", r.dt_limit_displacement),
        format!("{:e}", r.dt_limit_advective),
        format!("{:e}", r.dt_limit_wall),
        r.dt_limited_by.as_str().to_string(),
        format!("{:e}", r.h_min),
        format!("{:e}", r.kappa),
        format!("{:e}", r.total_mass),
        format!("{:e}", r.mass_injected),
        format!("{:e}", r.mass_removed),
        format!("{:e}", r.mass_decayed),
        format!("{:e}", r.mass_drift),
        format!("{:e}", r.mean_density),
        format!("{:e}", r.occupied_volume),
        format!("{:e}", r.max_node_radius),
        format!("{:e}", r.max_point_radius),
        format!("{:e}", r.second_moment),
        format!("{:e}", r.min_det_f),
        r.newton_iterations_max.to_string(),
        format!("{:.3}", r.newton_iterations_mean),
        r.newton_fallbacks.to_string(),
        r.neighborhood_growths.to_string(),
        r.rebuilds.to_string(),
        r.rejected_steps.to_string(),
        r.points_outside.to_string(),
        r.nodes_projected.to_string(),
        r.points_projected.to_string(),
        format!("{:e}", r.max_spill),
        format!("{:e}", r.spill_ratio),
        format!("{:e}", r.spill_measured),
        u8::from(r.under_resolved).to_string(),
        format!("{wall:.6}"),
    ]
}

/// One line of the step report for a terminal.
pub fn report_line(r: &StepReport) -> String {
    format!(
        "t={:.5e} step={} dt={:.3e} M={:.12e} rho_mean={:.4e} V={:.4e} r_nodes={:.4} \
         I2={:.4e} detF_min={:.4} newton={}/{:.2} fallbacks={} rebuilds={} rejected={}",
        r.time,
        r.step,
        r.dt,
        r.total_mass,
        r.mean_density,
        r.occupied_volume,
        r.max_node_radius,
        r.second_moment,
        r.min_det_f,
        r.newton_iterations_max,
        r.newton_iterations_mean,
        r.newton_fallbacks,
        r.rebuilds,
        r.rejected_steps
    )
}

/// Writes the MP state as CSV.
pub fn write_state_csv(path: &std::path::Path, solver: &AnySolver) -> Result<()> {
    let snap = solver.snapshot();
    let mut w = csv::Writer::from_path(path)
        .with_context(|| format!("cannot create {}", path.display()))?;
    w.write_record([
        "x [m]",
        "y [m]",
        "z [m]",
        "density [kg/m^D]",
        "volume [m^D]",
        "mass [kg]",
    ])?;
    for i in 0..snap.points.len() {
        let p = snap.points[i];
        w.write_record([
            format!("{:e}", p[0]),
            format!("{:e}", p[1]),
            format!("{:e}", p[2]),
            format!("{:e}", snap.densities[i]),
            format!("{:e}", snap.volumes[i]),
            format!("{:e}", snap.masses[i]),
        ])?;
    }
    w.flush()?;
    Ok(())
}

/// The latest end time a headless run takes \[s\]: at 1e12 s a double still resolves 1.2e-4 s, a
/// few percent of the smallest steps here; at 1e308 every step overflowed a position and the
/// run ended with a misleading "non-finite position".
pub const MAX_UNTIL: f64 = 1e12;

/// When the headless runner records: at the first step end at or after each multiple of the
/// snapshot interval (one snapshot when a step passes several).
#[derive(Debug, Clone, Copy)]
pub struct SnapshotClock {
    every: f64,
    /// The multiple of `every` the next snapshot waits for.
    k: f64,
}

impl SnapshotClock {
    /// A clock for snapshots every `every` seconds (finite, > 0) of simulated time.
    pub fn new(every: f64) -> Self {
        Self { every, k: 1.0 }
    }

    /// Whether a step that ended at `t` takes a snapshot; if so, waits for the next multiple
    /// of the interval after `t`.
    pub fn due(&mut self, t: f64) -> bool {
        if t < self.k * self.every {
            return false;
        }
        // The next multiple after t (k grows by one at least: a multiple rounded below t).
        self.k = ((t / self.every).floor() + 1.0).max(self.k + 1.0);
        while self.k * self.every <= t {
            self.k += 1.0;
        }
        true
    }
}

/// Refuses an output file that cannot be written, before the first step: its directory must exist
/// and the file must be creatable (an existing file is left as it is; one created by the check is
/// removed again). `flag` names the option in the message.
pub fn check_output_file(flag: &str, path: &std::path::Path) -> Result<()> {
    if path.is_dir() {
        bail!("{flag} {}: is a directory, not a file", path.display());
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => std::path::Path::new("."),
    };
    if !parent.is_dir() {
        bail!(
            "{flag} {}: the directory {} does not exist",
            path.display(),
            parent.display()
        );
    }
    let existed = path.exists();
    std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| anyhow::anyhow!("{flag} {}: cannot write: {e}", path.display()))?;
    if !existed {
        let _ = std::fs::remove_file(path);
    }
    Ok(())
}

/// The end time of a run from `--until` or the scene: finite, in `[0, MAX_UNTIL]` s.
fn end_time(args: &HeadlessArgs, scene: &Scene) -> Result<f64> {
    match args.until.or(scene.file.end_time) {
        Some(t) if t.is_nan() || t.is_infinite() => {
            bail!("--until must be a finite number of seconds, got {t}")
        }
        Some(t) if t < 0.0 => bail!("--until must be >= 0 (seconds of simulated time), got {t}"),
        Some(t) if t > MAX_UNTIL => bail!(
            "--until must be <= 1e12 s (beyond, a double no longer resolves a step's time), \
             got {t}"
        ),
        Some(t) => Ok(t),
        None => bail!(
            "{}: no end time: give --until T or the scene's end_time",
            args.scene.display()
        ),
    }
}

/// Why a run ended before its end time.
enum Stop {
    /// SIGINT / SIGTERM.
    Signal(i32),
    /// The recorder failed (the reason).
    Recording(String),
}

/// Runs `otm_sim headless`.
///
/// SIGINT / SIGTERM (see [`super::signals`]) stop it after the step in progress: the bag gets a
/// last snapshot of that step and is finished, the diagnostics CSV holds every completed step,
/// the final CSV is that step's state; a line on stderr says so and the exit status is
/// `128 + signal`. A failed recording (a full disk) stops it at once in the same way (unless
/// `--continue-without-bag`), and the run fails.
pub fn run(args: &HeadlessArgs) -> Result<()> {
    let (scene, params) = prepare(args)?;
    let physics = Physics::from_store(&params);
    let until = end_time(args, &scene)?;
    let every = match args.snapshot_every {
        Some(e) if e.is_finite() && e > 0.0 => e,
        Some(e) => bail!("--snapshot-every must be finite and > 0 (seconds), got {e}"),
        None => (until / 100.0).max(f64::MIN_POSITIVE),
    };
    // Every output is checked before the solver is built and before the first step.
    if let Some(p) = &args.diagnostics_csv {
        check_output_file("--diagnostics-csv", p)?;
    }
    if let Some(p) = &args.final_csv {
        check_output_file("--final-csv", p)?;
    }
    let limits = super::bag_output::BagLimits {
        max_bag_size: args
            .max_bag_size
            .unwrap_or(params.integer("recording.max_bag_size").max(0) as u64),
        max_bag_duration: args
            .max_bag_duration
            .unwrap_or(params.integer("recording.max_bag_duration").max(0) as u64),
    };
    let mut solver = scene.build_with(&physics)?;
    // The CSV's h_min column: the per-node search only this run asks for.
    solver.set_report_node_spacing(args.diagnostics_csv.is_some());
    let mut csv = match &args.diagnostics_csv {
        Some(p) => {
            let mut w = csv::Writer::from_path(p)
                .with_context(|| format!("cannot create {}", p.display()))?;
            w.write_record(DIAGNOSTICS_COLUMNS)?;
            w.write_record(diagnostics_row(solver.report(), 0.0))?;
            Some(w)
        }
        None => None,
    };
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::new(1000);
        b.set_style(
            ProgressStyle::with_template(
                "{bar:40} {percent:>3}% t={msg} [{elapsed_precise} < {eta}]",
            )
            .context("the progress bar's template")?,
        );
        b
    };
    let start = std::time::Instant::now();
    let mut out = std::io::stdout().lock();
    let mut bag = match &args.bag {
        Some(dir) => Some(super::bag_output::HeadlessBag::open(
            dir,
            &physics.accuracy,
            crate::ros::messages::density_smoothed(&params),
            limits,
        )?),
        None => None,
    };
    if let Some(b) = &bag {
        b.snapshot(&solver, 0.0)?;
    }
    let mut snapshots = u64::from(bag.is_some());
    // The step of the last snapshot (0: the initial state).
    let mut snapshot_step = 0;
    let mut stop = None;
    let mut recording_failure = None;
    let mut next_snapshot = SnapshotClock::new(every);
    while solver.time() < until {
        if let Some(signal) = super::signals::received() {
            stop = Some(Stop::Signal(signal));
            break;
        }
        // Every step is the solver's own (only the last one ends on `until`): a snapshot is the
        // state at the first step end at or after each multiple of `every`. Ending steps on
        // the snapshot times instead made the results depend on the sampling (a split step is
        // a different step, and every later step differs; tests/integration/headless.rs,
        // sampling_does_not_change_the_results).
        let r = solver.step_until(until)?.clone();
        if (next_snapshot.due(solver.time()) || solver.time() >= until)
            && let Some(b) = &bag
        {
            b.snapshot(&solver, start.elapsed().as_secs_f64())?;
            snapshots += 1;
            snapshot_step = r.step;
        }
        let wall = start.elapsed().as_secs_f64();
        if let Some(w) = csv.as_mut() {
            w.write_record(diagnostics_row(&r, wall))?;
        }
        if args.report_every > 0 && r.step % args.report_every == 0 {
            bar.suspend(|| writeln!(out, "{}", report_line(&r)))?;
        }
        bar.set_position(((r.time / until.max(f64::MIN_POSITIVE)) * 1000.0) as u64);
        bar.set_message(format!("{:.4e}", r.time));
        if let Some(reason) = bag.as_ref().and_then(|b| b.failure()) {
            if !args.continue_without_bag {
                stop = Some(Stop::Recording(reason));
                break;
            }
            bar.suspend(|| {
                eprintln!(
                    "otm_sim: error: the recording failed at t = {} s (step {}): {reason}; \
                     going on without the bag (--continue-without-bag)",
                    r.time, r.step
                );
            });
            recording_failure = Some(reason);
            if let Some(b) = bag.take() {
                let _ = b.finish();
            }
        }
    }
    bar.finish_and_clear();
    let last = solver.report().clone();
    writeln!(out, "{}", report_line(&last))?;
    // On a signal, the bag ends at the last completed step (as the final CSV).
    if let (Some(Stop::Signal(_)), Some(b)) = (&stop, &bag)
        && last.step != snapshot_step
    {
        b.snapshot(&solver, start.elapsed().as_secs_f64())?;
        snapshots += 1;
    }
    if let Some(mut w) = csv {
        w.flush()
            .with_context(|| "writing the diagnostics CSV".to_owned())?;
    }
    if let Some(p) = &args.final_csv {
        write_state_csv(p, &solver)?;
    }
    let finished = bag.map(|b| b.finish());
    match stop {
        Some(Stop::Signal(signal)) => {
            let bag_text = match &finished {
                Some(Ok(())) => format!("the bag is finished with {snapshots} snapshots"),
                Some(Err(e)) => format!("the bag could not be finished: {e:#}"),
                None => "no bag".to_owned(),
            };
            eprintln!(
                "otm_sim: {} at t = {} s (step {}): stopped after that step; {bag_text}; \
                 the CSVs hold every completed step",
                super::signals::Interrupted(signal),
                last.time,
                last.step
            );
            Err(super::signals::Interrupted(signal).into())
        }
        Some(Stop::Recording(reason)) => bail!(
            "the recording failed at t = {} s (step {}): {reason}; the run stopped there (the \
             bag keeps what was written before the failure; --continue-without-bag goes on)",
            last.time,
            last.step
        ),
        None => {
            if let Some(Err(e)) = finished {
                return Err(e);
            }
            if let Some(reason) = recording_failure {
                bail!("the recording failed: {reason}");
            }
            Ok(())
        }
    }
}
