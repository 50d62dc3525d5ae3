//! The mass ledger: what entered, left and decayed since the initial state, each term summed
//! (compensated, [`Neumaier`]) from the events that cause it, never derived from the others
//! (docs/numerics.md, "Decay and the mass ledger").

/// A compensated running sum (Neumaier's variant of Kahan's): the rounding error of each
/// addition is kept in `compensation` and added back at the end, so the total of `n` terms
/// is within about 2 eps of the exact sum of the terms, whatever `n`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Neumaier {
    sum: f64,
    compensation: f64,
}

impl Neumaier {
    /// Adds `x`.
    pub fn add(&mut self, x: f64) {
        let t = self.sum + x;
        if self.sum.abs() >= x.abs() {
            self.compensation += (self.sum - t) + x;
        } else {
            self.compensation += (x - t) + self.sum;
        }
        self.sum = t;
    }
    /// Adds another compensated sum (both of its parts).
    pub fn add_sum(&mut self, other: &Neumaier) {
        self.add(other.sum);
        self.add(other.compensation);
    }
    /// Subtracts another compensated sum (both of its parts).
    pub fn sub_sum(&mut self, other: &Neumaier) {
        self.add(-other.sum);
        self.add(-other.compensation);
    }
    /// The sum.
    pub fn total(&self) -> f64 {
        self.sum + self.compensation
    }
    /// The compensated sum of `values` in index order (bitwise reproducible).
    pub fn of(values: &[f64]) -> Self {
        let mut s = Self::default();
        for &v in values {
            s.add(v);
        }
        s
    }
}

/// The cumulative mass ledger \[kg\] of a run since its initial state (or its last reset).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Ledger {
    /// `sum_p m_p` of the initial state.
    pub initial: Neumaier,
    /// Mass injected (0: no sources exist yet).
    pub injected: Neumaier,
    /// Mass removed (0: no outlets or absorbing boundaries exist yet).
    pub removed: Neumaier,
    /// Mass decayed: per step, per MP, the mass it lost (`m_p - m_p exp(-lambda dt)`, all of
    /// `m_p` for a retired MP).
    pub decayed: Neumaier,
}

impl Ledger {
    /// The ledger of an initial state with MP masses `masses`.
    pub fn new(masses: &[f64]) -> Self {
        Self {
            initial: Neumaier::of(masses),
            ..Self::default()
        }
    }
    /// `|initial + injected - removed - decayed - present| / (initial + injected)` with the
    /// present masses `masses`, every sum compensated (0 when nothing has changed a mass).
    pub fn residual(&self, masses: &[f64]) -> f64 {
        // Initial minus present first, part by part: exactly 0 when no mass has changed.
        let present = Neumaier::of(masses);
        let mut r = Neumaier::default();
        r.add(self.initial.sum);
        r.add(-present.sum);
        r.add(self.initial.compensation);
        r.add(-present.compensation);
        r.add_sum(&self.injected);
        r.sub_sum(&self.removed);
        r.sub_sum(&self.decayed);
        let mut scale = self.initial;
        scale.add_sum(&self.injected);
        r.total().abs() / scale.total()
    }
}

/// Multiplies every mass by `factor` (`exp(-lambda dt)`, in (0, 1]) in index order and returns
/// the mass lost and the number of MPs retired. A mass that would fall below
/// `f64::MIN_POSITIVE` (subnormal or zero) is retired: set to exactly 0, all of it counted as
/// lost (a retired MP stays in the arrays with mass 0: it carries no nodal mass and no flux).
/// The loss of each MP is `m_p - m_p'`, the mass it actually lost, summed compensated in index
/// order: bitwise independent of the thread count.
pub fn decay(masses: &mut [f64], factor: f64) -> (Neumaier, u64) {
    let mut lost = Neumaier::default();
    let mut retired = 0;
    for m in masses.iter_mut() {
        if *m == 0.0 {
            continue;
        }
        let mut new = *m * factor;
        if new < f64::MIN_POSITIVE {
            new = 0.0;
            retired += 1;
        }
        lost.add(*m - new);
        *m = new;
    }
    (lost, retired)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neumaier_keeps_what_a_plain_sum_loses() {
        // 1 + 1e-16 (x 1e4) - 1: the plain sum loses every small term, the compensated one
        // none of them.
        let mut v = vec![1.0];
        v.extend(std::iter::repeat_n(1e-16, 10_000));
        v.push(-1.0);
        let plain: f64 = v.iter().sum();
        assert_eq!(plain, 0.0);
        let c = Neumaier::of(&v).total();
        assert!((c - 1e-12).abs() <= 1e-12 * 1e-12, "{c:e}");
    }

    #[test]
    fn decay_retires_underflowing_masses_and_counts_all_of_them() {
        let mut m = vec![1.0, 1e-300, 0.0, 2.0];
        let (lost, retired) = decay(&mut m, 1e-10);
        assert_eq!(m, vec![1e-10, 0.0, 0.0, 2e-10]);
        assert_eq!(retired, 1);
        let exact = (1.0 - 1e-10) + 1e-300 + (2.0 - 2e-10);
        assert!((lost.total() - exact).abs() <= 4.0 * f64::EPSILON * exact);
        // The ledger balances: initial - decayed - present.
        let mut l = Ledger::new(&[1.0, 1e-300, 0.0, 2.0]);
        l.decayed.add_sum(&lost);
        assert!(l.residual(&m) <= 1e-15, "{:e}", l.residual(&m));
    }
}
