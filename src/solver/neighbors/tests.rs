//! Tests of `solver/neighbors.rs`.

use super::*;

/// `n` deterministic points scattered over [-1, 1]^3.
fn scattered(n: usize) -> Vec<Vector<3>> {
    (0..n)
        .map(|i| {
            let t = i as f64;
            Vector::<3>::new((t * 0.37).sin(), (t * 0.71).cos(), (t * 0.13).sin())
        })
        .collect()
}

fn brute(nodes: &[Vector<3>], x: &Vector<3>, r: f64) -> Vec<u32> {
    (0..nodes.len() as u32)
        .filter(|&a| (nodes[a as usize] - x).norm_squared() <= r * r)
        .collect()
}

/// Neighbour search against brute force, including nodes placed at 0.9999 r, r and 1.0001 r.
#[test]
fn within_matches_brute_force_at_the_edge() {
    let mut nodes = Vec::new();
    let mut rnd = crate::solver::types::uniform_sequence(12345);
    for _ in 0..2000 {
        nodes.push(Vector::<3>::new(rnd(), rnd(), rnd()));
    }
    let x = Vector::<3>::new(0.1, -0.05, 0.2);
    let r = 0.3;
    let dir = Vector::<3>::new(1.0, 2.0, -0.5).normalize();
    // Multiples of r chosen so that x + f r dir is at distance f r to within one ulp; the
    // brute force decides with the same squared-distance arithmetic as the tree.
    for f in [0.9999, 1.0, 1.0001] {
        nodes.push(x + dir * (f * r));
    }
    let tree = NodeTree::new(&nodes);
    for q in [
        x,
        Vector::<3>::new(-0.7, 0.4, 0.0),
        Vector::<3>::new(0.95, 0.95, 0.95),
    ] {
        assert_eq!(tree.within(&q, r), brute(&nodes, &q, r));
    }
    // Radii whose balls hold a few nodes (sorted) to most of them (the bitmap).
    for r in [0.05, 0.2, 0.6, 1.5, 4.0] {
        assert_eq!(tree.within(&x, r), brute(&nodes, &x, r), "r = {r}");
    }
    let got = tree.within(&x, r);
    let n = nodes.len() as u32;
    assert!(got.contains(&(n - 3)), "0.9999 r must be inside");
    assert!(!got.contains(&(n - 1)), "1.0001 r must be outside");
}

/// The capped search (the fallback's widened neighbourhoods): below the cap it is `within`;
/// above, exactly the `cap` nearest nodes of the ball, indices ascending.
#[test]
fn within_capped_keeps_the_nearest_of_the_ball() {
    let nodes = scattered(4000);
    let tree = NodeTree::new(&nodes);
    let x = Vector::<3>::new(0.1, -0.2, 0.05);
    for r in [0.1, 0.5, 3.0] {
        let all = brute(&nodes, &x, r);
        assert_eq!(tree.within_capped(&x, r, all.len()), all);
        let cap = 100.min(all.len());
        let got = tree.within_capped(&x, r, cap);
        assert_eq!(got.len(), cap);
        assert!(got.windows(2).all(|w| w[0] < w[1]));
        let farthest = got
            .iter()
            .map(|&a| (nodes[a as usize] - x).norm())
            .fold(0.0, f64::max);
        // Every node of the ball left out is at least as far as every node kept.
        assert!(
            all.iter()
                .filter(|a| !got.contains(a))
                .all(|&a| (nodes[a as usize] - x).norm() >= farthest)
        );
    }
}

/// The direct CSR build equals the list build, bitwise, for any chunking of the MPs.
#[test]
fn build_adjacency_matches_lists() {
    let nodes = scattered(3000);
    let points: Vec<Vector<3>> = (0..5000)
        .map(|i| {
            let t = i as f64 + 0.5;
            Vector::<3>::new((t * 0.29).sin(), (t * 0.53).cos(), (t * 0.17).sin()) * 0.8
        })
        .collect();
    let tree = NodeTree::new(&nodes);
    let (lists, _) = build_lists(&tree, &points, 4, 2.77);
    let a = Adjacency::from_lists(lists, nodes.len());
    let b = build_adjacency(&tree, &points, 4, 2.77, nodes.len());
    assert_eq!(a.offsets, b.offsets);
    assert_eq!(a.nodes, b.nodes);
    assert_eq!(a.transpose().slot_point, b.transpose().slot_point);
    assert_eq!(a.transpose().t_offsets, b.transpose().t_offsets);
    assert_eq!(a.transpose().t_slots, b.transpose().t_slots);
}

/// Replacing some MPs' lists (a partial rebuild) gives exactly the adjacency built from the
/// lists with those MPs' lists swapped in, transpose included.
#[test]
fn with_replaced_matches_lists_with_the_replacements() {
    let nodes = scattered(500);
    let points: Vec<Vector<3>> = scattered(800).iter().map(|x| x * 0.7).collect();
    let tree = NodeTree::new(&nodes);
    let (mut lists, _) = build_lists(&tree, &points, 4, 2.77);
    let old = Adjacency::from_lists(lists.clone(), nodes.len());
    let moved: Vec<Vector<3>> = points.iter().map(|x| x * 0.9).collect();
    let which = [0usize, 7, 8, 400, 799];
    let fresh = lists_of(&tree, &moved, &which, 4, 2.77);
    for (p, l) in &fresh {
        assert_ne!(&lists[*p], l, "the test must change MP {p}'s list");
        lists[*p] = l.clone();
    }
    let want = Adjacency::from_lists(lists, nodes.len());
    let got = old.with_replaced(&fresh, nodes.len());
    assert_eq!(got.offsets, want.offsets);
    assert_eq!(got.nodes, want.nodes);
    assert_eq!(got.transpose().slot_point, want.transpose().slot_point);
    assert_eq!(got.transpose().t_offsets, want.transpose().t_offsets);
    assert_eq!(got.transpose().t_slots, want.transpose().t_slots);
    let t = got.transpose();
    for (i, &slot) in t.t_slots.iter().enumerate() {
        assert_eq!(t.t_position[slot as usize] as usize, i);
    }
}

/// The blocked parallel transpose equals the serial counting sort, for sizes of one block
/// and of many.
#[test]
fn transpose_matches_serial_counting_sort() {
    let mut s = 7u64;
    let mut rnd = |n: u32| {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 33) % u64::from(n)) as u32
    };
    for (points, node_count) in [(10usize, 5usize), (3000, 700), (12_000, 2000)] {
        let lists: Vec<Vec<u32>> = (0..points)
            .map(|_| {
                let mut l: Vec<u32> = (0..1 + rnd(60)).map(|_| rnd(node_count as u32)).collect();
                l.sort_unstable();
                l.dedup();
                l
            })
            .collect();
        let nodes: Vec<u32> = lists.iter().flatten().copied().collect();
        let adj = Adjacency::from_lists(lists, node_count);
        let mut want_offsets = vec![0usize; node_count + 1];
        for &a in &nodes {
            want_offsets[a as usize + 1] += 1;
        }
        for a in 0..node_count {
            want_offsets[a + 1] += want_offsets[a];
        }
        let mut fill = want_offsets.clone();
        let mut want_slots = vec![0u32; nodes.len()];
        for (slot, &a) in nodes.iter().enumerate() {
            want_slots[fill[a as usize]] = slot as u32;
            fill[a as usize] += 1;
        }
        let t = adj.transpose();
        assert_eq!(t.t_offsets, want_offsets);
        assert_eq!(t.t_slots, want_slots);
        for (i, &slot) in t.t_slots.iter().enumerate() {
            assert_eq!(t.t_position[slot as usize] as usize, i);
        }
    }
}

#[test]
fn transpose_is_consistent() {
    let lists = vec![vec![0, 2, 3], vec![1, 2], vec![0, 3]];
    let adj = Adjacency::from_lists(lists, 4);
    let t = adj.transpose();
    for a in 0..4 {
        for &s in &t.t_slots[t.t_offsets[a]..t.t_offsets[a + 1]] {
            assert_eq!(adj.nodes[s as usize] as usize, a);
        }
    }
    assert_eq!(t.t_slots.len(), adj.nodes.len());
    assert_eq!(t.slot_point, vec![0, 0, 0, 1, 1, 2, 2]);
}

#[test]
fn nearest_matches_brute_force() {
    let nodes = scattered(200);
    let tree = NodeTree::new(&nodes);
    let x = Vector::<3>::new(0.05, 0.1, -0.2);
    let mut d: Vec<f64> = nodes.iter().map(|n| (n - x).norm_squared()).collect();
    d.sort_by(f64::total_cmp);
    assert_eq!(tree.nearest_sq(&x, 4), d[..4].to_vec());
    let all: Vec<u32> = (0..200).collect();
    let mut buf = Vec::new();
    assert_eq!(
        kth_distance(&x, &nodes, &all, 4, &mut buf, f64::NAN),
        d[3].sqrt()
    );
}

/// The one-pass selection gives the quickselect's value bit for bit, ties, zeros, infinities
/// and NaNs included, for every k it handles.
#[test]
fn kth_smallest_matches_select_nth() {
    let mut s = 42u64;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    for case in 0..2000 {
        let len = 1 + case % 90;
        let mut v: Vec<f64> = (0..len)
            .map(|_| {
                let r = rnd();
                // Many ties (coarse values), some special values.
                match (r * 40.0) as u32 {
                    0 => 0.0,
                    1 => f64::INFINITY,
                    2 if case % 7 == 0 => f64::NAN,
                    3 => -0.0,
                    4 if case % 5 == 0 => -f64::NAN,
                    5 => -r,
                    _ => (r * 16.0).floor() / 4.0,
                }
            })
            .collect();
        for k in 1..=SMALL_K.min(len) {
            let got = kth_smallest(&v, k);
            let mut sel = v.clone();
            let (_, want, _) = sel.select_nth_unstable_by(k - 1, f64::total_cmp);
            assert_eq!(got.to_bits(), want.to_bits(), "len {len} k {k}");
        }
        v.clear();
    }
}

/// Clustered nodes count once for h_p (module doc): three nodes within 1e-9 of each other at
/// distance 1 and the others at 3.6 give h_p = 3.6 for k = 3, not 1; the tree's spacing at
/// rebuild agrees. Without clusters the result is the plain k-th distance, bitwise.
#[test]
fn clustered_nodes_count_once_for_the_spacing() {
    let x = Vector::<2>::new(0.0, 0.0);
    let mut nodes = vec![
        Vector::<2>::new(1.0, 0.0),
        Vector::<2>::new(1.0 + 1e-9, 0.0),
        Vector::<2>::new(1.0, 2e-9),
    ];
    for a in [0.5f64, 2.0, 3.5, 5.0] {
        nodes.push(Vector::<2>::new(3.6 * a.cos(), 3.6 * a.sin()));
    }
    let all: Vec<u32> = (0..nodes.len() as u32).collect();
    let mut buf = Vec::new();
    let h = kth_distance(&x, &nodes, &all, 3, &mut buf, f64::NAN);
    assert!((h - 3.6).abs() < 1e-12, "{h}");
    let tree = NodeTree::new(&nodes);
    assert_eq!(tree.kth_distinct_distance(&x, 3), h);
    // Fewer distinct nodes than k: the farthest distinct one.
    assert_eq!(
        kth_distance(&x, &nodes[..3], &[0, 1, 2], 3, &mut buf, f64::NAN),
        1.0
    );
    // Spread nodes: the plain k-th nearest distance, bitwise.
    let spread: Vec<Vector<2>> = (0..12)
        .map(|i| {
            let a = 0.37 * i as f64;
            Vector::<2>::new(a.cos(), a.sin()) * (0.5 + 0.1 * i as f64)
        })
        .collect();
    let ids: Vec<u32> = (0..12).collect();
    let mut d: Vec<f64> = spread.iter().map(|y| (y - x).norm_squared()).collect();
    d.sort_by(f64::total_cmp);
    assert_eq!(
        kth_distance(&x, &spread, &ids, 3, &mut buf, f64::NAN),
        d[2].sqrt()
    );
    assert_eq!(
        NodeTree::new(&spread).kth_distinct_distance(&x, 3),
        d[2].sqrt()
    );
}

/// The clustered path's partial sort gives the greedy count of the full sort, bitwise: on
/// wall-like clusters (many nodes within 1e-9 of a few sites, plus spread ones, ties in
/// distance included) for every k up to 8, where the prefix of 4k is and is not enough.
#[test]
fn the_partial_sort_gives_the_full_sorts_distinct_count() {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    for case in 0..200 {
        let sites = 1 + case % 5;
        let n = 10 + case % 90;
        let centres: Vec<Vector<3>> = (0..sites)
            .map(|_| Vector::<3>::new(next(), next(), next()))
            .collect();
        let nodes: Vec<Vector<3>> = (0..n)
            .map(|i| {
                if i % 3 == 0 {
                    Vector::<3>::new(next(), next(), next()) * 2.0
                } else {
                    let c = centres[i % sites];
                    // Every fifth clustered node sits exactly on its site (distance ties).
                    let e = if i % 5 == 0 { 0.0 } else { 1e-10 };
                    c + Vector::<3>::new(next(), next(), next()) * e
                }
            })
            .collect();
        let x = Vector::<3>::new(next(), next(), next());
        let mut full: Vec<(f64, u32)> = nodes
            .iter()
            .enumerate()
            .map(|(a, y)| ((x - y).norm_squared(), a as u32))
            .collect();
        full.sort_unstable_by(by_distance);
        for k in 1..=8 {
            let want = match kth_distinct(&nodes, &full, k) {
                Ok(d) | Err(d) => d,
            };
            let mut candidates: Vec<(f64, u32)> = full.iter().rev().copied().collect();
            let got = nearest_distinct(&nodes, &mut candidates, k);
            assert_eq!(got.to_bits(), want.to_bits(), "case {case} k {k}");
            // In the nodes' own order, as a neighbour list comes.
            let mut candidates: Vec<(f64, u32)> = nodes
                .iter()
                .enumerate()
                .map(|(a, y)| ((x - y).norm_squared(), a as u32))
                .collect();
            let got = nearest_distinct(&nodes, &mut candidates, k);
            assert_eq!(got.to_bits(), want.to_bits(), "case {case} k {k} unsorted");
            // And the spacing itself, whose clustered path first sorts only the
            // candidates near the plain k-th distance.
            let ids: Vec<u32> = (0..n as u32).collect();
            let mut buf = Vec::new();
            let h = kth_distance(&x, &nodes, &ids, k, &mut buf, f64::NAN);
            assert_eq!(
                h.to_bits(),
                want.sqrt().to_bits(),
                "case {case} k {k} spacing"
            );
            // With a hint, good or bad: the same bits (only the path differs).
            for hint in [h, 0.9 * h, 1.1 * h, 0.5 * h, 3.0 * h, 1e-12, 0.0, f64::NAN] {
                let got = kth_distance(&x, &nodes, &ids, k, &mut buf, hint);
                assert_eq!(got.to_bits(), h.to_bits(), "case {case} k {k} hint {hint}");
            }
        }
    }
}
