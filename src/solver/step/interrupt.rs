//! The interruption check the long stages make between their parallel passes
//! ([`Solver::interrupt_handle`]).

use std::sync::atomic::Ordering;

use crate::solver::Solver;
use crate::solver::error::SolverError;

/// `Err(Interrupted)` once [`Solver::interrupt_handle`] has been set: the step in progress is
/// abandoned before its commit, so the state stays that of the last completed step.
pub(super) fn interruption<const D: usize>(s: &Solver<D>) -> Result<(), SolverError> {
    if s.interrupt.load(Ordering::Relaxed) {
        Err(SolverError::Interrupted {
            step: s.report.step,
            time: s.time,
        })
    } else {
        Ok(())
    }
}
