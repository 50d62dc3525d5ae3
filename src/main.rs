//! The `otm_sim` binary: the ROS 2 node (default), the headless runner and tools.

fn main() -> anyhow::Result<()> {
    otm_sim::app::cli::main()
}
