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
#[command(
    name = "otm_sim",
    version,
    about,
    override_usage = "otm_sim [--ros-args ...]          (no command: the ROS 2 node)\n       \
                      otm_sim <COMMAND> [OPTIONS]",
    after_help = NODE_HELP
)]
pub struct Cli {
    /// What to run.
    #[command(subcommand)]
    pub command: Command,
}

/// What `--help` says of the node, which no subcommand runs.
pub const NODE_HELP: &str = "Without a command, otm_sim runs the ROS 2 node on the default scene: \
    `otm_sim --ros-args -p scene:=FILE -r __node:=NAME --params-file F` (parameters, topics and \
    services in the README). Ctrl-C (SIGINT) or SIGTERM stops it and finishes its bag.";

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

/// An error and its causes on one line, each text once: an error whose message already holds
/// its source's text (thiserror's `{source}`) is not followed by that source again (that printed
/// `No such file or directory (os error 2): No such file or directory (os error 2)`).
pub fn error_text(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// Entry point.
pub fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    // The node is the default command: `otm_sim [--ros-args ...]`.
    if args.len() == 1 || args[1] == "--ros-args" {
        crate::ros::launch::run(&args[1..], Some(super::node_recording::tap_for))?;
        // The recorder's failure (a full disk, an I/O error) was reported on /diagnostics and
        // stderr as it happened; the exit status says it too.
        if let Some(reason) = super::node_recording::failure() {
            anyhow::bail!("the recording failed: {reason}");
        }
        return Ok(());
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
