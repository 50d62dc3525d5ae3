//! The step's tests: the stages on small scenes (`free_solver`, `paper_scene`).

use crate::solver::container::Container;
use crate::solver::max_ent::Scratch;
use crate::solver::neighbors::NodeTree;
use crate::solver::simd::Isa;
use crate::solver::types::Vector;
use crate::solver::{Solver, StageTimes};

use super::contact::{CARRYING_FRACTION, WALL_CONTACT, sliding_velocity};
use super::diffusion::diffusion;
use super::fallback::centroid_shape;
use super::lists::rebuild;
use super::spacing::{Spacing, node_spacing};

/// The displacement limit's velocity (`sliding_velocity`): a wall node keeps only what moves
/// it along or off the wall; a node off the wall keeps everything.
#[test]
fn a_wall_node_slides_and_an_interior_node_moves_freely() {
    let c = Container::Ball {
        center: Vector::<3>::zeros(),
        radius: 2.0,
    };
    let contact = WALL_CONTACT * c.bounding_radius();
    let on_wall = Vector::<3>::new(2.0, 0.0, 0.0);
    let v = Vector::<3>::new(3.0, 0.5, -0.25);
    // Outward normal part removed, tangential part kept, exactly.
    assert_eq!(
        sliding_velocity(&c, &on_wall, &v, contact),
        Vector::<3>::new(0.0, 0.5, -0.25)
    );
    // Inward: the node leaves the wall, nothing removed.
    let inward = Vector::<3>::new(-3.0, 0.5, 0.0);
    assert_eq!(sliding_velocity(&c, &on_wall, &inward, contact), inward);
    // Off the wall by more than the contact: nothing removed.
    let inside = Vector::<3>::new(1.9, 0.0, 0.0);
    assert_eq!(sliding_velocity(&c, &inside, &v, contact), v);
    // Without walls: nothing removed.
    let free = Container::<3>::Unbounded;
    assert_eq!(sliding_velocity(&free, &on_wall, &v, 0.0), v);
}

/// A solver on `nodes` and `points` (unit volumes, kappa 0.01, no walls, no advection) with
/// its neighbour lists built.
fn free_solver(nodes: &[Vector<3>], points: &[Vector<3>]) -> Solver<3> {
    use crate::solver::{Advection, Discretisation, Settings, Setup};
    let mut s = Solver::new(Setup {
        discretisation: Discretisation {
            nodes: nodes.to_vec(),
            points: points.to_vec(),
            volumes: vec![1.0; points.len()],
            boundary: Vec::new(),
        },
        density: 1.0,
        kappa: 0.01,
        container: Container::Unbounded,
        advection: Advection::None,
        settings: Settings::default(),
    })
    .unwrap();
    rebuild(&mut s, &NodeTree::new(nodes));
    s
}

/// The paper's ball (radius 0.125, the scenes' graded mesh of 625 surface points, seed 1)
/// at `center` in `container`, diffusing at `kappa`, no advection, default settings: the
/// bucket and the hollow cylinder of config/scenes without their rotation.
fn paper_scene(container: Container<3>, center: Vector<3>, kappa: f64) -> Solver<3> {
    use crate::solver::{Advection, Settings, Setup};
    let kind = crate::mesh::BallMesh::Graded {
        surface_points: 625,
        interior_spacing: 0.03875,
        margin: 0.6,
    };
    let mut discretisation = crate::mesh::ball::<3>(center, 0.125, &kind, 1).unwrap();
    crate::solver::walls::fit_initial_nodes(&container, &mut discretisation.nodes, 0.0025).unwrap();
    Solver::new(Setup {
        discretisation,
        density: 1.0,
        kappa,
        container,
        advection: Advection::None,
        settings: Settings::default(),
    })
    .unwrap()
}

/// An MP whose whole list is a tight cluster of coplanar nodes on the mesh's bottom face,
/// the MP a hair below that face (outside every node's hull): every solve fails, and so
/// does the centroid of its own list (coplanar: J singular); the last resort, the centroid
/// bisection over a wider neighbourhood, gives it shape functions on a replaced list, and
/// the step goes on (before it, the step failed).
#[test]
fn a_coplanar_cluster_on_the_hull_gets_a_wider_neighbourhood() {
    let mut nodes = Vec::new();
    for i in 0..5 {
        for j in 0..5 {
            for k in 0..3 {
                nodes.push(Vector::<3>::new(f64::from(i), f64::from(j), f64::from(k)));
            }
        }
    }
    let c = Vector::<3>::new(2.3, 2.4, 0.0);
    let e = 1e-6;
    let cluster = [(0.0, 0.0), (e, 0.0), (0.0, e), (e, e * 1.3)];
    for (dx, dy) in cluster {
        nodes.push(c + Vector::<3>::new(dx, dy, 0.0));
    }
    let stuck = c + Vector::<3>::new(0.4 * e, 0.5 * e, -1e-9);
    let points = vec![
        Vector::<3>::new(1.5, 1.5, 1.0),
        stuck,
        Vector::<3>::new(2.5, 2.5, 1.5),
    ];
    let mut s = free_solver(&nodes, &points);
    let own: Vec<u32> = s.work.adjacency.of(1).to_vec();
    assert_eq!(own.len(), 4, "the stuck MP sees the cluster alone: {own:?}");
    let mut scratch = Scratch::default();
    let newton = s.settings.newton;
    assert!(
        centroid_shape(&stuck, &nodes, &own, 1e-6, 1.8, &newton, &mut scratch).is_none(),
        "the cluster's own centroid must fail (coplanar)"
    );
    let spacing = Spacing::new(&nodes, Vec::new());
    let mut times = StageTimes::default();
    let d = diffusion(&mut s, &nodes, &points, &spacing, None, &mut times)
        .expect("the widened centroid repairs the step");
    assert!(d.shape.outcomes.iter().all(|o| o.converged));
    let list = s.work.adjacency.of(1);
    assert!(list.len() > 4, "replaced list: {list:?}");
    let r = s.work.adjacency.offsets[1]..s.work.adjacency.offsets[2];
    let sum: f64 = d.shape.n[r].iter().sum();
    assert!((sum - 1.0).abs() < 1e-12, "partition of unity: {sum}");
    assert!(s.report.newton_fallbacks >= 1 && s.report.neighborhood_growths >= 1);
}

/// The case a hollow-cylinder node run met at t = 40 s: an MP 0.7 mm under a wall whose
/// dense layer of nodes is all it sees, the nearest interior nodes 100 layer spacings away.
/// No support the fallback's first stages try reaches them, nor does the mesh's median
/// node spacing (that of the layer); the widening to the whole cloud does.
#[test]
fn an_mp_under_a_wall_layer_of_nodes_reaches_the_interior_nodes() {
    let mut nodes = Vec::new();
    for i in 0..=20 {
        for j in 0..=20 {
            nodes.push(Vector::<3>::new(
                0.45 + 0.005 * f64::from(i),
                0.45 + 0.005 * f64::from(j),
                0.0,
            ));
        }
    }
    for i in 0..=4 {
        for j in 0..=4 {
            for k in 1..=2 {
                nodes.push(Vector::<3>::new(
                    0.25 * f64::from(i),
                    0.25 * f64::from(j),
                    -0.5 * f64::from(k),
                ));
            }
        }
    }
    let stuck = Vector::<3>::new(0.5012, 0.4987, -2e-4);
    let points = vec![stuck, Vector::<3>::new(0.5, 0.5, -0.6)];
    let mut s = free_solver(&nodes, &points);
    assert!(
        s.work
            .adjacency
            .of(0)
            .iter()
            .all(|&a| nodes[a as usize][2] == 0.0),
        "the stuck MP sees the layer alone"
    );
    let spacing = Spacing::new(&nodes, Vec::new());
    let mut times = StageTimes::default();
    let d = diffusion(&mut s, &nodes, &points, &spacing, None, &mut times)
        .expect("the widening reaches the interior nodes");
    let list = s.work.adjacency.of(0);
    assert!(list.iter().any(|&a| nodes[a as usize][2] < 0.0), "{list:?}");
    let r = s.work.adjacency.offsets[0]..s.work.adjacency.offsets[1];
    let sum: f64 = d.shape.n[r].iter().sum();
    assert!((sum - 1.0).abs() < 1e-12, "partition of unity: {sum}");
}

/// The spill ratio of eq. 47 summed inside the update pass is `walls::spill_ratio` over the
/// step's shape functions, bit for bit: on the paper's hollow cylinder (its concave inner
/// wall; no advection, so that the shape functions stand where the step began), over steps
/// long enough for the MPs to come near that wall.
#[test]
fn the_update_pass_reports_the_spill_ratio_of_the_walls_module() {
    let mut s = paper_scene(
        Container::SquareRing {
            inner_radius: 0.25,
            outer_radius: 0.5,
            z_min: -0.125,
            z_max: 0.125,
        },
        Vector::<3>::new(0.375, 0.0, 0.0),
        0.01,
    );
    let mut seen = 0;
    while s.time() < 1.0 {
        let (points, nodes) = (s.points().to_vec(), s.nodes().to_vec());
        s.step().unwrap();
        let adj = &s.work.adjacency;
        let n: Vec<f64> = (0..points.len())
            .flat_map(|p| s.shape_functions(p).1.to_vec())
            .collect();
        let h = s.work.h.as_deref().unwrap();
        let reference = crate::solver::walls::spill_ratio(
            s.container(),
            &points,
            &nodes,
            &adj.offsets,
            &adj.nodes,
            &n,
            h,
        );
        assert_eq!(
            s.report().spill_ratio.to_bits(),
            reference.to_bits(),
            "t = {}",
            s.time()
        );
        seen += usize::from(reference > 0.0);
    }
    assert!(seen > 0, "no MP came near the inner wall");
}

/// `node_spacing` with a hint (the spacings of a step ago) gives the values it gives without
/// one, bit for bit, whatever the hint: on a scattered cloud with coincident twins and close
/// pairs, after the nodes moved, with hints that are right, stale, far too small, far too
/// large and NaN.
#[test]
fn node_spacing_is_the_same_with_any_hint() {
    let mut rnd = crate::solver::types::uniform_sequence(7);
    let mut nodes: Vec<Vector<3>> = (0..600)
        .map(|_| Vector::<3>::new(rnd(), rnd(), rnd()))
        .collect();
    for i in 0..20 {
        // Coincident twins (the rule looks past them), pairs 1e-13 and 1e-3 apart.
        nodes.push(nodes[i]);
        nodes.push(nodes[20 + i] + Vector::<3>::new(1e-13, 0.0, 0.0));
        nodes.push(nodes[40 + i] + Vector::<3>::new(0.0, 1e-3, 0.0));
    }
    let tree = NodeTree::new(&nodes);
    let before = node_spacing(&tree, &nodes, None);
    // A smooth displacement: the twins stay twins.
    let moved: Vec<Vector<3>> = nodes
        .iter()
        .map(|x| x + Vector::<3>::new((3.0 * x[1]).sin(), (2.0 * x[2]).cos(), x[0].sin()) * 0.01)
        .collect();
    let moved_tree = NodeTree::new(&moved);
    let exact = node_spacing(&moved_tree, &moved, None);
    let hints = [
        before.clone(),
        exact.clone(),
        before.iter().map(|h| h * 1e-6).collect(),
        before.iter().map(|h| h * 1e3).collect(),
        vec![f64::NAN; moved.len()],
    ];
    for hint in &hints {
        let hinted = node_spacing(&moved_tree, &moved, Some(hint));
        assert!(
            hinted
                .iter()
                .zip(&exact)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "a hint changed the spacing"
        );
    }
    // The twins were looked past (their spacing is that of a third node), the close pairs not.
    for h in [&before, &exact] {
        assert!(h[..20].iter().all(|&h| h > 1e-3));
        assert!(
            h[600..]
                .chunks(3)
                .all(|c| c[0] > 1e-3 && c[1] < 1e-12 && c[2] < 1.1e-3)
        );
    }
}

/// The paper's bucket (Sec. 3.3: the ball at radius 0.25 in the cylinder, kappa 0.0075)
/// without its rotation.
fn bucket_without_rotation() -> Solver<3> {
    paper_scene(
        Container::Cylinder {
            radius: 0.5,
            z_min: -0.125,
            z_max: 0.125,
        },
        Vector::<3>::new(0.25, 0.0, 0.0),
        0.0075,
    )
}

/// The node spacings are computed only where read: asking for the report's `h_min` changes
/// nothing in the state, step for step (the bucket without its rotation, 30 steps with
/// rebuilds), and `h_min` is NaN unless asked for, the smallest nearest-node distance of the
/// mass-carrying nodes when asked for.
#[test]
fn the_node_spacing_diagnostic_changes_nothing_else() {
    let build = bucket_without_rotation;
    let (mut off, mut on) = (build(), build());
    on.set_report_node_spacing(true);
    for _ in 0..30 {
        let start = on.nodes().to_vec();
        off.step().unwrap();
        on.step().unwrap();
        assert_eq!(off.points(), on.points());
        assert_eq!(off.nodes(), on.nodes());
        assert!(
            off.volumes()
                .iter()
                .zip(on.volumes())
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
        assert!(off.report().h_min.is_nan());
        // The mass-carrying nodes of this step, and their nearest other node at its start.
        let (mass, _) = on.nodal_mass_and_flux();
        let mean = on.report().total_mass / start.len() as f64;
        let expected = (0..start.len())
            .filter(|&a| mass[a] > CARRYING_FRACTION * mean)
            .map(|a| {
                (0..start.len())
                    .filter(|&b| b != a)
                    .map(|b| (start[a] - start[b]).norm())
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(f64::INFINITY, f64::min);
        let h_min = on.report().h_min;
        assert!(
            (h_min - expected).abs() <= 1e-12 * expected,
            "{h_min} vs {expected}"
        );
    }
    assert!(on.report().rebuilds > 0);
}

/// The kernels the solver picks (`Isa::detect`: AVX2 and FMA where the CPU has them) and the
/// scalar ones (`Isa::portable`) give the same run, bit for bit, step for step:
/// `bucket_without_rotation`, 20 steps with rebuilds.
#[test]
fn the_simd_kernels_change_no_bit_of_a_run() {
    let build = bucket_without_rotation;
    let (mut detected, mut portable) = (build(), build());
    portable.isa = Isa::portable();
    assert_eq!(detected.isa, Isa::detect());
    let bits = |s: &Solver<3>| -> Vec<u64> {
        let nodes = s.nodes().iter().flat_map(|x| x.iter().copied());
        let points = s.points().iter().flat_map(|x| x.iter().copied());
        nodes
            .chain(points)
            .chain(s.volumes().iter().copied())
            .map(f64::to_bits)
            .collect()
    };
    for _ in 0..20 {
        detected.step().unwrap();
        portable.step().unwrap();
        assert_eq!(bits(&detected), bits(&portable));
        let (a, b) = (detected.report(), portable.report());
        assert_eq!(a.newton_iterations_max, b.newton_iterations_max);
        assert_eq!(
            a.newton_iterations_mean.to_bits(),
            b.newton_iterations_mean.to_bits()
        );
    }
    assert!(detected.report().rebuilds > 0);
}
