//! SIGINT / SIGTERM from the first instruction of `main`: the handler only notes the signal (an
//! atomic store, async-signal-safe), so that
//! - the headless runner stops after the step in progress, finishes its bag at that state, writes
//!   whole CSV rows and its final CSV, and exits with `128 + signal` (130 for SIGINT, 143 for
//!   SIGTERM, as shells report a process ended by it);
//! - a signal during the node's start-up (before its own handler is installed) no longer kills
//!   the process between the creation of the bag file and its first bytes (a 0-byte MCAP): the
//!   node sees the signal once it runs ([`received`]) and stops at once, finishing the bag.
//!
//! A second signal ends the process at once with `128 + signal` (`_exit`, async-signal-safe):
//! a user who presses Ctrl-C twice means it.

use std::sync::atomic::{AtomicI32, Ordering};

static RECEIVED: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(signal: libc::c_int) {
    if RECEIVED.swap(signal, Ordering::SeqCst) != 0 {
        // SAFETY: `_exit` is async-signal-safe (POSIX.1-2008, signal-safety(7)).
        unsafe { libc::_exit(128 + signal) };
    }
}

/// Installs the handler for SIGINT and SIGTERM (replaced later by the node's and replay's own,
/// which [`received`] then bridges).
pub fn install() -> std::io::Result<()> {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed `sigaction` is a valid value (no flags, empty mask); the handler only
        // does async-signal-safe work.
        let rc = unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            libc::sigemptyset(&mut action.sa_mask);
            action.sa_flags = libc::SA_RESTART;
            libc::sigaction(signal, &action, std::ptr::null_mut())
        };
        if rc != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// The first SIGINT / SIGTERM received since [`install`], if any.
pub fn received() -> Option<i32> {
    match RECEIVED.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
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
