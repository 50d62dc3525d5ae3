use super::*;

use robust::{Coord, Coord3D, incircle, insphere, orient2d, orient3d};

fn c3(p: &Vector<3>) -> Coord3D<f64> {
    Coord3D {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn c2(p: &Vector<2>) -> Coord<f64> {
    Coord { x: p[0], y: p[1] }
}

const SIZES: [PaperSize; 3] = [PaperSize::Coarse, PaperSize::Medium, PaperSize::Fine];

/// Checks shared by every discretisation of the ball of radius `r` about `c`.
fn check_ball<const D: usize>(d: &Discretisation<D>, c: Vector<D>, r: f64) {
    assert_eq!(d.points.len(), d.volumes.len());
    // sum v_p equals the exact ball volume: the final rescale leaves ~N ulps of summation
    // round-off, far below 1e-12.
    let sum: f64 = d.volumes.iter().sum();
    let exact = ball_volume::<D>(r);
    assert!(
        ((sum - exact) / exact).abs() < 1e-12,
        "sum v_p = {sum}, exact {exact}"
    );
    assert!(d.volumes.iter().all(|&v| v > 0.0 && v.is_finite()));
    // Nodes: on or inside the sphere of radius s R, with s the volume scale factor (< 3 %).
    let q = quality(d, c, r);
    assert!(q.max_node_radius > 1.0 && q.max_node_radius < 1.03, "{q:?}");
    let s = q.max_node_radius;
    for x in &d.nodes {
        assert!((x - c).norm() <= s * r * (1.0 + 1e-12));
    }
    // MPs: barycentres, strictly inside the closed ball of radius R.
    for x in &d.points {
        assert!((x - c).norm() <= r, "MP at radius {}", (x - c).norm() / r);
    }
    // No coincident nodes (would give eq. 46 a zero spacing): the smallest node distance is a
    // sizeable fraction of the median one.
    assert!(q.h_min > 0.2 * q.nearest_median, "{q:?}");
    let (kept, _) = dedup_nodes(&d.nodes, 1e-9 * r).expect("valid tolerance");
    assert_eq!(kept.len(), d.nodes.len());
}

#[test]
fn paper_sizes_hit_table_i() {
    for size in SIZES {
        let (nodes, mps) = size.table_counts();
        for seed in [0, 1, 7] {
            let d = ball::<3>(Vector::<3>::zeros(), 1.0, &BallMesh::Paper(size), seed)
                .expect("paper mesh");
            let dn = (d.nodes.len() as f64 / nodes as f64 - 1.0).abs();
            let dp = (d.points.len() as f64 / mps as f64 - 1.0).abs();
            // Table I of the seed paper within 15 %.
            assert!(
                dn < 0.15 && dp < 0.15,
                "{size:?} seed {seed}: {} / {} vs {nodes} / {mps}",
                d.nodes.len(),
                d.points.len()
            );
            check_ball(&d, Vector::<3>::zeros(), 1.0);
        }
    }
}

#[test]
fn uniform_ball_is_valid_and_refines() {
    let c = Vector::<3>::new(0.5, -1.0, 2.0);
    let r = 2.0;
    let mut last = 0;
    for spacing in [0.3, 0.2, 0.14] {
        let d = ball::<3>(
            c,
            r,
            &BallMesh::Uniform {
                spacing: spacing * r,
            },
            3,
        )
        .expect("mesh");
        check_ball(&d, c, r);
        let q = quality(&d, c, r);
        // The nearest-node distance follows the requested spacing (jitter +-10 %, boundary
        // layer): median within 25 %.
        assert!(
            (q.nearest_median / (spacing * r) - 1.0).abs() < 0.25,
            "{q:?}"
        );
        assert!(d.points.len() > 2 * last);
        last = d.points.len();
    }
}

#[test]
fn deterministic_for_a_seed() {
    let kind = BallMesh::Uniform { spacing: 0.25 };
    let a = ball::<3>(Vector::<3>::zeros(), 1.0, &kind, 42).expect("mesh");
    let b = ball::<3>(Vector::<3>::zeros(), 1.0, &kind, 42).expect("mesh");
    let c = ball::<3>(Vector::<3>::zeros(), 1.0, &kind, 43).expect("mesh");
    assert_eq!(a.nodes, b.nodes);
    assert_eq!(a.points, b.points);
    assert_eq!(
        a.volumes.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        b.volumes.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    assert_ne!(a.nodes, c.nodes);
    let a2 = ball::<2>(Vector::<2>::zeros(), 1.0, &kind, 42).expect("mesh");
    let b2 = ball::<2>(Vector::<2>::zeros(), 1.0, &kind, 42).expect("mesh");
    assert_eq!(a2.points, b2.points);
}

#[test]
fn disc_meshes_are_valid() {
    let c = Vector::<2>::new(1.0, 2.0);
    for size in SIZES {
        let d = ball::<2>(c, 3.0, &BallMesh::Paper(size), 5).expect("disc");
        let (nodes, _) = size.table_counts();
        // Same node count as the 3-D size, within 15 %.
        assert!(
            (d.nodes.len() as f64 / nodes as f64 - 1.0).abs() < 0.15,
            "{size:?}: {} nodes",
            d.nodes.len()
        );
        check_ball(&d, c, 3.0);
    }
    for spacing in [0.2, 0.1, 0.05] {
        let d = ball::<2>(
            c,
            3.0,
            &BallMesh::Uniform {
                spacing: 3.0 * spacing,
            },
            5,
        )
        .expect("disc");
        check_ball(&d, c, 3.0);
        // Euler: a triangulation of a disc with V vertices, B on the boundary has 2V - B - 2
        // triangles; all boundary points are hull vertices.
        let b = (2.0 * std::f64::consts::PI / spacing).round() as usize;
        assert_eq!(d.points.len(), 2 * d.nodes.len() - b - 2);
    }
}

#[test]
fn bad_input_is_refused_with_the_value() {
    let z = Vector::<3>::zeros();
    let e = ball::<3>(z, -1.0, &BallMesh::Paper(PaperSize::Coarse), 0).unwrap_err();
    assert!(e.to_string().contains("-1"), "{e}");
    let e = ball::<3>(z, 1.0, &BallMesh::Uniform { spacing: 0.0 }, 0).unwrap_err();
    assert!(matches!(e, MeshError::InvalidSpacing { .. }), "{e}");
    let e = ball::<3>(z, 1.0, &BallMesh::Uniform { spacing: 0.9 }, 0).unwrap_err();
    assert!(e.to_string().contains("0.9"), "{e}");
    let e = ball::<3>(z, 1.0, &BallMesh::Uniform { spacing: f64::NAN }, 0).unwrap_err();
    assert!(matches!(e, MeshError::InvalidSpacing { .. }), "{e}");
    let e = ball::<4>(
        Vector::<4>::zeros(),
        1.0,
        &BallMesh::Uniform { spacing: 0.3 },
        0,
    )
    .unwrap_err();
    assert_eq!(e, MeshError::UnsupportedDimension { dim: 4 });
    let e = ball::<2>(
        Vector::<2>::new(f64::INFINITY, 0.0),
        1.0,
        &BallMesh::Uniform { spacing: 0.3 },
        0,
    )
    .unwrap_err();
    assert!(matches!(e, MeshError::InvalidCenter { .. }), "{e}");
    assert!(dedup_nodes(&[z], -1.0).is_err());
}

#[test]
fn delaunay_3d_has_empty_circumspheres() {
    // Random points in a cube plus points on a sphere (the cospherical-ish case of the ball).
    let mut rng = fastrand::Rng::with_seed(9);
    let mut pts: Vec<Vector<3>> = (0..150)
        .map(|_| Vector::<3>::new(rng.f64(), rng.f64(), rng.f64()))
        .collect();
    pts.extend(
        boundary_points::<3>(60)
            .iter()
            .map(|x| x * 0.7 + Vector::<3>::repeat(0.5)),
    );
    let arr: Vec<[f64; 3]> = pts.iter().map(|x| [x[0], x[1], x[2]]).collect();
    let tets = delaunay3::tetrahedralize(&arr).expect("tetrahedralise");
    let mut used = vec![false; pts.len()];
    for t in &tets {
        let [a, b, c, d] = t.map(|i| c3(&pts[i]));
        let o = orient3d(a, b, c, d);
        assert!(o != 0.0);
        for &i in t {
            used[i] = true;
        }
        for (q, p) in pts.iter().enumerate() {
            if t.contains(&q) {
                continue;
            }
            // Exact predicate: no other point strictly inside the circumsphere (insphere's
            // sign flips with the orientation).
            let s = insphere(a, b, c, d, c3(p)) * o.signum();
            assert!(s <= 0.0, "point {q} inside the circumsphere of {t:?}");
        }
    }
    assert!(used.iter().all(|&u| u), "every point is a vertex");
    assert!(delaunay3::boundary_is_convex(&arr, &tets));
    // The tetrahedra tile the convex hull: their volumes add up to the hull's volume, which
    // for this point set is computed independently from the boundary faces (divergence
    // theorem) by the convexity check above; here: no overlaps means sum |v| = sum v.
    let vols: Vec<f64> = tets.iter().map(|t| simplex_volume::<3>(&pts, t)).collect();
    assert!(vols.iter().all(|&v| v > 0.0));
}

#[test]
fn ball_meshes_are_delaunay_and_convex() {
    let d = ball::<3>(
        Vector::<3>::zeros(),
        1.0,
        &BallMesh::Paper(PaperSize::Coarse),
        2,
    )
    .expect("mesh");
    let arr: Vec<[f64; 3]> = d.nodes.iter().map(|x| [x[0], x[1], x[2]]).collect();
    let tets = delaunay3::tetrahedralize(&arr).expect("tetrahedralise");
    assert_eq!(tets.len(), d.points.len());
    assert!(delaunay3::boundary_is_convex(&arr, &tets));
    for t in &tets {
        let [a, b, c, e] = t.map(|i| c3(&d.nodes[i]));
        let o = orient3d(a, b, c, e).signum();
        for (q, p) in d.nodes.iter().enumerate() {
            if !t.contains(&q) {
                assert!(insphere(a, b, c, e, c3(p)) * o <= 0.0);
            }
        }
    }
}

#[test]
fn delaunay_2d_has_empty_circumcircles() {
    let mut rng = fastrand::Rng::with_seed(4);
    let pts: Vec<Vector<2>> = (0..200)
        .map(|_| Vector::<2>::new(rng.f64(), rng.f64()))
        .collect();
    let tris = triangulate::<2>(&pts).expect("triangulate");
    for t in tris.chunks(3) {
        let [a, b, c] = [t[0], t[1], t[2]].map(|i| c2(&pts[i]));
        // spade returns counter-clockwise triangles (positive volume).
        assert!(orient2d(a, b, c) > 0.0);
        assert!(simplex_volume::<2>(&pts, t) > 0.0);
        for (q, p) in pts.iter().enumerate() {
            if !t.contains(&q) {
                assert!(incircle(a, b, c, c2(p)) <= 0.0);
            }
        }
    }
}

#[test]
fn dedup_merges_coincident_nodes() {
    let mut nodes: Vec<Vector<3>> = (0..20)
        .map(|i| Vector::<3>::new(i as f64, (i * i) as f64 * 0.1, 0.0))
        .collect();
    nodes.push(nodes[3]);
    nodes.push(nodes[7] + Vector::<3>::new(1e-10, 0.0, 0.0));
    nodes.push(nodes[7] + Vector::<3>::new(0.0, 1e-3, 0.0));
    let (kept, map) = dedup_nodes(&nodes, 1e-8).expect("valid");
    assert_eq!(kept.len(), 21);
    assert_eq!(map[20], 3);
    assert_eq!(map[21], 7);
    assert_eq!(map[22], 20);
    for (i, &m) in map.iter().enumerate() {
        assert!((kept[m] - nodes[i]).norm() <= 1e-8);
    }
    // Tolerance 0: bitwise-equal positions only.
    let (kept, map) = dedup_nodes(&nodes, 0.0).expect("valid");
    assert_eq!(kept.len(), 22);
    assert_eq!(map[20], 3);
}

#[test]
fn nearest_distances_match_brute_force() {
    let mut rng = fastrand::Rng::with_seed(11);
    // Clustered and uniform points, so that the grid cells are uneven.
    let mut pts: Vec<Vector<3>> = (0..400)
        .map(|_| Vector::<3>::new(rng.f64(), rng.f64(), rng.f64()))
        .collect();
    pts.extend((0..100).map(|_| Vector::<3>::new(5.0 + 0.01 * rng.f64(), 0.01 * rng.f64(), 0.0)));
    let got = nearest_distances(&pts);
    for (i, x) in pts.iter().enumerate() {
        let want = pts
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, y)| (y - x).norm())
            .fold(f64::INFINITY, f64::min);
        assert_eq!(got[i], want, "point {i}");
    }
}

#[test]
fn quality_reports_known_numbers() {
    let d = Discretisation::<2> {
        nodes: vec![
            Vector::<2>::new(0.0, 0.0),
            Vector::<2>::new(1.0, 0.0),
            Vector::<2>::new(0.0, 2.0),
        ],
        points: vec![Vector::<2>::new(0.1, 0.0), Vector::<2>::new(0.9, 0.0)],
        volumes: vec![1.0, 3.0],
        boundary: Vec::new(),
    };
    let q = quality(&d, Vector::<2>::zeros(), 1.0);
    assert_eq!((q.nodes, q.points), (3, 2));
    assert_eq!((q.v_min, q.v_mean, q.volume_sum), (1.0, 2.0, 4.0));
    assert_eq!(q.h_min, 1.0);
    assert_eq!(q.nearest_median, 1.0); // nearest distances 1, 1, 2
    assert_eq!(q.outer_fraction, 0.5);
    assert_eq!(q.max_node_radius, 2.0);
}

/// Prints the numbers quoted in the docs: `cargo test --release --lib mesh::tests::print_quality
/// -- --ignored --nocapture`.
#[test]
#[ignore]
fn print_quality() {
    let z = Vector::<3>::zeros();
    let mut kinds: Vec<(String, BallMesh)> = SIZES
        .iter()
        .map(|&s| (format!("{s:?}"), BallMesh::Paper(s)))
        .collect();
    for spacing in [0.3, 0.21, 0.141, 0.03] {
        kinds.push((format!("uniform {spacing}"), BallMesh::Uniform { spacing }));
    }
    for (name, kind) in kinds.iter().take(6) {
        let d = ball::<2>(Vector::<2>::zeros(), 1.0, kind, 0).expect("mesh");
        let q = quality(&d, Vector::<2>::zeros(), 1.0);
        println!(
            "2-D {name}: {} nodes / {} MPs, v_min/v_mean {:.3}, h_min {:.3}, median nearest {:.3}, r0 > 0.8R {:.2}, s {:.4}",
            q.nodes,
            q.points,
            q.v_min / q.v_mean,
            q.h_min,
            q.nearest_median,
            q.outer_fraction,
            q.max_node_radius
        );
    }
    for (name, kind) in kinds {
        let t = std::time::Instant::now();
        let d = ball::<3>(z, 1.0, &kind, 0).expect("mesh");
        let el = t.elapsed().as_secs_f64();
        let q = quality(&d, z, 1.0);
        println!(
            "{name}: {} nodes / {} MPs, v_min/v_mean {:.3}, h_min {:.3}, median nearest {:.3}, r0 > 0.8R {:.2}, s {:.4}, {el:.3} s",
            q.nodes,
            q.points,
            q.v_min / q.v_mean,
            q.h_min,
            q.nearest_median,
            q.outer_fraction,
            q.max_node_radius
        );
    }
}

#[test]
fn uniform_interior_is_well_shaped() {
    // The jittered BCC lattice gives well-shaped interior tetrahedra: every tetrahedron whose
    // barycentre is deeper than 1.5 h has at least 0.1 of the mean volume (small ones exist
    // only in the lattice-to-surface layer, and there are few: seen 3-6 per mesh).
    for h in [0.3, 0.21, 0.141] {
        let d = ball::<3>(
            Vector::<3>::zeros(),
            1.0,
            &BallMesh::Uniform { spacing: h },
            0,
        )
        .expect("mesh");
        let mean = d.volumes.iter().sum::<f64>() / d.volumes.len() as f64;
        let small: Vec<f64> = d
            .volumes
            .iter()
            .zip(&d.points)
            .filter(|(v, _)| **v < 0.1 * mean)
            .map(|(_, x)| x.norm())
            .collect();
        assert!(
            small.len() * 100 < d.volumes.len(),
            "h {h}: {} small",
            small.len()
        );
        assert!(small.iter().all(|&r| r > 1.0 - 1.5 * h), "h {h}: {small:?}");
    }
}

/// What makes a paper-size mesh accurate (docs/numerics.md#meshes): the interior lattice
/// reaches close to the surface. The gap between the outermost interior node and the sphere is
/// at most 0.3 interior spacings (the margin is 0.1; before the scan behind `PaperSize::parameters` it was 0.55-0.6,
/// and the density error 1.2-1.8x what it is now).
#[test]
fn paper_lattice_reaches_the_surface() {
    for size in SIZES {
        let h = size.parameters().interior_spacing;
        for seed in [0, 1, 7] {
            let d = ball::<3>(Vector::<3>::zeros(), 1.0, &BallMesh::Paper(size), seed)
                .expect("paper mesh");
            let s = quality(&d, Vector::<3>::zeros(), 1.0).max_node_radius;
            // Boundary nodes sit at radius s (round-off aside); interior ones well inside.
            let outer = d
                .nodes
                .iter()
                .map(|x| x.norm() / s)
                .filter(|&r| r < 1.0 - 1e-9)
                .fold(0.0, f64::max);
            let gap = (1.0 - outer) / h;
            assert!(
                (0.1 * (1.0 - 1e-12)..=0.3).contains(&gap),
                "{size:?} seed {seed}: gap {gap:.3} interior spacings"
            );
        }
    }
}

/// Count ranges over seeds 0-99 quoted in [`PaperSize::parameters`]:
/// `cargo test --release --lib mesh::tests::paper_counts_over_seeds -- --ignored --nocapture`.
#[test]
#[ignore]
fn paper_counts_over_seeds() {
    for size in SIZES {
        let (mut nmin, mut nmax, mut pmin, mut pmax) = (usize::MAX, 0, usize::MAX, 0);
        for seed in 0..100u64 {
            let d =
                ball::<3>(Vector::<3>::zeros(), 1.0, &BallMesh::Paper(size), seed).expect("mesh");
            nmin = nmin.min(d.nodes.len());
            nmax = nmax.max(d.nodes.len());
            pmin = pmin.min(d.points.len());
            pmax = pmax.max(d.points.len());
        }
        println!(
            "{size:?}: nodes {nmin}-{nmax}, MPs {pmin}-{pmax} (Table I {:?})",
            size.table_counts()
        );
    }
}

/// The graded sizing of the hollow-cylinder and bucket scenes: the paper's Sec. 3.2-3.3 counts
/// (723 / 2,215) to within 0.2 % at seed 1, a valid ball mesh, and bad parameters refused.
#[test]
fn graded_mesh_hits_the_channel_counts() {
    let c = Vector::<3>::new(0.375, 0.0, 0.0);
    let kind = BallMesh::Graded {
        surface_points: 625,
        interior_spacing: 0.03875,
        margin: 0.6,
    };
    let d = ball::<3>(c, 0.125, &kind, 1).unwrap();
    check_ball(&d, c, 0.125);
    assert_eq!((d.nodes.len(), d.points.len()), (724, 2218));
    let e = ball::<3>(
        c,
        0.125,
        &BallMesh::Graded {
            surface_points: 625,
            interior_spacing: 0.1,
            margin: 0.6,
        },
        1,
    )
    .unwrap_err();
    assert!(matches!(e, MeshError::InvalidSpacing { .. }), "{e}");
    // A bad margin or surface count once named the (valid) spacing. Each names itself.
    for margin in [f64::NAN, 1e9, -1.0] {
        let bad = BallMesh::Graded {
            surface_points: 625,
            interior_spacing: 0.03875,
            margin,
        };
        let e = ball::<3>(c, 0.125, &bad, 1).unwrap_err();
        assert!(matches!(e, MeshError::InvalidMargin { .. }), "{e}");
        assert!(
            e.to_string().starts_with(&format!("margin {margin} ")),
            "{e}"
        );
    }
    let bad = BallMesh::Graded {
        surface_points: 100_000_000,
        interior_spacing: 0.03875,
        margin: 0.6,
    };
    let e = ball::<3>(c, 0.125, &bad, 1).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!("surface_points 100000000 is too many (at most {MAX_NODES})")
    );
}

/// The boundary facets enclose exactly the mesh's volume (= the MP volumes' sum, the exact
/// ball volume), for both dimensions and the paper and uniform meshes; every boundary node of
/// a ball mesh is on the sphere, and each facet is used once.
#[test]
fn boundary_facets_enclose_the_mesh_volume() {
    fn check<const D: usize>(kind: BallMesh) {
        let c = Vector::<D>::from_element(0.3);
        let d = ball::<D>(c, 2.0, &kind, 7).expect("mesh");
        assert!(!d.boundary.is_empty() && d.boundary.len().is_multiple_of(D));
        let enclosed = crate::solver::enclosed_volume(&d.nodes, &d.boundary).expect("boundary");
        let sum: f64 = d.volumes.iter().sum();
        assert!(
            (enclosed - sum).abs() <= 1e-12 * sum,
            "D = {D}: enclosed {enclosed} vs sum v_p {sum}"
        );
        // The boundary runs through the surface nodes only, all at one radius (R scaled by the
        // polytope's volume correction s, 1 < s < 1.03 as in `check_ball`: 1.011 for the coarse
        // paper mesh's 180 surface points).
        let r0 = (d.nodes[d.boundary[0]] - c).norm();
        assert!(r0 > 2.0 && r0 < 2.0 * 1.03, "surface radius {r0}");
        for &a in &d.boundary {
            let r = (d.nodes[a] - c).norm();
            assert!(
                (r - r0).abs() < 1e-12 * r0,
                "boundary node {a} at r = {r}, not {r0}"
            );
        }
        // Each (D-1)-face of the boundary surface is shared by exactly two facets: closed.
        let mut ridges = std::collections::HashMap::new();
        for f in d.boundary.chunks(D) {
            for skip in 0..D {
                let mut r: Vec<usize> = (0..D).filter(|&i| i != skip).map(|i| f[i]).collect();
                r.sort_unstable();
                *ridges.entry(r).or_insert(0) += 1;
            }
        }
        assert!(
            ridges.values().all(|&n| n == 2),
            "D = {D}: boundary not closed"
        );
    }
    check::<2>(BallMesh::Paper(PaperSize::Coarse));
    check::<3>(BallMesh::Paper(PaperSize::Coarse));
    check::<3>(BallMesh::Uniform { spacing: 0.4 });
}
