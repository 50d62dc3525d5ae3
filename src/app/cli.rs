//! Command line of the `otm_sim` binary.
//!
//! ```text
//! otm_sim [--ros-args ...]                         the ROS 2 node on the default scene
//! otm_sim headless --scene F --until T [...]        a scene with no network at all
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
    // The node is the default command: `otm_sim [--ros-args ...]`.
    if args.len() == 1 || args[1] == "--ros-args" {
        return crate::ros::app::run(&args[1..]);
    }
    let cli = Cli::parse_from(&args);
    match cli.command {
        Command::Headless(a) => super::headless::run(&a),
    }
}
