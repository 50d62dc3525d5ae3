//! Bowyer-Watson Delaunay tetrahedralisation in 3-D with Shewchuk's adaptive exact predicates
//! (`robust::orient3d`, `robust::insphere`).
//!
//! Algorithm (Bowyer 1981, Watson 1981): start from a super-tetrahedron that contains every
//! point; insert the points one by one in Morton (Z-curve) order; for each point locate a
//! tetrahedron that contains it by a visibility walk from the last tetrahedron created, grow the
//! cavity of all tetrahedra whose circumsphere strictly contains the point (breadth-first over
//! face neighbours; the cavity of a Delaunay triangulation is connected and star-shaped), and
//! re-triangulate it by joining the point to the cavity's boundary faces. At the end every
//! tetrahedron with a super vertex is dropped.
//!
//! Exactness: both predicates are exact for any `f64` input, so the result is the Delaunay
//! triangulation of the input plus the four super vertices. The super vertices sit
//! `SUPER_SCALE` = 1e4 bounding-box sizes away; a tetrahedron of the true Delaunay triangulation
//! is lost only if its circumsphere reaches them, i.e. a hull tetrahedron with a circumradius
//! above ~1e4 box sizes (a flat surface sliver). The caller checks that the union of the
//! returned tetrahedra is convex (`boundary_is_convex`).
//!
//! Storage: `verts` (one array of positions), `tets` (four vertex ids and four face neighbours,
//! neighbour `k` across the face opposite vertex `k`; `NONE` on the outer hull), dead slots
//! recycled through a free list. Every live tetrahedron is positively oriented
//! (`orient3d(v0, v1, v2, v3) > 0` in `robust`'s sign convention).

use std::collections::HashMap;

use robust::{Coord3D, insphere, orient3d};

const NONE: u32 = u32::MAX;
/// Distance of the super vertices from the box centre, in bounding-box sizes.
const SUPER_SCALE: f64 = 1.0e4;

/// A failure of the tetrahedralisation (only on degenerate input).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DelaunayError {
    /// Fewer than 4 points, or all points coplanar.
    #[error("cannot tetrahedralise {count} points: need at least 4 points not all coplanar")]
    TooFewPoints {
        /// Number of points given.
        count: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("point {index} has a non-finite coordinate {value:?}")]
    NonFinite {
        /// Index of the point.
        index: usize,
        /// Its coordinates.
        value: [f64; 3],
    },
    /// The point coincides with an already inserted one (de-duplicate first).
    #[error("point {index} at {value:?} coincides with an earlier point")]
    Duplicate {
        /// Index of the point.
        index: usize,
        /// Its coordinates.
        value: [f64; 3],
    },
    /// Inserting the point would have created a flat tetrahedron (cannot happen with exact
    /// predicates on points in general position; reported rather than trusted).
    #[error("inserting point {index} at {value:?} created a flat tetrahedron")]
    Flat {
        /// Index of the point.
        index: usize,
        /// Its coordinates.
        value: [f64; 3],
    },
}

#[derive(Clone, Copy)]
struct Tet {
    v: [u32; 4],
    n: [u32; 4],
}

fn c3(p: &[f64; 3]) -> Coord3D<f64> {
    Coord3D {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn orient(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3], d: &[f64; 3]) -> f64 {
    orient3d(c3(a), c3(b), c3(c), c3(d))
}

/// Morton code of a point quantised to a 2^10 grid over the bounding box.
fn morton(p: &[f64; 3], lo: &[f64; 3], inv: f64) -> u32 {
    let mut code = 0u32;
    let q: [u32; 3] = std::array::from_fn(|i| (((p[i] - lo[i]) * inv).clamp(0.0, 1023.0)) as u32);
    for bit in 0..10 {
        for (axis, qa) in q.iter().enumerate() {
            code |= ((qa >> bit) & 1) << (3 * bit + axis);
        }
    }
    code
}

struct Builder {
    verts: Vec<[f64; 3]>,
    tets: Vec<Tet>,
    alive: Vec<bool>,
    free: Vec<u32>,
    stamp: Vec<u32>,
    generation: u32,
    last: u32,
}

/// Stamp values: `2 g` = in the cavity of insertion `g`, `2 g + 1` = tested and rejected.
impl Builder {
    fn point(&self, t: &Tet, k: usize) -> &[f64; 3] {
        &self.verts[t.v[k] as usize]
    }

    fn alloc(&mut self, t: Tet) -> u32 {
        if let Some(id) = self.free.pop() {
            self.tets[id as usize] = t;
            self.alive[id as usize] = true;
            id
        } else {
            self.tets.push(t);
            self.alive.push(true);
            self.stamp.push(0);
            (self.tets.len() - 1) as u32
        }
    }

    fn in_sphere(&self, t: u32, p: &[f64; 3]) -> f64 {
        let t = &self.tets[t as usize];
        insphere(
            c3(self.point(t, 0)),
            c3(self.point(t, 1)),
            c3(self.point(t, 2)),
            c3(self.point(t, 3)),
            c3(p),
        )
    }

    /// Orientation of the tetrahedron `t` with vertex `k` replaced by `p`: negative iff `p` lies
    /// strictly beyond the face opposite vertex `k`.
    fn side(&self, t: u32, k: usize, p: &[f64; 3]) -> f64 {
        let t = &self.tets[t as usize];
        let mut q = [
            self.point(t, 0),
            self.point(t, 1),
            self.point(t, 2),
            self.point(t, 3),
        ];
        q[k] = p;
        orient(q[0], q[1], q[2], q[3])
    }

    /// Visibility walk from `self.last` to a tetrahedron containing `p` (closed).
    fn locate(&self, p: &[f64; 3], salt: usize) -> u32 {
        let mut t = self.last;
        let live = self.tets.len();
        'walk: for step in 0..live {
            for j in 0..4 {
                // Rotate the order of the faces tried so that the walk cannot cycle.
                let k = (j + salt + step) % 4;
                if self.side(t, k, p) < 0.0 {
                    let next = self.tets[t as usize].n[k];
                    if next != NONE {
                        t = next;
                        continue 'walk;
                    }
                }
            }
            return t;
        }
        // Fallback (never seen): scan every live tetrahedron.
        (0..self.tets.len() as u32)
            .find(|&t| self.alive[t as usize] && (0..4).all(|k| self.side(t, k, p) >= 0.0))
            .unwrap_or(self.last)
    }

    fn insert(&mut self, index: usize, vid: u32) -> Result<(), DelaunayError> {
        let p = self.verts[vid as usize];
        let start = self.locate(&p, index);
        if self.in_sphere(start, &p) <= 0.0 {
            return Err(DelaunayError::Duplicate { index, value: p });
        }
        self.generation += 1;
        let (in_cavity, rejected) = (2 * self.generation, 2 * self.generation + 1);
        let mut cavity = vec![start];
        self.stamp[start as usize] = in_cavity;
        // Boundary faces: (new vertex array, outer neighbour, slot of the old tet in it, k).
        let mut faces: Vec<([u32; 4], u32, usize, usize)> = Vec::new();
        let mut i = 0;
        while i < cavity.len() {
            let t = cavity[i];
            i += 1;
            for k in 0..4 {
                let nb = self.tets[t as usize].n[k];
                let inside = nb != NONE
                    && (self.stamp[nb as usize] == in_cavity
                        || (self.stamp[nb as usize] != rejected && {
                            let hit = self.in_sphere(nb, &p) > 0.0;
                            self.stamp[nb as usize] = if hit { in_cavity } else { rejected };
                            if hit {
                                cavity.push(nb);
                            }
                            hit
                        }));
                if !inside {
                    let mut v = self.tets[t as usize].v;
                    v[k] = vid;
                    let slot = if nb == NONE {
                        0
                    } else {
                        self.tets[nb as usize]
                            .n
                            .iter()
                            .position(|&x| x == t)
                            .expect("face neighbours are symmetric")
                    };
                    faces.push((v, nb, slot, k));
                }
            }
        }
        for &t in &cavity {
            self.alive[t as usize] = false;
            self.free.push(t);
        }
        let mut edges: HashMap<(u32, u32), (u32, usize)> = HashMap::with_capacity(faces.len() * 2);
        for (v, nb, slot, k) in faces {
            let [a, b, c, d] = v.map(|x| &self.verts[x as usize]);
            if orient(a, b, c, d) <= 0.0 {
                return Err(DelaunayError::Flat { index, value: p });
            }
            let mut n = [NONE; 4];
            n[k] = nb;
            let id = self.alloc(Tet { v, n });
            if nb != NONE {
                self.tets[nb as usize].n[slot] = id;
            }
            for j in (0..4).filter(|&j| j != k) {
                // The face opposite vertex j contains p; key it by its two other vertices.
                let mut others = (0..4).filter(|&m| m != j && m != k).map(|m| v[m]);
                let (x, y) = (others.next().unwrap_or(NONE), others.next().unwrap_or(NONE));
                let key = (x.min(y), x.max(y));
                if let Some((other, oj)) = edges.remove(&key) {
                    self.tets[id as usize].n[j] = other;
                    self.tets[other as usize].n[oj] = id;
                } else {
                    edges.insert(key, (id, j));
                }
            }
            self.last = id;
        }
        Ok(())
    }
}

/// Delaunay tetrahedralisation of `points` (distinct, not all coplanar). Returns tetrahedra
/// `[a, b, c, d]` with positive signed volume `det[b - a, c - a, d - a] / 6` as indices into `points`, in a deterministic order.
pub fn tetrahedralize(points: &[[f64; 3]]) -> Result<Vec<[usize; 4]>, DelaunayError> {
    if points.len() < 4 {
        return Err(DelaunayError::TooFewPoints {
            count: points.len(),
        });
    }
    if let Some((index, p)) = points
        .iter()
        .enumerate()
        .find(|(_, p)| p.iter().any(|x| !x.is_finite()))
    {
        return Err(DelaunayError::NonFinite { index, value: *p });
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for i in 0..3 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    let size = (0..3)
        .map(|i| hi[i] - lo[i])
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let centre: [f64; 3] = std::array::from_fn(|i| 0.5 * (lo[i] + hi[i]));
    let s = SUPER_SCALE * size;
    let mut verts = points.to_vec();
    let n = points.len() as u32;
    for sign in [
        [1.0, 1.0, 1.0],
        [1.0, -1.0, -1.0],
        [-1.0, 1.0, -1.0],
        [-1.0, -1.0, 1.0],
    ] {
        verts.push(std::array::from_fn(|i| centre[i] + s * sign[i]));
    }
    let mut v0 = [n, n + 1, n + 2, n + 3];
    let [a, b, c, d] = v0.map(|x| &verts[x as usize]);
    if orient(a, b, c, d) < 0.0 {
        v0.swap(0, 1);
    }
    let mut builder = Builder {
        verts,
        tets: vec![Tet {
            v: v0,
            n: [NONE; 4],
        }],
        alive: vec![true],
        free: Vec::new(),
        stamp: vec![0],
        generation: 0,
        last: 0,
    };
    let inv = 1023.0 / size;
    let mut order: Vec<(u32, usize)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| (morton(p, &lo, inv), i))
        .collect();
    order.sort_unstable();
    for (_, i) in order {
        builder.insert(i, i as u32)?;
    }
    let tets: Vec<[usize; 4]> = builder
        .tets
        .iter()
        .zip(&builder.alive)
        .filter(|(t, alive)| **alive && t.v.iter().all(|&x| x < n))
        // robust's positive orientation is det[b - a, c - a, d - a] < 0; swap two vertices so
        // that the returned tetrahedra have positive signed volume in the usual convention.
        .map(|(t, _)| [t.v[1], t.v[0], t.v[2], t.v[3]].map(|x| x as usize))
        .collect();
    if tets.is_empty() {
        return Err(DelaunayError::TooFewPoints {
            count: points.len(),
        });
    }
    Ok(tets)
}

/// Whether the union of the positively oriented `tets` is a convex polytope: every pair of
/// boundary faces sharing an edge bends inward (local convexity of a closed surface implies
/// global convexity). Exact (orient3d).
pub fn boundary_is_convex(points: &[[f64; 3]], tets: &[[usize; 4]]) -> bool {
    // Oriented boundary faces (outward normal by the right-hand rule after the swap below).
    let mut face_count: HashMap<[usize; 3], usize> = HashMap::new();
    let mut faces: Vec<([usize; 3], usize)> = Vec::new();
    for t in tets {
        for k in 0..4 {
            let mut f = [0usize; 3];
            let mut m = 0;
            for (j, &x) in t.iter().enumerate() {
                if j != k {
                    f[m] = x;
                    m += 1;
                }
            }
            let mut key = f;
            key.sort_unstable();
            *face_count.entry(key).or_insert(0) += 1;
            faces.push((f, t[k]));
        }
    }
    let boundary: Vec<&([usize; 3], usize)> = faces
        .iter()
        .filter(|(f, _)| {
            let mut key = *f;
            key.sort_unstable();
            face_count[&key] == 1
        })
        .collect();
    // Edge -> the boundary faces holding it.
    let mut by_edge: HashMap<(usize, usize), Vec<usize>> = HashMap::new();
    for (i, (f, _)) in boundary.iter().enumerate() {
        for e in 0..3 {
            let (a, b) = (f[e], f[(e + 1) % 3]);
            by_edge.entry((a.min(b), a.max(b))).or_default().push(i);
        }
    }
    by_edge.values().all(|list| {
        list.len() == 2 && {
            let (fa, apex_a) = boundary[list[0]];
            let (fb, _) = boundary[list[1]];
            // The vertex of face b not on the shared edge must lie on the inner side of face a
            // (the side of face a's own tetrahedron apex), or on its plane.
            let other = *fb.iter().find(|x| !fa.contains(x)).unwrap_or(&fb[0]);
            let [p, q, r] = fa.map(|x| &points[x]);
            let apex_side = orient(p, q, r, &points[*apex_a]);
            let other_side = orient(p, q, r, &points[other]);
            apex_side * other_side >= 0.0
        }
    })
}
