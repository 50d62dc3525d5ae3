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
    Headless(super::headless::HeadlessArgs),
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
    /// scheme,preset,baselines,stability,peclet,matrix,tuning). The other sections keep their CSVs in --out.
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Threads per solver run.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Only redraw the tables and plots from the CSVs already in --out.
    #[arg(long)]
    pub replot: bool,
}

/// Entry point.
pub fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    // The node is the default command: `otm_sim [--ros-args ...]`.
    if args.len() == 1 || args[1] == "--ros-args" {
        return crate::ros::launch::run(&args[1..], Some(super::node_recording::tap_for));
    }
    let (ros, rest) = crate::config::ros_args::RosArgs::split(args.iter().skip(1).cloned())?;
    let cli = Cli::parse_from(std::iter::once(args[0].clone()).chain(rest));
    match cli.command {
        Command::Headless(mut a) => {
            // The node's own resolution (files, then `-p`, node prefixes): `-p` means the same.
            let fqn = ros.node_fqn(crate::ros::launch::NODE_NAME);
            a.overrides = ros.resolve_overrides(&fqn, crate::ros::launch::NODE_NAME)?;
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
