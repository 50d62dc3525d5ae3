//! The `otm_sim` binary: the ROS 2 node (default), the headless runner and tools.

fn main() -> std::process::ExitCode {
    otm_sim::app::allocator::tune();
    match otm_sim::app::cli::main() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // One line per cause, no backtrace: the messages name what was wrong.
            eprintln!("otm_sim: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
