//! Command line of the `otm_sim` binary.
//!
//! ```text
//! otm_sim [--ros-args ...]                         the ROS 2 node on the default scene
//! otm_sim headless --scene F --until T [...]        a scene with no network at all
//! otm_sim study [--quick] [--out docs/]             the speed/accuracy study (docs/accuracy.md)
//! otm_sim replay BAG [--rate FACTOR] [--loop]      a recorded bag back on DDS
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
    /// Run the paper's scenes and plot their time histories into docs/ (see docs/scenes.md).
    Histories(super::histories::HistoriesArgs),
    /// Measure the speed/accuracy map and the baselines (docs/accuracy.md).
    Study(StudyArgs),
    /// Republish a recorded bag on DDS at the recorded pace (or `--rate` times it).
    Replay(super::replay::ReplayArgs),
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
    /// Record a rosbag2 MCAP bag into this directory (as `ros2 bag record -o DIR`).
    #[arg(long)]
    pub bag: Option<PathBuf>,
    /// Simulated time between two recorded snapshots \[s\] (default: end time / 100).
    #[arg(long)]
    pub snapshot_every: Option<f64>,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Parameter overrides after `--ros-args` (`-p name:=value`, `--params-file F`), as for the
    /// node (filled from the command line, not by clap).
    #[arg(skip)]
    pub overrides: Vec<crate::config::params_file::ParamOverride>,
}

/// Entry point.
pub fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    // The node is the default command: `otm_sim [--ros-args ...]`.
    if args.len() == 1 || args[1] == "--ros-args" {
        return crate::ros::app::run(&args[1..], Some(super::node_recording::tap_for));
    }
    let (ros, rest) = crate::config::ros_args::RosArgs::split(args.iter().skip(1).cloned())?;
    let cli = Cli::parse_from(std::iter::once(args[0].clone()).chain(rest));
    match cli.command {
        Command::Headless(mut a) => {
            a.overrides = crate::config::scene::overrides_for("otm_sim", &ros)?;
            super::headless::run(&a)
        }
        Command::Histories(a) => super::histories::main(&a),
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
        Command::Replay(a) => super::replay::run(&a, &ros),
    }
}
