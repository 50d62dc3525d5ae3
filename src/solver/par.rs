//! The one disjoint-write pointer of the core: parallel tasks writing one array at positions a
//! [`Permutation`] hands out, so that no two tasks write the same element. Safe to call: the
//! permutation is checked once, when it is made, and every write is bounds-checked.
//!
//! Used by `neighbors.rs` (the transpose's `t_slots`, the inverse of its `t_position`) and by
//! `step/diffusion.rs` (`consistent_correction`: per-slot values written straight into node
//! order).
#![allow(unsafe_code)]

use rayon::prelude::*;

/// A permutation of `0..len`: every index exactly once (checked by [`Permutation::new`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Permutation(Vec<u32>);

impl Permutation {
    /// `map` if it is a permutation of `0..map.len()`, else None.
    pub fn new(map: Vec<u32>) -> Option<Self> {
        let mut seen = vec![false; map.len()];
        for &i in &map {
            let i = i as usize;
            if i >= seen.len() || seen[i] {
                return None;
            }
            seen[i] = true;
        }
        Some(Self(map))
    }
}

impl std::ops::Deref for Permutation {
    type Target = [u32];
    fn deref(&self) -> &[u32] {
        &self.0
    }
}

/// `out[position[slot]] = value(group, slot)` for every slot, one task per group: group `g` is
/// the slots `bounds[g]..bounds[g + 1]` (ascending bounds from 0 to `position.len()`, which must
/// be `out.len()`). Each element of `out` is written once, by one task.
pub(crate) fn scatter<T: Send>(
    out: &mut [T],
    position: &Permutation,
    bounds: &[usize],
    value: impl Fn(usize, usize) -> T + Sync,
) {
    assert_eq!(out.len(), position.len(), "one output per slot");
    assert!(
        bounds.windows(2).all(|w| w[0] <= w[1]) && bounds.last().is_none_or(|&b| b <= out.len()),
        "group bounds ascending, within the slots"
    );
    let out = Writer(out.as_mut_ptr());
    let out = &out;
    (0..bounds.len().saturating_sub(1))
        .into_par_iter()
        .for_each(|g| {
            for slot in bounds[g]..bounds[g + 1] {
                let i = position[slot] as usize;
                let v = value(g, slot);
                // SAFETY: `position` is a permutation of `0..out.len()` (checked when made, the
                // length asserted above), so `i` is in bounds and every index is written by
                // exactly one slot; each slot belongs to one group (`bounds` ascending, asserted
                // above), hence one task; `out` outlives the loop.
                unsafe { out.0.add(i).write(v) };
            }
        });
}

/// The pointer the tasks of [`scatter`] share.
struct Writer<T>(*mut T);
// SAFETY: shared only by the tasks of `scatter`, which write disjoint elements.
unsafe impl<T: Send> Sync for Writer<T> {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_permutation_is_one() {
        assert!(Permutation::new(vec![2, 0, 1]).is_some());
        assert!(Permutation::new(vec![]).is_some());
        assert!(Permutation::new(vec![0, 0, 1]).is_none());
        assert!(Permutation::new(vec![0, 3, 1]).is_none());
    }

    /// Every slot's value lands at its position, whatever the groups.
    #[test]
    fn scatter_writes_each_slot_at_its_position() {
        let position = Permutation::new(vec![3, 1, 4, 0, 2]).unwrap();
        for bounds in [vec![0, 5], vec![0, 2, 3, 5], vec![0, 1, 2, 3, 4, 5]] {
            let mut out = vec![u32::MAX; 5];
            scatter(&mut out, &position, &bounds, |_, slot| slot as u32 * 10);
            assert_eq!(out, vec![30, 10, 40, 0, 20]);
        }
    }
}
