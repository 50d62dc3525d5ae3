//! SIGINT / SIGTERM from the first instruction of `main`: the handler only notes the signal (an
//! atomic store, async-signal-safe), so that
//! - the headless runner stops after the step in progress, finishes its bag at that state, writes
//!   whole CSV rows and its final CSV, and exits with `128 + signal` (130 for SIGINT, 143 for
//!   SIGTERM, as shells report a process ended by it);
//! - a signal during the node's start-up (before its own handler is installed) no longer kills
//!   the process between the creation of the bag file and its first bytes (a 0-byte MCAP): the
//!   node sees the signal once it runs ([`received`]) and stops at once, finishing the bag.
//!
//! A second signal ends the process at once with `128 + signal` (signal-hook's conditional
//! shutdown, async-signal-safe): a user who presses Ctrl-C twice means it. The handlers are
//! signal-hook's (no `unsafe` here).

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The first signal received (0: none yet).
static RECEIVED: AtomicUsize = AtomicUsize::new(0);
/// Set by the first signal: arms the immediate exit of the second.
static ARMED: AtomicBool = AtomicBool::new(false);

/// Installs the handlers for SIGINT and SIGTERM (replaced later by the node's and replay's own,
/// which [`received`] then bridges).
pub fn install() -> std::io::Result<()> {
    use signal_hook::{consts, flag};
    for signal in [consts::SIGINT, consts::SIGTERM] {
        // In this order (signal-hook runs a signal's actions in registration order): a second
        // signal exits before it reaches the next two; the first notes its number, then arms
        // the exit.
        flag::register_conditional_shutdown(signal, 128 + signal, &ARMED)?;
        flag::register_usize(signal, &RECEIVED, signal as usize)?;
        flag::register(signal, &ARMED)?;
    }
    Ok(())
}

/// The first SIGINT / SIGTERM received since [`install`], if any.
pub fn received() -> Option<i32> {
    match RECEIVED.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s as i32),
    }
}

/// `SIGINT`, `SIGTERM` (or `signal N`).
pub fn name(signal: i32) -> String {
    match signal {
        libc::SIGINT => "SIGINT".to_owned(),
        libc::SIGTERM => "SIGTERM".to_owned(),
        s => format!("signal {s}"),
    }
}

/// A run stopped by a signal: `main` exits with `128 + signal`.
#[derive(Debug, thiserror::Error)]
#[error("interrupted by {}", name(*.0))]
pub struct Interrupted(pub i32);

impl Interrupted {
    /// The exit status a shell shows for a process ended by this signal.
    pub fn exit_code(&self) -> u8 {
        (128 + self.0).clamp(0, 255) as u8
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_are_the_shells() {
        assert_eq!(Interrupted(libc::SIGINT).exit_code(), 130);
        assert_eq!(Interrupted(libc::SIGTERM).exit_code(), 143);
        assert_eq!(
            Interrupted(libc::SIGINT).to_string(),
            "interrupted by SIGINT"
        );
    }
}
