//! Neighbour sets: which nodes enter the shape functions of each material point.
//!
//! Storage (compressed adjacency, rebuilt from a kiddo k-d tree):
//!
//! ```text
//!   MP -> nodes (CSR)                      node -> slots (transpose, CSR)
//!   offsets: [0, k0, k0+k1, ...]           t_offsets: [0, n0, n0+n1, ...]
//!   nodes:   [a, b, c | d, e | ...]        t_slots:   [s, s', ... | ...]   (ascending slot)
//!            '-- MP 0 -' '- MP 1 -'         slot s indexes nodes[], and the per-slot
//!                                           shape function arrays N\[s\], grad N\[s\]
//! ```
//!
//! The transpose turns the scatter sums of the lumped mass and the flux (eqs. 42, 45) into gathers,
//! one task per node, summed in ascending slot order: results do not depend on the thread count.
//!
//! The cutoff of MP p is the radius where `exp(-beta_p r^2)` falls to `tolerance`:
//! `r_p = h_p sqrt(ln(1 / tolerance) / gamma)`, with `h_p` the distance to the k-th nearest
//! **distinct** node.
//!
//! # Why distinct nodes (clustered nodes)
//!
//! Under diffusion, two nodes that come within about half a spacing of each other attract: the
//! separation of such a pair decays exponentially at a rate of order `kappa / h^2` (measured on
//! the 2-D annulus at kappa = 0.01, h = 0.02 m: 30 /s, from 1e-2 m to 3e-9 m in 0.6 s), and once
//! two nodes coincide their shape functions, hence their velocities, are identical at every MP,
//! so they stay together. This happens in convex containers as well as concave ones (2-D disc at
//! kappa = 0.01: 17 pairs closer than 1e-4 m by t = 3 s). A cluster of `k = D + 1` nearly
//! coincident nodes made the k-th nearest node distance `h_p` the distance to **one point**: the
//! locality `beta = gamma / h_p^2` then saw the rest of the neighbourhood at 3.6 spacings or more
//! (weights `exp(-1.8 * 3.6^2)` ~ 1e-10 of the cluster's), the MP lay outside the hull of what it
//! effectively saw, and Newton failed even at the neighbours' centroid (the StepFailed of the
//! hollow cylinder at t = 7.4-8.4 s and of the annulus at t = 2.2-2.5 s, kappa = 0.01).
//!
//! So `h_p` counts a node only if it is farther than [`DISTINCT_FRACTION`] times its own
//! distance from every nearer node already counted: nodes that the MP cannot tell apart at the
//! scale it sees them count once. Where no two of the k nearest nodes are that close (every
//! mesh that has not clustered: the initial meshes, the accuracy scenes) the result is the plain
//! k-th nearest distance, bitwise.

use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use super::par::{self, Permutation};
use super::types::Vector;

/// Two nodes count as one for the spacing `h_p` when they are closer to each other than this
/// fraction of the farther one's distance from the MP (dimensionless; module doc). Seen from the
/// MP they then differ in weight by `exp(gamma * 2 * 0.05)` ~ 20 % at most: one node to max-ent.
pub const DISTINCT_FRACTION: f64 = 0.05;

/// A k-d tree over node positions.
pub struct NodeTree<const D: usize> {
    tree: ImmutableKdTree<f64, D>,
    positions: Vec<Vector<D>>,
}

impl<const D: usize> NodeTree<D> {
    /// Builds the tree (nodes must be finite).
    pub fn new(nodes: &[Vector<D>]) -> Self {
        let pts: Vec<[f64; D]> = nodes.iter().map(|x| (*x).into()).collect();
        let tree = ImmutableKdTree::new_from_slice(&pts).expect("finite node coordinates");
        Self {
            tree,
            positions: nodes.to_vec(),
        }
    }

    /// The `n` nearest nodes as (squared distance, index), ascending in distance.
    pub fn nearest(&self, x: &Vector<D>, n: usize) -> Vec<(f64, u32)> {
        let q: [f64; D] = (*x).into();
        let n = NonZeroUsize::new(n.max(1)).expect("n >= 1");
        self.tree
            .query(&q)
            .nearest_n::<SquaredEuclidean<f64>>(n)
            .execute()
            .into_iter()
            .map(|r| (r.distance, r.item))
            .collect()
    }

    /// The spacing `h_p` of a point: distance to its `k`-th nearest distinct node (module doc;
    /// [`DISTINCT_FRACTION`]), or to the farthest distinct node if there are fewer than `k`.
    pub fn kth_distinct_distance(&self, x: &Vector<D>, k: usize) -> f64 {
        let count = self.positions.len();
        let mut n = k.max(1).min(count);
        loop {
            let near = self.nearest(x, n);
            match kth_distinct(&self.positions, &near, k) {
                Ok(h2) => return h2.sqrt(),
                Err(h2) if n >= count => return h2.sqrt(),
                Err(_) => n = (2 * n).min(count),
            }
        }
    }

    /// The two smallest squared distances from `x` to the nodes within `radius` of it (closed
    /// ball), ascending, when there are at least two such nodes: then they are those of the two
    /// nearest nodes, the values [`Self::nearest_sq`]`(x, 2)` gives (one distance function).
    pub fn two_nearest_within(&self, x: &Vector<D>, radius: f64) -> Option<(f64, f64)> {
        let q: [f64; D] = (*x).into();
        let (mut first, mut second) = (f64::INFINITY, f64::INFINITY);
        let mut count = 0usize;
        self.tree
            .query(&q)
            .within::<SquaredEuclidean<f64>>(radius * radius)
            .unsorted()
            .visit(|r| {
                count += 1;
                let d = r.distance;
                if d < first {
                    second = first;
                    first = d;
                } else if d < second {
                    second = d;
                }
            });
        (count >= 2).then_some((first, second))
    }

    /// Indices of the nodes within `radius` of `x` (closed ball), ascending.
    pub fn within(&self, x: &Vector<D>, radius: f64) -> Vec<u32> {
        let mut v = Vec::new();
        self.within_into(x, radius, &mut v);
        v
    }

    /// [`Self::within`] appended to `out` (no allocation once `out` has grown; the appended
    /// part ascending).
    pub fn within_into(&self, x: &Vector<D>, radius: f64, out: &mut Vec<u32>) {
        let q: [f64; D] = (*x).into();
        let start = out.len();
        // kiddo's SquaredEuclidean takes the squared radius; visit() streams the hits without
        // materialising a result vector.
        self.tree
            .query(&q)
            .within::<SquaredEuclidean<f64>>(radius * radius)
            .unsorted()
            .visit(|r| out.push(r.item));
        sort_indices(&mut out[start..], self.positions.len());
    }

    /// [`Self::within`], but at most the `cap` nearest of those nodes (ascending indices): the
    /// neighbourhood of a widened support (`step/fallback.rs`), whose radius can take in the
    /// whole mesh.
    pub fn within_capped(&self, x: &Vector<D>, radius: f64, cap: usize) -> Vec<u32> {
        let list = self.within(x, radius);
        if list.len() <= cap {
            return list;
        }
        let mut near: Vec<u32> = self
            .nearest(x, cap)
            .into_iter()
            .filter(|&(d2, _)| d2 <= radius * radius)
            .map(|(_, a)| a)
            .collect();
        near.sort_unstable();
        near
    }

    /// Squared distances to the `n` nearest nodes, ascending.
    pub fn nearest_sq(&self, x: &Vector<D>, n: usize) -> Vec<f64> {
        let q: [f64; D] = (*x).into();
        let n = NonZeroUsize::new(n.max(1)).expect("n >= 1");
        self.tree
            .query(&q)
            .nearest_n::<SquaredEuclidean<f64>>(n)
            .execute()
            .into_iter()
            .map(|r| r.distance)
            .collect()
    }
}

/// The cutoff radius factor `r / h = sqrt(ln(1 / tolerance) / gamma)`.
pub fn cutoff_factor(gamma: f64, tolerance: f64) -> f64 {
    ((1.0 / tolerance).ln() / gamma).sqrt()
}

/// MP -> node adjacency, and its transpose built when first asked for
/// ([`Adjacency::transpose`]: only the consistent integration and the nodal-average volume
/// update read it; a step that rewrites the lists (a rebuild, a widened neighbourhood) does not
/// pay for it otherwise).
#[derive(Clone, Debug, Default)]
pub struct Adjacency {
    /// `offsets[p]..offsets[p + 1]` are MP p's slots.
    pub offsets: Vec<usize>,
    /// Node index of each slot.
    pub nodes: Vec<u32>,
    /// Number of nodes the indices refer to.
    node_count: usize,
    transpose: std::sync::OnceLock<Transpose>,
}

/// The node -> MP side of an [`Adjacency`].
#[derive(Clone, Debug)]
pub struct Transpose {
    /// MP index of each slot.
    pub slot_point: Vec<u32>,
    /// `t_offsets[a]..t_offsets[a + 1]` index `t_slots`: node a's slots.
    pub t_offsets: Vec<usize>,
    /// Slots of each node, ascending.
    pub t_slots: Vec<u32>,
    /// Where each slot stands in `t_slots` (the inverse permutation: `t_slots[t_position[s]] = s`),
    /// so that a pass in MP order can write per-slot values straight into node order.
    pub t_position: Permutation,
}

impl Adjacency {
    /// Builds from per-MP neighbour lists (each ascending).
    pub fn from_lists(lists: Vec<Vec<u32>>, node_count: usize) -> Self {
        let mut offsets = Vec::with_capacity(lists.len() + 1);
        offsets.push(0);
        let total: usize = lists.iter().map(Vec::len).sum();
        let mut nodes = Vec::with_capacity(total);
        for l in lists {
            nodes.extend(l);
            offsets.push(nodes.len());
        }
        Self::from_csr(offsets, nodes, node_count)
    }

    /// Builds from the MP -> node CSR arrays (each MP's nodes ascending).
    fn from_csr(offsets: Vec<usize>, nodes: Vec<u32>, node_count: usize) -> Self {
        assert!(
            u32::try_from(nodes.len()).is_ok(),
            "slot indices fit in u32"
        );
        debug_assert!(nodes.iter().all(|&a| (a as usize) < node_count));
        Self {
            offsets,
            nodes,
            node_count,
            transpose: std::sync::OnceLock::new(),
        }
    }

    /// The transpose, built on the first call (call it outside parallel tasks: the build is
    /// itself parallel).
    pub fn transpose(&self) -> &Transpose {
        self.transpose
            .get_or_init(|| Transpose::of(&self.offsets, &self.nodes, self.node_count))
    }
}

impl Transpose {
    /// A counting sort of the slots by node, stable (slots come out ascending within each
    /// node), in parallel over blocks of slots: each block counts its nodes, the per-node start
    /// of every block follows from the counts of the blocks before it, and each block then
    /// writes its own slots there. The result does not depend on the blocking (nor on the
    /// thread count): it is the serial counting sort's, element for element.
    fn of(offsets: &[usize], nodes: &[u32], node_count: usize) -> Self {
        let total = nodes.len();
        let mut slot_point = Vec::with_capacity(total);
        for p in 0..offsets.len().saturating_sub(1) {
            slot_point.extend(std::iter::repeat_n(p as u32, offsets[p + 1] - offsets[p]));
        }
        let block = total.div_ceil(TRANSPOSE_BLOCKS).max(TRANSPOSE_MIN_BLOCK);
        // Per block: how many of its slots each node has.
        let mut starts: Vec<Vec<u32>> = nodes
            .par_chunks(block)
            .map(|c| {
                let mut count = vec![0u32; node_count];
                for &a in c {
                    count[a as usize] += 1;
                }
                count
            })
            .collect();
        // Node a's range in t_slots, and within it where each block's slots start.
        let mut t_offsets = vec![0usize; node_count + 1];
        let mut at = 0usize;
        for a in 0..node_count {
            t_offsets[a] = at;
            for b in starts.iter_mut() {
                let n = b[a] as usize;
                b[a] = at as u32;
                at += n;
            }
        }
        t_offsets[node_count] = at;
        let mut t_position = vec![0u32; total];
        nodes
            .par_chunks(block)
            .zip(t_position.par_chunks_mut(block))
            .zip(starts.par_iter_mut())
            .for_each(|((c, pos), fill)| {
                for (i, &a) in c.iter().enumerate() {
                    let at = fill[a as usize];
                    fill[a as usize] += 1;
                    pos[i] = at;
                }
            });
        // The positions handed out (the blocks' disjoint ranges of each node's range) are
        // distinct and below `total`: a permutation, whose inverse is t_slots.
        let t_position =
            Permutation::new(t_position).expect("the counting sort hands out each position once");
        let mut t_slots = vec![0u32; total];
        let bounds: Vec<usize> = (0..total.div_ceil(block))
            .map(|j| j * block)
            .chain([total])
            .collect();
        par::scatter(&mut t_slots, &t_position, &bounds, |_, slot| slot as u32);
        Self {
            slot_point,
            t_offsets,
            t_slots,
            t_position,
        }
    }
}

impl Adjacency {
    /// The same adjacency with the lists of some MPs replaced (`replaced` ascending in MP, each
    /// list ascending); the other MPs keep theirs, slot for slot in the same order.
    pub fn with_replaced(&self, replaced: &[(usize, Vec<u32>)], node_count: usize) -> Self {
        let m = self.point_count();
        let added: usize = replaced.iter().map(|(_, l)| l.len()).sum();
        let removed: usize = replaced.iter().map(|(p, _)| self.of(*p).len()).sum();
        let total = self.nodes.len() + added - removed;
        let mut offsets = Vec::with_capacity(m + 1);
        offsets.push(0);
        let mut nodes = Vec::with_capacity(total);
        let mut next = replaced.iter().peekable();
        for p in 0..m {
            let list = match next.peek() {
                Some((q, l)) if *q == p => {
                    next.next();
                    &l[..]
                }
                _ => self.of(p),
            };
            nodes.extend_from_slice(list);
            offsets.push(nodes.len());
        }
        Self::from_csr(offsets, nodes, node_count)
    }

    /// Number of MPs.
    pub fn point_count(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// MP p's neighbour nodes.
    pub fn of(&self, p: usize) -> &[u32] {
        &self.nodes[self.offsets[p]..self.offsets[p + 1]]
    }

    /// Largest neighbourhood size.
    pub fn max_size(&self) -> usize {
        (0..self.point_count())
            .map(|p| self.offsets[p + 1] - self.offsets[p])
            .max()
            .unwrap_or(0)
    }
}

/// Sorts distinct node indices (`< node_count`) ascending: through a bitmap of the nodes where
/// it is short against the list (one bit set per index, then the set bits in order: the
/// ascending list, as a sort gives it), by `sort_unstable` otherwise. The sort was 1.8 % of a
/// bucket step's samples; with the bitmap (K = 77 of 724 nodes: 12 words) the bucket's
/// neighbour stage to t = 10 takes 0.25 s instead of 0.27 s. At 1e5 MPs (19,238 nodes, K = 47)
/// the sort stays: 301 words per list measured no faster there.
fn sort_indices(v: &mut [u32], node_count: usize) {
    let words = node_count.div_ceil(64);
    if v.len() < 16 || words > BITMAP_WORDS_PER_INDEX * v.len() {
        v.sort_unstable();
        return;
    }
    BITMAP.with_borrow_mut(|bits| {
        if bits.len() < words {
            bits.resize(words, 0);
        }
        for &a in v.iter() {
            bits[(a >> 6) as usize] |= 1u64 << (a & 63);
        }
        let mut i = 0;
        for (w, word) in bits[..words].iter_mut().enumerate() {
            let mut x = std::mem::take(word);
            while x != 0 {
                v[i] = (w * 64) as u32 + x.trailing_zeros();
                i += 1;
                x &= x - 1;
            }
        }
        assert_eq!(i, v.len(), "node indices are distinct");
    });
}

/// [`sort_indices`] takes the bitmap while it has at most this many words per index sorted.
const BITMAP_WORDS_PER_INDEX: usize = 2;

thread_local! {
    /// [`sort_indices`]'s bitmap, all zeros between calls (one per worker thread).
    static BITMAP: std::cell::RefCell<Vec<u64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Whether two nodes at squared distances `da2 <= db2` from the MP, `ab2` apart, count as one
/// ([`DISTINCT_FRACTION`]).
#[inline]
fn same_node(ab2: f64, db2: f64) -> bool {
    ab2 <= DISTINCT_FRACTION * DISTINCT_FRACTION * db2
}

/// Greedy distinct count over candidates sorted by (squared distance, index): `Ok` with the
/// squared distance of the `k`-th distinct one, or `Err` with that of the farthest distinct one
/// when there are fewer than `k`.
fn kth_distinct<const D: usize>(
    nodes: &[Vector<D>],
    sorted: &[(f64, u32)],
    k: usize,
) -> Result<f64, f64> {
    let k = k.max(1);
    // The chosen nodes' positions: on the stack for the spacing's k = D + 1 (this runs for
    // every MP of a clustered neighbourhood, every step).
    let mut small = [Vector::<D>::zeros(); SMALL_K];
    let mut large: Vec<Vector<D>> = Vec::new();
    let mut count = 0;
    let mut last = 0.0;
    for &(d2, a) in sorted {
        let xa = nodes[a as usize];
        let chosen = if k <= SMALL_K {
            &small[..count]
        } else {
            &large[..]
        };
        if chosen
            .iter()
            .all(|xb| !same_node((xa - xb).norm_squared(), d2))
        {
            if k <= SMALL_K {
                small[count] = xa;
            } else {
                large.push(xa);
            }
            count += 1;
            last = d2;
            if count == k {
                return Ok(d2);
            }
        }
    }
    Err(last)
}

/// Largest `k` for which [`kth_smallest`] keeps the `k` smallest values in a small sorted array
/// (the spacing uses `k = D + 1`); larger `k` select in a copy.
const SMALL_K: usize = 8;

/// The `k`-th smallest of `v` (`1 <= k <= min(v.len(), SMALL_K)`) in the order of
/// `f64::total_cmp`: the value `select_nth_unstable_by(k - 1, f64::total_cmp)` gives, bit for bit
/// (that order is total, so its rank `k - 1` element is one bit pattern), without permuting `v`.
/// One pass keeping the `k` smallest sorted: ~K comparisons for K values instead of the
/// quickselect's partitions (15 % of a bucket step's instructions with K = 77).
fn kth_smallest(v: &[f64], k: usize) -> f64 {
    assert!((1..=SMALL_K).contains(&k) && k <= v.len());
    // `f64::total_cmp` is the order of these integer keys (its own definition); the map is its
    // own inverse.
    let key = |x: u64| {
        let b = x as i64;
        b ^ ((((b >> 63) as u64) >> 1) as i64)
    };
    let mut best = [0i64; SMALL_K];
    // The first k values, sorted by insertion.
    for (len, &x) in v[..k].iter().enumerate() {
        let kx = key(x.to_bits());
        let mut i = len;
        while i > 0 && kx < best[i - 1] {
            best[i] = best[i - 1];
            i -= 1;
        }
        best[i] = kx;
    }
    // The rest: most values are not below the k-th smallest so far (one compare each).
    let mut threshold = best[k - 1];
    for &x in &v[k..] {
        let kx = key(x.to_bits());
        if kx >= threshold {
            continue;
        }
        let mut i = k - 1;
        while i > 0 && kx < best[i - 1] {
            best[i] = best[i - 1];
            i -= 1;
        }
        best[i] = kx;
        threshold = best[k - 1];
    }
    f64::from_bits(key(threshold as u64) as u64)
}

/// The local spacing `h_p`: distance from `x` to its `k`-th nearest distinct node among `nbrs`
/// (module doc; the farthest distinct one when there are fewer than `k`), using `buf` as
/// scratch. Equal, bitwise, to the plain k-th nearest distance when no two of the `k` nearest
/// nodes count as one.
///
/// `hint` is a guess of the answer (the MP's spacing a step ago; NaN or 0 for none), and the
/// result is bitwise the same for any hint: the candidates within `HINT_MARGIN` (1.25) times the
/// hint are a prefix of the order `by_distance`, so when they hold the answer (at least `k` of
/// them, and for a clustered neighbourhood `k` distinct ones) it is found among those few;
/// otherwise the hint is dropped. That saves the k-th selection over all 50-300 neighbours and
/// the clustered path's sort (~20 % of a hollow-cylinder step was the spacing).
pub fn kth_distance<const D: usize>(
    x: &Vector<D>,
    nodes: &[Vector<D>],
    nbrs: &[u32],
    k: usize,
    buf: &mut Vec<f64>,
    hint: f64,
) -> f64 {
    buf.clear();
    buf.extend(nbrs.iter().map(|&a| (x - nodes[a as usize]).norm_squared()));
    kth_distance_of(nodes, nbrs, buf, k, hint)
}

/// [`kth_distance`] from the squared distances `d2[i] = |x - x_{nbrs[i]}|^2` already at hand
/// (the shape stage's, gathered once for the spacing and the shape functions), bitwise
/// `(x - x_a).norm_squared()` as [`kth_distance`] forms them.
pub fn kth_distance_of<const D: usize>(
    nodes: &[Vector<D>],
    nbrs: &[u32],
    d2: &[f64],
    k: usize,
    hint: f64,
) -> f64 {
    assert_eq!(d2.len(), nbrs.len(), "one squared distance per neighbour");
    let buf = d2;
    if buf.is_empty() {
        return 0.0;
    }
    let k = k.min(buf.len()).max(1);
    if k <= SMALL_K && hint > 0.0 && hint.is_finite() {
        let within = (HINT_MARGIN * hint) * (HINT_MARGIN * hint);
        // Branch-free (whether a neighbour is near is a coin toss the branch predictor loses):
        // every candidate is written at `near[count]` and kept by counting it. The index is
        // wrapped by a mask, one instruction on the loop's chain (count -> index -> store):
        // while count <= HINT_CAP every write lands at count itself (HINT_MASK >= HINT_CAP),
        // and past the cap the entries are not read.
        let mut near = [(0.0, 0u32); HINT_MASK + 1];
        let mut count = 0;
        for (&a, &d2) in nbrs.iter().zip(buf.iter()) {
            near[count & HINT_MASK] = (d2, a);
            count += usize::from(d2 <= within);
        }
        if (k..=HINT_CAP).contains(&count) {
            let near = &mut near[..count];
            let mut values = [0.0; HINT_CAP];
            for (v, c) in values.iter_mut().zip(near.iter()) {
                *v = c.0;
            }
            // Every candidate at or below the k-th distance is among `near` (kth <= within),
            // in neighbour order: the same k-th value and the same clustered test as below.
            let kth = kth_smallest(&values[..count], k);
            if !clustered(nodes, near.iter().map(|&(d2, a)| (a, d2)), kth) {
                return kth.sqrt();
            }
            near.sort_unstable_by(by_distance);
            if let Ok(d2) = kth_distinct(nodes, near, k) {
                return d2.sqrt();
            }
        }
    }
    let kth = if k <= SMALL_K {
        kth_smallest(buf, k)
    } else {
        let mut copy = buf.to_vec();
        let (_, kth, _) = copy.select_nth_unstable_by(k - 1, f64::total_cmp);
        *kth
    };
    if !clustered(nodes, nbrs.iter().copied().zip(buf.iter().copied()), kth) {
        return kth.sqrt();
    }
    CANDIDATES.with_borrow_mut(|sorted| {
        sorted.clear();
        // First the candidates within twice the k-th distance: those are a prefix of the order
        // (squared distance, index), so where the greedy count finds k distinct nodes among them
        // (sorted) it has the full sort's answer; a cluster holds few nodes that far out, so
        // this sorts a handful instead of selecting among all (bucket: 10 % of a step).
        if kth > 0.0 && kth.is_finite() {
            let within = NEAR_FIRST * kth;
            sorted.extend(
                nbrs.iter()
                    .zip(buf.iter())
                    .filter(|&(_, &d2)| d2 <= within)
                    .map(|(&a, &d2)| (d2, a)),
            );
            if sorted.len() < nbrs.len() {
                sorted.sort_unstable_by(by_distance);
                if let Ok(d2) = kth_distinct(nodes, sorted, k) {
                    return d2.sqrt();
                }
                sorted.clear();
            }
        }
        if sorted.is_empty() {
            sorted.extend(nbrs.iter().zip(buf.iter()).map(|(&a, &d2)| (d2, a)));
        }
        nearest_distinct(nodes, sorted, k).sqrt()
    })
}

/// The order of the clustered path's candidates `(squared distance, node)`: by distance
/// (`f64::total_cmp`), ties by node index. Total, so "the m smallest" is one set and every sort
/// of it is the same list (what makes the prefix shortcuts exact).
fn by_distance(p: &(f64, u32), q: &(f64, u32)) -> std::cmp::Ordering {
    p.0.total_cmp(&q.0).then(p.1.cmp(&q.1))
}

/// The first round of [`kth_distance`]'s clustered path: candidates within this factor of the
/// plain k-th squared distance (twice the distance).
const NEAR_FIRST: f64 = 4.0;

/// [`kth_distance`]: the hint's candidates lie within this factor of the hinted distance.
const HINT_MARGIN: f64 = 1.25;
/// [`kth_distance`]: the most candidates the hint's path takes (on the stack; 31 with a
/// 32-entry array, which the pass writes and the stack frame zeroes for every MP: 32 entries
/// and a mask of 63 were 2-3 % slower on the bucket's shape stage).
const HINT_CAP: usize = 31;
/// [`kth_distance`]: the mask of the hint pass's write index (`2^m - 1 >= HINT_CAP`).
const HINT_MASK: usize = 31;
const _: () = assert!(HINT_MASK >= HINT_CAP && (HINT_MASK + 1).is_power_of_two());

/// Whether the nodes within the k-th squared distance `kth` (`(node, squared distance)` in
/// neighbour order) make a clustered neighbourhood: more than 8 of them, or two that count as
/// one ([`same_node`]). The fast path's test (k = D + 1: at most 6 pairs); only a clustered
/// neighbourhood takes the sorted greedy count.
fn clustered<const D: usize>(
    nodes: &[Vector<D>],
    candidates: impl Iterator<Item = (u32, f64)>,
    kth: f64,
) -> bool {
    // The candidates' squared distances are `(x - x_a).norm_squared()` ([`kth_distance_of`]'s
    // contract), used as they come.
    let mut near = [(0u32, 0.0); 8];
    let mut m = 0;
    for (a, d2) in candidates {
        if d2 <= kth {
            if m == near.len() {
                return true;
            }
            near[m] = (a, d2);
            m += 1;
        }
    }
    for i in 0..m {
        let (ai, di) = near[i];
        let xi = nodes[ai as usize];
        for &(b, db) in &near[i + 1..m] {
            let xb = nodes[b as usize];
            if same_node((xi - xb).norm_squared(), di.max(db)) {
                return true;
            }
        }
    }
    false
}

thread_local! {
    /// Scratch of [`kth_distance`]'s clustered path (one per worker thread).
    static CANDIDATES: std::cell::RefCell<Vec<(f64, u32)>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// [`kth_distinct`] over `candidates` in the order (squared distance, index), without sorting
/// all of them: the greedy count only reads the sorted prefix up to its `k`-th distinct node, so
/// it runs on the `m` smallest (selected, then sorted), `m = 4 k` doubling until the prefix holds
/// `k` distinct nodes or is everything. Bitwise the greedy count over the fully sorted list (the
/// order is total, so the `m` smallest are one set and sort to that list's prefix). Returns the
/// squared distance of the `k`-th distinct node, or of the farthest distinct one.
fn nearest_distinct<const D: usize>(
    nodes: &[Vector<D>],
    candidates: &mut [(f64, u32)],
    k: usize,
) -> f64 {
    let order = by_distance;
    let mut m = (4 * k.max(1)).min(candidates.len());
    loop {
        if m < candidates.len() {
            candidates.select_nth_unstable_by(m - 1, order);
        }
        let prefix = &mut candidates[..m];
        prefix.sort_unstable_by(order);
        match kth_distinct(nodes, prefix, k) {
            Ok(d2) => return d2,
            Err(d2) if m == candidates.len() => return d2,
            Err(_) => m = (2 * m).min(candidates.len()),
        }
    }
}

/// Blocks of slots of the parallel transpose ([`Adjacency::from_csr`]): at most this many (each
/// holds one count per node), of at least [`TRANSPOSE_MIN_BLOCK`] slots.
const TRANSPOSE_BLOCKS: usize = 16;
/// Smallest block of the parallel transpose \[slots\].
const TRANSPOSE_MIN_BLOCK: usize = 16_384;

/// MPs per task of [`build_adjacency`]: large enough that a task's buffers amortise, small
/// enough for load balance (1e5 MPs: ~50 tasks).
const BUILD_CHUNK: usize = 2048;

/// Builds the adjacency of all MPs straight from the tree (in parallel, deterministic):
/// [`build_lists`] followed by [`Adjacency::from_lists`], without one allocation per MP.
pub fn build_adjacency<const D: usize>(
    tree: &NodeTree<D>,
    points: &[Vector<D>],
    k: usize,
    cutoff_factor: f64,
    node_count: usize,
) -> Adjacency {
    // Per chunk of MPs: the concatenated lists and each MP's list length.
    let chunks: Vec<(Vec<u32>, Vec<u32>)> = points
        .par_chunks(BUILD_CHUNK)
        .map(|xs| {
            let mut flat = Vec::with_capacity(xs.len() * 64);
            let mut lens = Vec::with_capacity(xs.len());
            for x in xs {
                let h = tree.kth_distinct_distance(x, k);
                let before = flat.len();
                tree.within_into(x, h * cutoff_factor, &mut flat);
                lens.push((flat.len() - before) as u32);
            }
            (flat, lens)
        })
        .collect();
    let total: usize = chunks.iter().map(|c| c.0.len()).sum();
    let mut offsets = Vec::with_capacity(points.len() + 1);
    offsets.push(0);
    let mut nodes = Vec::with_capacity(total);
    for (flat, lens) in chunks {
        let start = nodes.len();
        nodes.extend_from_slice(&flat);
        let mut end = start;
        for l in lens {
            end += l as usize;
            offsets.push(end);
        }
    }
    Adjacency::from_csr(offsets, nodes, node_count)
}

/// The neighbour lists of the MPs `which` (ascending) from the tree, in parallel: the lists
/// [`build_adjacency`] would give them.
pub fn lists_of<const D: usize>(
    tree: &NodeTree<D>,
    points: &[Vector<D>],
    which: &[usize],
    k: usize,
    cutoff_factor: f64,
) -> Vec<(usize, Vec<u32>)> {
    which
        .par_iter()
        .map(|&p| {
            let x = &points[p];
            let h = tree.kth_distinct_distance(x, k);
            (p, tree.within(x, h * cutoff_factor))
        })
        .collect()
}

/// Builds the neighbour lists of all MPs from the tree (in parallel, deterministic).
///
/// Returns the lists and, per MP, the spacing `h_p` (k-th nearest node distance).
pub fn build_lists<const D: usize>(
    tree: &NodeTree<D>,
    points: &[Vector<D>],
    k: usize,
    cutoff_factor: f64,
) -> (Vec<Vec<u32>>, Vec<f64>) {
    points
        .par_iter()
        .map(|x| {
            let h = tree.kth_distinct_distance(x, k);
            (tree.within(x, h * cutoff_factor), h)
        })
        .unzip()
}

#[cfg(test)]
mod tests;
