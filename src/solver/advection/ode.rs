//! The adaptive Dormand-Prince 5(4) integrator for the flow and its Jacobian together.

use crate::solver::types::{Matrix, Vector};
use std::ops::{Add, Mul, Sub};

/// The state of the augmented ODE: a position and the Jacobian of the flow, (x, F).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Augmented<const D: usize>(pub(super) Vector<D>, pub(super) Matrix<D>);

impl<const D: usize> Add for Augmented<D> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Augmented(self.0 + o.0, self.1 + o.1)
    }
}
impl<const D: usize> Sub for Augmented<D> {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Augmented(self.0 - o.0, self.1 - o.1)
    }
}
impl<const D: usize> Mul<f64> for Augmented<D> {
    type Output = Self;
    fn mul(self, s: f64) -> Self {
        Augmented(self.0 * s, self.1 * s)
    }
}

impl<const D: usize> Augmented<D> {
    /// Error norm of the embedded estimate `e` for the step `y -> z`: max over components of
    /// |e_i| / (1 + max(|y_i|, |z_i|)) (mixed absolute / relative, absolute and relative
    /// tolerance equal).
    fn error_ratio(e: &Self, y: &Self, z: &Self) -> f64 {
        let mut m = 0.0_f64;
        let mut acc = |e: f64, y: f64, z: f64| {
            let r = e.abs() / (1.0 + y.abs().max(z.abs()));
            // NaN propagates through max as "not NaN"; keep it.
            m = if r.is_nan() { f64::NAN } else { m.max(r) };
        };
        for i in 0..D {
            acc(e.0[i], y.0[i], z.0[i]);
        }
        for i in 0..D * D {
            acc(e.1[i], y.1[i], z.1[i]);
        }
        m
    }
}

/// Work done by one adaptive integration.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IntegrationStats {
    /// Accepted steps.
    pub accepted: u32,
    /// Rejected steps.
    pub rejected: u32,
    /// Right-hand-side evaluations.
    pub evaluations: u32,
}

/// Hard cap on the steps of one integration; unreachable for a valid field and tolerance (the
/// swirl over a full period at 1e-14 takes a few thousand), it only stops runaway input.
const MAX_STEPS: u32 = 1_000_000;

/// Integrates the autonomous ODE y' = f(y) from 0 to `span` (either sign) by the Dormand-Prince
/// 5(4) pair (Dormand & Prince 1980; coefficients as in Hairer, Norsett & Wanner, Solving ODEs
/// I, Table 5.2), local extrapolation (the 5th-order solution is kept), FSAL, and the standard
/// controller h_new = h min(5, max(0.2, 0.9 err^(-1/5))) with err the tolerance-scaled max norm.
pub(super) fn dopri5<const D: usize>(
    f: impl Fn(&Augmented<D>) -> Augmented<D>,
    y0: Augmented<D>,
    span: f64,
    tol: f64,
) -> (Augmented<D>, IntegrationStats) {
    // The nodes c = (0, 1/5, 3/10, 4/5, 8/9, 1, 1) are not needed: the field is autonomous.
    const A21: f64 = 1.0 / 5.0;
    const A3: [f64; 2] = [3.0 / 40.0, 9.0 / 40.0];
    const A4: [f64; 3] = [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0];
    const A5: [f64; 4] = [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
    ];
    const A6: [f64; 5] = [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
    ];
    // 5th-order weights (also row 7 of A: first same as last).
    const B: [f64; 6] = [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ];
    // B - B* (the embedded 4th-order weights), for the error estimate.
    const E: [f64; 7] = [
        71.0 / 57600.0,
        0.0,
        -71.0 / 16695.0,
        71.0 / 1920.0,
        -17253.0 / 339200.0,
        22.0 / 525.0,
        -1.0 / 40.0,
    ];

    let mut stats = IntegrationStats::default();
    let total = span.abs();
    if total == 0.0 {
        return (y0, stats);
    }
    let dir = span.signum();
    let mut y = y0;
    let mut k1 = f(&y);
    stats.evaluations += 1;
    // Initial step: the local error of a step h is ~ (L h)^5 with L ~ |grad u| ~ 4 pi for the unit
    // swirl; h = 0.05 tol^(1/5) meets the tolerance with margin, the controller does the rest.
    let mut h = (0.05 * tol.powf(0.2)).min(total);
    let mut done = 0.0;
    while stats.accepted + stats.rejected < MAX_STEPS {
        let remaining = total - done;
        let last = h >= remaining;
        if last {
            h = remaining;
        }
        let dt = dir * h;
        let k2 = f(&(y + k1 * (dt * A21)));
        let k3 = f(&(y + (k1 * A3[0] + k2 * A3[1]) * dt));
        let k4 = f(&(y + (k1 * A4[0] + k2 * A4[1] + k3 * A4[2]) * dt));
        let k5 = f(&(y + (k1 * A5[0] + k2 * A5[1] + k3 * A5[2] + k4 * A5[3]) * dt));
        let k6 = f(&(y + (k1 * A6[0] + k2 * A6[1] + k3 * A6[2] + k4 * A6[3] + k5 * A6[4]) * dt));
        let z = y + (k1 * B[0] + k3 * B[2] + k4 * B[3] + k5 * B[4] + k6 * B[5]) * dt;
        let k7 = f(&z);
        stats.evaluations += 6;
        let e = (k1 * E[0] + k3 * E[2] + k4 * E[3] + k5 * E[4] + k6 * E[5] + k7 * E[6]) * dt;
        let err = Augmented::error_ratio(&e, &y, &z) / tol;
        if !err.is_finite() {
            // Non-finite input (or a blow-up): nothing sensible to integrate; hand NaN back.
            let nan = Augmented(Vector::repeat(f64::NAN), Matrix::repeat(f64::NAN));
            return (nan, stats);
        }
        let factor = if err == 0.0 {
            5.0
        } else {
            (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
        };
        if err <= 1.0 {
            stats.accepted += 1;
            y = z;
            k1 = k7;
            if last {
                return (y, stats);
            }
            done += h;
            h *= factor;
        } else {
            stats.rejected += 1;
            h *= factor.min(1.0);
        }
    }
    (y, stats)
}
