//! Initial discretisations: a simplex mesh of a ball (3-D) or a disc (2-D), with nodes at the
//! vertices and material points (MPs) at the simplex barycentres, `v_p` = simplex volume (seed
//! paper Sec. 3: "an auxiliary Delaunay triangulation of the support of the initial density,
//! with material points then placed at the barycenters").
//!
//! # Node sets
//! - Interior: a jittered lattice, body-centred cubic in 3-D and triangular in 2-D (both have a
//!   non-degenerate Delaunay triangulation of well-shaped simplices, unlike the cubic lattice whose
//!   eight cospherical cell corners give slivers). "Spacing" `h` is the lattice's
//!   nearest-neighbour distance. The lattice origin is shifted by a seeded random offset and every
//!   point by a seeded uniform jitter of +-0.1 h per coordinate; points farther than `R - margin`
//!   from the centre are dropped.
//! - Boundary: Fibonacci points on the sphere (nearly hexagonal, `n_s` points) or equally spaced
//!   points on the circle, exactly at radius `R` before the volume scaling below.
//! - [`BallMesh::Uniform`] uses the same spacing on the surface and inside (the converging family
//!   of the prototype's u1-u3, docs/numerics.md#meshes). [`BallMesh::Paper`] has node and MP
//!   counts near the paper's Table I (coarse 235 / 593, medium 442 / 1,259, fine 1,510 / 4,997),
//!   which needs a surface denser than the interior, and is sized for accuracy within that
//!   (docs/numerics.md#meshes): the interior lattice comes within 0.1 spacing of the surface.
//!   The parameters are in [`PaperSize::parameters`]. In 2-D, Table I does not apply:
//!   `Paper(size)` gives a disc with the node count of the 3-D size and the surface-to-interior
//!   spacing ratio of the sphere sizing before that retune (`paper_disc`).
//!
//! # Triangulation
//! - 2-D: `spade` (Delaunay triangulation with exact predicates, MIT/Apache-2.0).
//! - 3-D: no crate fitted. tritet builds Tetgen (AGPL or MIT, C++ build); the `delaunay`
//!   crate (BSD-3-Clause, 0.x) needs Rust 1.99 for its current 0.8 line (this toolchain is 1.95)
//!   and changes its API between minor releases. So [`delaunay3`] is a Bowyer-Watson
//!   tetrahedralisation written here (~300 lines) on top of Shewchuk's adaptive exact predicates
//!   (`robust` crate, MIT/Apache-2.0). The tests check it against the empty-circumsphere
//!   property by brute force, and that the union of its tetrahedra is convex (= the hull).
//!
//! Every simplex of the Delaunay triangulation is kept: with the lattice margin no simplex is
//! flat (the tests assert `v_p > 0`; no flat simplex in seeds 0-99 of the paper sizes), so no
//! sliver removal is done. `v_min / v_mean` is 0.049 / 0.027 / 0.022 on the coarse / medium /
//! fine paper meshes and 0.015-0.044 on uniform ones, where fewer than 1 % of the tetrahedra
//! are below 0.1 `v_mean`, all in the layer between the lattice and the surface (test
//! `uniform_interior_is_well_shaped`). Tetrahedron shapes are not what sets the accuracy
//! (docs/numerics.md#meshes): the gap between the lattice and the surface is.
//!
//! # Volume scaling
//! The inscribed polytope is smaller than the ball. After meshing, node positions are scaled
//! about the centre by `s = (V_ball / V_polytope)^(1/D)` and the volumes recomputed from the
//! scaled nodes, so that `sum v_p` equals the exact ball volume (pi R^2 or 4/3 pi R^3) to
//! round-off and the mass `rho0 sum v_p` equals the ball's. Boundary nodes then sit at radius
//! `s R` (s - 1 is 0.1-1.5 % for the meshes here, reported as
//! [`MeshQuality::max_node_radius`]); MPs stay inside the
//! ball of radius `R`.
//!
//! # Measured (R = 1, seed 0)
//! `cargo test --release --lib mesh::tests::print_quality -- --ignored --nocapture`:
//!
//! | mesh | nodes / MPs | v_min/v_mean | h_min | median nearest | MPs at r0 > 0.8 R | s |
//! |---|---|---|---|---|---|---|
//! | `Paper(Coarse)` (Table I: 235 / 593) | 212 / 646 | 0.049 | 0.061 | 0.253 | 0.77 | 1.0110 |
//! | `Paper(Medium)` (442 / 1,259) | 417 / 1,362 | 0.027 | 0.070 | 0.183 | 0.81 | 1.0057 |
//! | `Paper(Fine)` (1,510 / 4,997) | 1,478 / 5,088 | 0.022 | 0.033 | 0.100 | 0.79 | 1.0017 |
//! | 2-D `Paper(Coarse / Medium / Fine)` | 231 / 372, 440 / 748, 1,509 / 2,769 | 0.40, 0.32, 0.33 | 0.071, 0.048, 0.025 | 0.122, 0.088, 0.046 | 0.40 | 1.0004 |
//! | `Uniform { spacing: 0.3 }` | 250 / 966 | 0.044 | 0.234 | 0.268 | 0.52 | 1.0122 |
//! | `Uniform { spacing: 0.21 }` | 663 / 2,964 | 0.015 | 0.163 | 0.186 | 0.47 | 1.0059 |
//! | `Uniform { spacing: 0.141 }` | 2,077 / 10,353 | 0.028 | 0.100 | 0.125 | 0.42 | 1.0027 |
//! | `Uniform { spacing: 0.03 }` | 203,516 / 1,178,381 (1.9 s alone, 27 s at load 13) | 0.007 | 0.021 | 0.027 | 0.47 | 1.0001 |
//!
//! # Output layout
//! [`Discretisation`]: `nodes[a]` (positions \[m\]), `points[p]` (MP positions \[m\]) and
//! `volumes[p]` ([m^D]), one array per field. Same `seed` -> bitwise-same output.

pub mod delaunay3;

use std::collections::HashMap;

use crate::solver::{Discretisation, Matrix, Vector};

pub use delaunay3::DelaunayError;

/// Mesh-generation errors; each names the offending value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    /// Only 2-D and 3-D are supported.
    #[error("dimension {dim} is not supported (only 2 or 3)")]
    UnsupportedDimension {
        /// The requested dimension.
        dim: usize,
    },
    /// The radius must be finite and > 0.
    #[error("ball radius {radius} m is invalid (must be finite and > 0)")]
    InvalidRadius {
        /// The radius given \[m\].
        radius: f64,
    },
    /// The centre must be finite.
    #[error("ball centre {center:?} has a non-finite coordinate")]
    InvalidCenter {
        /// The centre given \[m\].
        center: Vec<f64>,
    },
    /// The spacing must be finite, > 0, at most half the radius, and not so small that the
    /// mesh exceeds [`MAX_NODES`] nodes.
    #[error(
        "mesh spacing {spacing} m is invalid for radius {radius} m (must be in [{min:.3e}, {max:.3e}] m)"
    )]
    InvalidSpacing {
        /// The spacing given \[m\].
        spacing: f64,
        /// The ball radius \[m\].
        radius: f64,
        /// Smallest allowed spacing \[m\] (node-count limit).
        min: f64,
        /// Largest allowed spacing \[m\] (radius / 2).
        max: f64,
    },
    /// A graded mesh's boundary point count is above [`MAX_NODES`].
    #[error("surface_points {count} is too many (at most {max})")]
    TooManySurfacePoints {
        /// The count given.
        count: usize,
        /// [`MAX_NODES`].
        max: usize,
    },
    /// A graded mesh's margin must be finite, >= 0 and less than one radius (margin x spacing <
    /// radius).
    #[error(
        "margin {margin} (interior spacings) is invalid for interior spacing {spacing} m and radius {radius} m (must be >= 0 and < {max:.4e})"
    )]
    InvalidMargin {
        /// The margin given \[1\].
        margin: f64,
        /// The interior spacing \[m\].
        spacing: f64,
        /// The ball radius \[m\].
        radius: f64,
        /// The largest margin for this spacing (radius / spacing) \[1\].
        max: f64,
    },
    /// The de-duplication tolerance must be finite and >= 0.
    #[error("node de-duplication tolerance {tolerance} m is invalid (must be finite and >= 0)")]
    InvalidTolerance {
        /// The tolerance given \[m\].
        tolerance: f64,
    },
    /// The 2-D triangulation failed.
    #[error("2-D triangulation failed: {0}")]
    Triangulation2(String),
    /// The 3-D tetrahedralisation failed.
    #[error("3-D tetrahedralisation failed: {0}")]
    Triangulation3(#[from] DelaunayError),
    /// A simplex came out with a non-positive floating-point volume.
    #[error("simplex {index} has volume {volume:e} m^D (must be > 0)")]
    FlatSimplex {
        /// Index of the simplex.
        index: usize,
        /// Its volume [m^D].
        volume: f64,
    },
}

/// Largest node count [`ball`] will generate (about 1.2e7 MPs in 3-D).
pub const MAX_NODES: usize = 2_000_000;

/// The three mesh sizes of the seed paper's Table I.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PaperSize {
    /// 235 nodes, 593 MPs.
    Coarse,
    /// 442 nodes, 1,259 MPs.
    Medium,
    /// 1,510 nodes, 4,997 MPs.
    Fine,
}

/// Node-set parameters behind a [`PaperSize`], for a ball of radius 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperParameters {
    /// Number of boundary points (3-D sphere; in 2-D the circle gets the count that keeps the
    /// surface-to-interior spacing ratio).
    pub surface_points: usize,
    /// Interior lattice nearest-neighbour distance, in units of the radius.
    pub interior_spacing: f64,
    /// Distance kept between the interior lattice and the boundary, in units of the interior
    /// spacing.
    pub margin: f64,
}

impl PaperSize {
    /// Table I's (nodes, MPs).
    pub fn table_counts(self) -> (usize, usize) {
        match self {
            PaperSize::Coarse => (235, 593),
            PaperSize::Medium => (442, 1259),
            PaperSize::Fine => (1510, 4997),
        }
    }

    /// The node-set parameters, chosen by a scan of (surface points, interior spacing, margin)
    /// for the smallest error of the default scheme at kappa t = 0.2 with counts near Table I
    /// (docs/numerics.md#meshes): the interior lattice reaches within 0.1 spacing of
    /// the surface, and the surface has fewer points than before (180 / 340 / 1,150 against
    /// 220 / 400 / 1,183), which costs MPs: over seeds 0-99 the counts are nodes -12 % .. -9 %
    /// and MPs +1 % .. +13 % (coarse), -8 % .. -5 % and 0 % .. +10 % (medium), -3 % .. -2 % and
    /// 0 % .. +3 % (fine) of Table I; tests `paper_sizes_hit_table_i` (within 15 %) and
    /// `paper_lattice_reaches_the_surface`.
    pub fn parameters(self) -> PaperParameters {
        match self {
            PaperSize::Coarse => PaperParameters {
                surface_points: 180,
                interior_spacing: 0.53,
                margin: 0.1,
            },
            PaperSize::Medium => PaperParameters {
                surface_points: 340,
                interior_spacing: 0.4,
                margin: 0.1,
            },
            PaperSize::Fine => PaperParameters {
                surface_points: 1150,
                interior_spacing: 0.25,
                margin: 0.1,
            },
        }
    }
}

/// Which mesh of the ball to build.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BallMesh {
    /// A mesh with the node and MP counts of the paper's Table I (dense surface).
    Paper(PaperSize),
    /// Equal surface and interior spacing `spacing` \[m\] (nearest-node distance).
    Uniform {
        /// Target nearest-node distance \[m\]; in (0, R/2].
        spacing: f64,
    },
    /// A surface denser than the interior, given directly (the sizing of [`BallMesh::Paper`]
    /// for any counts): `surface_points` boundary points (sphere: Fibonacci; circle: equally
    /// spaced), an interior lattice of nearest-neighbour distance `interior_spacing` \[m\],
    /// kept `margin` interior spacings (dimensionless) inside the boundary. The seed paper's
    /// Secs. 3.2-3.3 discretisation (723 nodes / 2,215 MPs) is one of these
    /// (`config/scenes/hollow_cylinder.yaml`).
    Graded {
        /// Boundary points (>= D + 1).
        surface_points: usize,
        /// Interior lattice nearest-neighbour distance \[m\]; in (0, R/2].
        interior_spacing: f64,
        /// Gap between the lattice and the boundary, in interior spacings (finite, >= 0).
        margin: f64,
    },
}

/// Jitter amplitude of the interior lattice, per coordinate, in units of the spacing.
const JITTER: f64 = 0.1;
/// Margin between the interior lattice and the boundary for [`BallMesh::Uniform`], in units of
/// the spacing.
const UNIFORM_MARGIN: f64 = 0.8;

/// Build the initial discretisation of the ball (D = 3) or disc (D = 2) of radius `radius` \[m\]
/// about `center` \[m\]. Deterministic: the same arguments give bitwise the same output.
pub fn ball<const D: usize>(
    center: Vector<D>,
    radius: f64,
    kind: &BallMesh,
    seed: u64,
) -> Result<Discretisation<D>, MeshError> {
    if D != 2 && D != 3 {
        return Err(MeshError::UnsupportedDimension { dim: D });
    }
    if !(radius.is_finite() && radius > 0.0) {
        return Err(MeshError::InvalidRadius { radius });
    }
    if center.iter().any(|x| !x.is_finite()) {
        return Err(MeshError::InvalidCenter {
            center: center.iter().copied().collect(),
        });
    }
    // Parameters in units of the radius.
    let (n_surface, spacing, margin) = match *kind {
        BallMesh::Paper(size) => {
            let p = size.parameters();
            if D == 3 {
                (p.surface_points, p.interior_spacing, p.margin)
            } else {
                paper_disc(size)
            }
        }
        BallMesh::Uniform { spacing } => {
            let h = spacing / radius;
            let max = 0.5;
            // Node count ~ ball volume / (volume per lattice node).
            let per_node = if D == 3 {
                4.0 / (3.0 * 3f64.sqrt()) // BCC: 2 / a^3 with a = 2 h / sqrt(3)
            } else {
                0.5 * 3f64.sqrt()
            };
            let ball_volume = if D == 3 {
                4.0 / 3.0 * std::f64::consts::PI
            } else {
                std::f64::consts::PI
            };
            let min = (ball_volume / (per_node * MAX_NODES as f64)).powf(1.0 / D as f64);
            if !(h.is_finite() && h >= min && h <= max) {
                return Err(MeshError::InvalidSpacing {
                    spacing,
                    radius,
                    min: min * radius,
                    max: max * radius,
                });
            }
            let n = if D == 3 {
                (4.0 * std::f64::consts::PI / (0.5 * 3f64.sqrt() * h * h)).round() as usize
            } else {
                (2.0 * std::f64::consts::PI / h).round() as usize
            };
            (n, h, UNIFORM_MARGIN)
        }
        BallMesh::Graded {
            surface_points,
            interior_spacing,
            margin,
        } => {
            let h = interior_spacing / radius;
            // Interior nodes ~ volume / h^D: the same node-count limit as a uniform mesh.
            let min = (MAX_NODES as f64).powf(-1.0 / D as f64);
            // Each limit has its own error: one message for all three named the spacing even
            // when the spacing was fine (mesh/tests.rs, `graded_mesh_hits_the_channel_counts`).
            if !(h.is_finite() && h >= min && h <= 0.5) {
                return Err(MeshError::InvalidSpacing {
                    spacing: interior_spacing,
                    radius,
                    min: min * radius,
                    max: 0.5 * radius,
                });
            }
            if surface_points > MAX_NODES {
                return Err(MeshError::TooManySurfacePoints {
                    count: surface_points,
                    max: MAX_NODES,
                });
            }
            if !(margin.is_finite() && margin >= 0.0 && margin * h < 1.0) {
                return Err(MeshError::InvalidMargin {
                    margin,
                    spacing: interior_spacing,
                    radius,
                    max: 1.0 / h,
                });
            }
            (surface_points, h, margin)
        }
    };
    build(center, radius, n_surface, spacing, margin, seed)
}

/// 2-D counterpart of a paper size: the surface-to-interior spacing ratio of a sphere sizing
/// (surface spacing ~ sqrt(2 pi / (sqrt(3) n_s)) on the sphere) and Table I's node count.
/// Returns (boundary points, interior spacing, margin) for the unit disc.
///
/// The sphere sizing used here is the one the 3-D paper meshes had before they were retuned
/// for accuracy (docs/numerics.md#meshes): the 2-D discs were not part of that study, so they
/// are kept as they were (their results in docs/accuracy.md, the Peclet study, stay valid).
fn paper_disc(size: PaperSize) -> (usize, f64, f64) {
    use std::f64::consts::PI;
    let p = match size {
        PaperSize::Coarse => PaperParameters {
            surface_points: 220,
            interior_spacing: 0.52,
            margin: 0.6,
        },
        PaperSize::Medium => PaperParameters {
            surface_points: 400,
            interior_spacing: 0.4,
            margin: 0.55,
        },
        PaperSize::Fine => PaperParameters {
            surface_points: 1183,
            interior_spacing: 0.227,
            margin: 0.55,
        },
    };
    let surface_spacing = (4.0 * PI / (0.5 * 3f64.sqrt() * p.surface_points as f64)).sqrt();
    let ratio = surface_spacing / p.interior_spacing;
    let (nodes, _) = size.table_counts();
    // Node count of the disc for interior spacing h: boundary 2 pi / (ratio h) plus the
    // triangular lattice (sqrt(3)/2 h^2 per node) inside radius 1 - margin h; decreasing in h.
    let count = |h: f64| {
        2.0 * PI / (ratio * h)
            + PI * (1.0 - p.margin * h).max(0.0).powi(2) / (0.5 * 3f64.sqrt() * h * h)
    };
    let (mut lo, mut hi) = (1e-3, 0.5);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if count(mid) > nodes as f64 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let h = 0.5 * (lo + hi);
    ((2.0 * PI / (ratio * h)).round() as usize, h, p.margin)
}

/// Build from node-set parameters in units of the radius.
fn build<const D: usize>(
    center: Vector<D>,
    radius: f64,
    n_surface: usize,
    spacing: f64,
    margin: f64,
    seed: u64,
) -> Result<Discretisation<D>, MeshError> {
    let mut rng = fastrand::Rng::with_seed(seed);
    let mut unit: Vec<Vector<D>> = boundary_points::<D>(n_surface.max(D + 1));
    unit.extend(lattice_points::<D>(
        spacing,
        1.0 - margin * spacing,
        &mut rng,
    ));
    let simplices = triangulate(&unit)?;
    let polytope: f64 = simplices
        .chunks(D + 1)
        .map(|s| simplex_volume::<D>(&unit, s))
        .sum();
    let exact = ball_volume::<D>(1.0);
    let scale = (exact / polytope).powf(1.0 / D as f64);
    let nodes: Vec<Vector<D>> = unit.iter().map(|x| center + x * (scale * radius)).collect();
    let mut points = Vec::with_capacity(simplices.len() / (D + 1));
    let mut volumes = Vec::with_capacity(points.capacity());
    for (index, s) in simplices.chunks(D + 1).enumerate() {
        let volume = simplex_volume::<D>(&nodes, s);
        if volume.is_nan() || volume <= 0.0 {
            return Err(MeshError::FlatSimplex { index, volume });
        }
        let mut bary = Vector::<D>::zeros();
        for &a in s {
            bary += nodes[a];
        }
        points.push(bary / (D + 1) as f64);
        volumes.push(volume);
    }
    let boundary = boundary_facets::<D>(&nodes, &simplices);
    // Remove the last round-off from the sum (relative ~1e-16 per MP).
    let sum: f64 = volumes.iter().sum();
    let fix = ball_volume::<D>(radius) / sum;
    for v in &mut volumes {
        *v *= fix;
    }
    Ok(Discretisation {
        nodes,
        points,
        volumes,
        boundary,
    })
}

/// The facets of `simplices` (stride `D + 1`) that belong to one simplex only, flat with stride
/// `D`, each ordered so that its simplex with the reference point lies on the positive side:
/// segments counter-clockwise about the region in 2-D, triangles with outward normals in 3-D.
/// Their enclosed volume ([`crate::solver::enclosed_volume`]) is the mesh's.
fn boundary_facets<const D: usize>(nodes: &[Vector<D>], simplices: &[usize]) -> Vec<usize> {
    use std::collections::HashMap;
    let mut count: HashMap<Vec<usize>, (u32, Vec<usize>, usize)> = HashMap::new();
    for s in simplices.chunks(D + 1) {
        for skip in 0..=D {
            let facet: Vec<usize> = (0..=D).filter(|&i| i != skip).map(|i| s[i]).collect();
            let mut key = facet.clone();
            key.sort_unstable();
            let e = count.entry(key).or_insert((0, facet, s[skip]));
            e.0 += 1;
        }
    }
    let mut faces: Vec<(Vec<usize>, Vec<usize>)> = count
        .into_iter()
        .filter(|(_, (n, _, _))| *n == 1)
        .map(|(key, (_, mut facet, opposite))| {
            // The facet with its opposite (inner) vertex: positive volume in 2-D means the
            // inside is on the left (counter-clockwise); in 3-D a negative one means the
            // normal (b - a) x (c - a) points away from the inside.
            let mut s = facet.clone();
            s.push(opposite);
            let v = simplex_volume::<D>(nodes, &s);
            if (D == 2 && v < 0.0) || (D == 3 && v > 0.0) {
                facet.swap(0, 1);
            }
            (key, facet)
        })
        .collect();
    // HashMap order is random: sort for a deterministic discretisation.
    faces.sort_unstable_by(|a, b| a.0.cmp(&b.0));
    faces.into_iter().flat_map(|(_, f)| f).collect()
}

/// Exact volume of the `D`-ball of radius `radius` [m^D].
pub fn ball_volume<const D: usize>(radius: f64) -> f64 {
    match D {
        2 => std::f64::consts::PI * radius * radius,
        3 => 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3),
        _ => f64::NAN,
    }
}

/// Boundary points of the unit sphere (Fibonacci) or circle (equally spaced).
fn boundary_points<const D: usize>(n: usize) -> Vec<Vector<D>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            if D == 3 {
                let z = 1.0 - (2 * i + 1) as f64 / n as f64;
                let rho = (1.0 - z * z).max(0.0).sqrt();
                let phi = golden * i as f64;
                Vector::<D>::from_fn(|k, _| [rho * phi.cos(), rho * phi.sin(), z][k])
            } else {
                let phi = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                Vector::<D>::from_fn(|k, _| [phi.cos(), phi.sin(), 0.0][k])
            }
        })
        .collect()
}

/// Jittered BCC (3-D) or triangular (2-D) lattice points with nearest distance `h` inside the
/// ball of radius `r_max` about the origin.
fn lattice_points<const D: usize>(h: f64, r_max: f64, rng: &mut fastrand::Rng) -> Vec<Vector<D>> {
    let mut out = Vec::new();
    if r_max <= 0.0 {
        return out;
    }
    let offset = Vector::<D>::from_fn(|_, _| rng.f64() - 0.5);
    let mut push = |x: Vector<D>, rng: &mut fastrand::Rng| {
        let jitter = Vector::<D>::from_fn(|_, _| (2.0 * rng.f64() - 1.0) * JITTER * h);
        let y = x + jitter;
        if y.norm() <= r_max {
            out.push(y);
        }
    };
    if D == 3 {
        let a = 2.0 * h / 3f64.sqrt();
        let n = (r_max / a).ceil() as i64 + 2;
        for i in -n..=n {
            for j in -n..=n {
                for k in -n..=n {
                    for shift in [0.0, 0.5] {
                        let ijk = [i as f64, j as f64, k as f64];
                        let x = Vector::<D>::from_fn(|m, _| a * (ijk[m] + shift + offset[m]));
                        push(x, rng);
                    }
                }
            }
        }
    } else {
        let dy = 0.5 * 3f64.sqrt() * h;
        let n = (r_max / dy).ceil() as i64 + 2;
        for j in -n..=n {
            for i in -n..=n {
                let shift = if j.rem_euclid(2) == 1 { 0.5 } else { 0.0 };
                let xy = [
                    h * (i as f64 + shift + offset[0]),
                    dy * (j as f64 + offset[1]),
                ];
                push(Vector::<D>::from_fn(|m, _| xy[m]), rng);
            }
        }
    }
    out
}

/// Delaunay simplices of `nodes`, flat with stride `D + 1`, positively oriented.
fn triangulate<const D: usize>(nodes: &[Vector<D>]) -> Result<Vec<usize>, MeshError> {
    if D == 3 {
        let pts: Vec<[f64; 3]> = nodes.iter().map(|x| [x[0], x[1], x[2]]).collect();
        Ok(delaunay3::tetrahedralize(&pts)?.concat())
    } else {
        use spade::{DelaunayTriangulation, Point2, Triangulation};
        let pts: Vec<Point2<f64>> = nodes.iter().map(|x| Point2::new(x[0], x[1])).collect();
        let tri = DelaunayTriangulation::<Point2<f64>>::bulk_load_stable(pts)
            .map_err(|e| MeshError::Triangulation2(e.to_string()))?;
        if tri.num_vertices() != nodes.len() {
            return Err(MeshError::Triangulation2(format!(
                "{} of {} points are duplicates",
                nodes.len() - tri.num_vertices(),
                nodes.len()
            )));
        }
        Ok(tri
            .inner_faces()
            .flat_map(|f| f.vertices().map(|v| v.fix().index()))
            .collect())
    }
}

/// Volume of the simplex `s` (D + 1 indices into `nodes`) [m^D]; positive when positively
/// oriented.
fn simplex_volume<const D: usize>(nodes: &[Vector<D>], s: &[usize]) -> f64 {
    let x0 = nodes[s[0]];
    let m = Matrix::<D>::from_fn(|i, j| nodes[s[j + 1]][i] - x0[i]);
    match D {
        2 => 0.5 * (m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)]),
        3 => {
            let (a, b, c) = (m.column(0), m.column(1), m.column(2));
            (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]))
                / 6.0
        }
        _ => f64::NAN,
    }
}

/// Summary numbers of a discretisation, for the docs and the tests.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshQuality {
    /// Number of nodes.
    pub nodes: usize,
    /// Number of MPs.
    pub points: usize,
    /// Sum of MP volumes [m^D].
    pub volume_sum: f64,
    /// Smallest MP volume [m^D].
    pub v_min: f64,
    /// Mean MP volume [m^D].
    pub v_mean: f64,
    /// Smallest distance between two nodes \[m\] (eq. 46's Delta x at t = 0).
    pub h_min: f64,
    /// Median over nodes of the distance to the nearest other node \[m\].
    pub nearest_median: f64,
    /// Fraction of MPs farther than 0.8 R from the centre.
    pub outer_fraction: f64,
    /// Largest node distance from the centre, in units of R (the volume scale factor).
    pub max_node_radius: f64,
}

/// Quality numbers of `d`, a discretisation of the ball of radius `radius` about `center`.
pub fn quality<const D: usize>(
    d: &Discretisation<D>,
    center: Vector<D>,
    radius: f64,
) -> MeshQuality {
    let v_min = d.volumes.iter().copied().fold(f64::INFINITY, f64::min);
    let volume_sum: f64 = d.volumes.iter().sum();
    let mut nearest = nearest_distances(&d.nodes);
    let h_min = nearest.iter().copied().fold(f64::INFINITY, f64::min);
    nearest.sort_by(f64::total_cmp);
    let nearest_median = nearest.get(nearest.len() / 2).copied().unwrap_or(f64::NAN);
    let outer = d
        .points
        .iter()
        .filter(|x| (*x - center).norm() > 0.8 * radius)
        .count();
    MeshQuality {
        nodes: d.nodes.len(),
        points: d.points.len(),
        volume_sum,
        v_min,
        v_mean: volume_sum / d.volumes.len() as f64,
        h_min,
        nearest_median,
        outer_fraction: outer as f64 / d.points.len().max(1) as f64,
        max_node_radius: d
            .nodes
            .iter()
            .map(|x| (x - center).norm() / radius)
            .fold(0.0, f64::max),
    }
}

/// A uniform grid of cell size `cell` over points, for neighbour queries.
struct Grid<const D: usize> {
    cell: f64,
    cells: HashMap<[i64; D], Vec<usize>>,
}

impl<const D: usize> Grid<D> {
    fn new(points: &[Vector<D>], cell: f64) -> Self {
        let mut cells: HashMap<[i64; D], Vec<usize>> = HashMap::new();
        for (i, x) in points.iter().enumerate() {
            cells.entry(Self::key_of(x, cell)).or_default().push(i);
        }
        Grid { cell, cells }
    }

    fn key_of(x: &Vector<D>, cell: f64) -> [i64; D] {
        std::array::from_fn(|k| (x[k] / cell).floor() as i64)
    }

    /// Calls `f` on every point index in the cells within Chebyshev ring `ring` of `x`'s cell.
    fn ring(&self, x: &Vector<D>, ring: i64, f: &mut impl FnMut(usize)) {
        let base = Self::key_of(x, self.cell);
        let side = 2 * ring + 1;
        let total = side.pow(D as u32);
        for code in 0..total {
            let mut c = code;
            let mut off = [0i64; D];
            for o in off.iter_mut() {
                *o = c % side - ring;
                c /= side;
            }
            if off.iter().map(|o| o.abs()).max().unwrap_or(0) != ring {
                continue;
            }
            let key: [i64; D] = std::array::from_fn(|k| base[k] + off[k]);
            if let Some(list) = self.cells.get(&key) {
                for &i in list {
                    f(i);
                }
            }
        }
    }
}

/// Distance from each point to its nearest other point \[m\] (infinite for a lone point).
fn nearest_distances<const D: usize>(points: &[Vector<D>]) -> Vec<f64> {
    if points.len() < 2 {
        return vec![f64::INFINITY; points.len()];
    }
    let (lo, hi) = points.iter().fold(
        (
            Vector::<D>::repeat(f64::INFINITY),
            Vector::<D>::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), x| (lo.inf(x), hi.sup(x)),
    );
    let extent = (hi - lo).max().max(f64::MIN_POSITIVE);
    let cell = extent / (points.len() as f64).powf(1.0 / D as f64);
    let grid = Grid::new(points, cell);
    let span = grid_span::<D>(&grid);
    points
        .iter()
        .enumerate()
        .map(|(i, x)| {
            let mut best = f64::INFINITY;
            let mut ring = 0;
            // Points in ring k or beyond are at least (k - 1) cell away: once rings
            // 0 .. ring - 1 are done, nothing unvisited can beat best <= (ring - 1) cell.
            while best > (ring - 1) as f64 * cell && ring <= span {
                grid.ring(x, ring, &mut |j| {
                    if j != i {
                        best = best.min((points[j] - x).norm());
                    }
                });
                ring += 1;
            }
            best
        })
        .collect()
}

fn grid_span<const D: usize>(grid: &Grid<D>) -> i64 {
    let mut lo = [i64::MAX; D];
    let mut hi = [i64::MIN; D];
    for k in grid.cells.keys() {
        for d in 0..D {
            lo[d] = lo[d].min(k[d]);
            hi[d] = hi[d].max(k[d]);
        }
    }
    (0..D).map(|d| hi[d] - lo[d]).max().unwrap_or(0) + 1
}

/// Merge nodes closer than `tolerance` \[m\] (coincident nodes give eq. 46 a zero spacing and
/// dt = 0, docs/numerics.md#meshes). Greedy in index order: each node maps to the first
/// earlier kept node within `tolerance`, or is kept. Returns the kept nodes (in their original
/// order) and, for every input node, the index of the kept node it maps to.
pub fn dedup_nodes<const D: usize>(
    nodes: &[Vector<D>],
    tolerance: f64,
) -> Result<(Vec<Vector<D>>, Vec<usize>), MeshError> {
    if !(tolerance.is_finite() && tolerance >= 0.0) {
        return Err(MeshError::InvalidTolerance { tolerance });
    }
    let mut kept: Vec<Vector<D>> = Vec::new();
    let mut map = Vec::with_capacity(nodes.len());
    // Cell size: the tolerance (any merge partner is in the adjacent cells); for tolerance 0,
    // exact equality via the bit pattern.
    let cell = if tolerance > 0.0 { tolerance } else { 1.0 };
    let mut cells: HashMap<[i64; D], Vec<usize>> = HashMap::new();
    for x in nodes {
        let base: [i64; D] = std::array::from_fn(|k| (x[k] / cell).floor() as i64);
        let mut found: Option<usize> = None;
        let total = 3i64.pow(D as u32);
        for code in 0..total {
            let mut c = code;
            let key: [i64; D] = std::array::from_fn(|k| {
                let o = c % 3 - 1;
                c /= 3;
                base[k] + o
            });
            if let Some(list) = cells.get(&key) {
                for &j in list {
                    let hit = if tolerance > 0.0 {
                        (kept[j] - x).norm() <= tolerance
                    } else {
                        kept[j] == *x
                    };
                    if hit && found.is_none_or(|f| j < f) {
                        found = Some(j);
                    }
                }
            }
        }
        match found {
            Some(j) => map.push(j),
            None => {
                cells.entry(base).or_default().push(kept.len());
                map.push(kept.len());
                kept.push(*x);
            }
        }
    }
    Ok((kept, map))
}

#[cfg(test)]
mod tests;
