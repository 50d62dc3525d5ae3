//! The `otm_sim` binary: the ROS 2 node (default), the headless runner and tools.

fn main() -> std::process::ExitCode {
    // First of all: a SIGINT/SIGTERM from now on is noted, not fatal (see app::signals).
    if let Err(e) = otm_sim::app::signals::install() {
        eprintln!("otm_sim: warning: cannot install the SIGINT/SIGTERM handler: {e}");
    }
    otm_sim::app::allocator::tune();
    match otm_sim::app::cli::main() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => match e.downcast_ref::<otm_sim::app::signals::Interrupted>() {
            // The runner said what it kept; the status is the shell's for that signal.
            Some(i) => std::process::ExitCode::from(i.exit_code()),
            None => {
                // One line, each cause once, no backtrace: the messages name what was wrong.
                eprintln!("otm_sim: error: {}", otm_sim::app::cli::error_text(&e));
                std::process::ExitCode::FAILURE
            }
        },
    }
}
