//! Command line of the `otm_sim` binary.
//!
//! ```text
//! otm_sim [--ros-args ...]                         the ROS 2 node on the default scene
//! otm_sim headless --scene F --until T [...]        a scene with no network at all
//! otm_sim study [--quick] [--out docs/]             the speed/accuracy study (docs/accuracy.md)
//! ```

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// otm_sim: advection-diffusion by the Optimal Transportation Meshfree method, as a ROS 2 node.
#[derive(Parser, Debug)]
#[command(name = "otm_sim", version, about)]
pub struct Cli {
    /// What to run.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run a scene with no network at all (studies, benches, CI), through the same solver and
    /// recorder as the node.
    Headless(HeadlessArgs),
    /// Measure the speed/accuracy map and the baselines (docs/accuracy.md).
    Study(StudyArgs),
}

/// Arguments of `otm_sim study`.
#[derive(clap::Args, Debug, Clone)]
pub struct StudyArgs {
    /// A tiny sweep (seconds) instead of the full one (~15 min).
    #[arg(long)]
    pub quick: bool,
    /// Output directory of the CSVs, tables and plots.
    #[arg(long, default_value = "docs")]
    pub out: PathBuf,
    /// Skip the FiPy baseline (no Python venv).
    #[arg(long)]
    pub no_fipy: bool,
    /// Only these knobs (comma-separated: mesh,c,gamma,neighbor_tolerance,rebuild_tolerance,
    /// scheme,preset,baselines,stability).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Threads per solver run.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Only redraw the tables and plots from the CSVs already in --out.
    #[arg(long)]
    pub replot: bool,
}

/// Arguments of `otm_sim headless`.
#[derive(clap::Args, Debug, Clone)]
pub struct HeadlessArgs {
    /// Scene file (YAML, see config/scenes/).
    #[arg(long)]
    pub scene: PathBuf,
    /// End time \[s\] (default: the scene's `end_time`).
    #[arg(long)]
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
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Entry point.
pub fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let cli = Cli::parse_from(&args);
    match cli.command {
        Command::Headless(a) => super::headless::run(&a),
        Command::Study(a) => crate::study::run(&crate::study::Options {
            quick: a.quick,
            out: a.out,
            no_fipy: a.no_fipy,
            knobs: a.only,
            threads: a.threads,
            replot: a.replot,
            root: std::env::current_dir()?,
        })
        .map(|_| ()),
    }
}
