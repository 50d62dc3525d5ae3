//! Containers (the domain Omega) and the Neumann condition by node projection (seed paper, Sec. 3).
//!
//! The paper enforces the zero-flux (Neumann) condition "by controlling the position of the nodes:
//! nodes exiting the domain are repositioned on the boundary" (Sec. 3, after eq. 46). Here that is
//! [`Container::project`]: the closest point of the closed container, the identity (bitwise) for a
//! point already inside, and a point that [`Container::contains`] accepts for any finite input.
//!
//! Shapes, in the scene's coordinates (the paper's cylinders have their axis on z through the
//! origin):
//!
//! ```text
//!   Ball        |x - c| <= R                        (sphere in 3-D, disc in 2-D)
//!   Annulus     R_i <= |x - c| <= R_o               (2-D; concave inner wall)
//!   Box         min_k <= x_k <= max_k               (any D)
//!   Cylinder    r <= R,           z_min <= z <= z_max   (3-D, r = sqrt(x^2 + y^2): the bucket)
//!   SquareRing  R_i <= r <= R_o,  z_min <= z <= z_max   (3-D hollow cylinder; concave inner wall)
//!
//!   meridian half-plane (r >= 0, z) of the two solids of revolution:
//!
//!        z_max  +-----------+        +------+
//!               | Cylinder  |        | Ring |
//!        z_min  +-----------+        +------+
//!               0           R        R_i    R_o
//! ```
//!
//! For the two solids of revolution every distance and closest point is computed in the meridian
//! half-plane of the point: the closest point of a body of revolution to x lies in the half-plane
//! through the axis and x (for x off the axis, |x - y|^2 = r^2 + r'^2 - 2 r r' cos(dtheta) + dz^2
//! is smallest at dtheta = 0), and there the cross section is a rectangle, whose closest point is
//! the component-wise clamp. On the axis every azimuth is equally close; we take +x.

use super::types::Vector;

/// A container that is not well defined; the message names the field and the limit.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ContainerError {
    /// A parameter is NaN or infinite.
    #[error("container {shape}: {field} must be finite, got {value}")]
    NonFinite {
        /// Shape name.
        shape: &'static str,
        /// Parameter name.
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A radius is zero or negative.
    #[error("container {shape}: {field} must be > 0 m, got {value} m")]
    NonPositive {
        /// Shape name.
        shape: &'static str,
        /// Parameter name.
        field: &'static str,
        /// The offending value \[m\].
        value: f64,
    },
    /// The lower bound of a range is not strictly below its upper bound.
    #[error("container {shape}: {lower} = {min} m must be < {upper} = {max} m")]
    EmptyRange {
        /// Shape name.
        shape: &'static str,
        /// Name of the lower bound.
        lower: &'static str,
        /// Name of the upper bound.
        upper: &'static str,
        /// Lower bound \[m\].
        min: f64,
        /// Upper bound \[m\].
        max: f64,
    },
    /// A 3-D-only shape used in a scene of another dimension.
    #[error("container {shape} exists only in 3-D, the scene is {dim}-D")]
    ThreeDOnly {
        /// Shape name.
        shape: &'static str,
        /// The scene's dimension.
        dim: usize,
    },
    /// A 2-D-only shape used in a scene of another dimension.
    #[error("container {shape} exists only in 2-D, the scene is {dim}-D")]
    TwoDOnly {
        /// Shape name.
        shape: &'static str,
        /// The scene's dimension.
        dim: usize,
    },
}

/// The closed domain Omega in which nodes (and material points) must stay.
///
/// Build it, then call [`Container::validate`] once; the geometric methods assume a valid
/// container (they never panic, but give meaningless numbers for an invalid one). All lengths in
/// metres.
#[derive(Clone, Debug, PartialEq)]
pub enum Container<const D: usize> {
    /// No wall: projection is the identity.
    Unbounded,
    /// Sphere (3-D) or disc (2-D): |x - center| <= radius.
    Ball {
        /// Centre \[m\].
        center: Vector<D>,
        /// Radius \[m\], > 0.
        radius: f64,
    },
    /// Solid circular cylinder with its axis on z through the origin (3-D only; the paper's
    /// bucket, Sec. 3.3): sqrt(x^2 + y^2) <= radius, z_min <= z <= z_max.
    Cylinder {
        /// Radius \[m\], > 0.
        radius: f64,
        /// Bottom plane \[m\].
        z_min: f64,
        /// Top plane \[m\], > z_min.
        z_max: f64,
    },
    /// Hollow cylinder with rectangular (the paper's: square) cross section, axis on z through the
    /// origin (3-D only; the paper's "circular channel of square cross section", Sec. 3.2):
    /// inner_radius <= sqrt(x^2 + y^2) <= outer_radius, z_min <= z <= z_max. The inner wall is
    /// concave.
    SquareRing {
        /// Radius of the (concave) inner wall \[m\], > 0.
        inner_radius: f64,
        /// Radius of the outer wall \[m\], > inner_radius.
        outer_radius: f64,
        /// Bottom plane \[m\].
        z_min: f64,
        /// Top plane \[m\], > z_min.
        z_max: f64,
    },
    /// Annulus (2-D only): inner_radius <= |x - center| <= outer_radius. The inner wall is concave.
    Annulus {
        /// Centre \[m\].
        center: Vector<D>,
        /// Radius of the (concave) inner wall \[m\], > 0.
        inner_radius: f64,
        /// Radius of the outer wall \[m\], > inner_radius.
        outer_radius: f64,
    },
    /// Axis-aligned box (any D): min_k <= x_k <= max_k.
    Box {
        /// Lower corner \[m\].
        min: Vector<D>,
        /// Upper corner \[m\], > min in every component.
        max: Vector<D>,
    },
}

/// Euclidean norm without overflow or underflow in the squares (`hypot` chain).
fn norm<const D: usize>(v: &Vector<D>) -> f64 {
    v.iter().fold(0.0_f64, |acc, &c| acc.hypot(c))
}

/// Distance from the z axis. Every method uses this one function, so that `contains` and
/// `project` agree to the last bit.
fn radial<const D: usize>(x: &Vector<D>) -> f64 {
    if D >= 2 { x[0].hypot(x[1]) } else { x[0].abs() }
}

/// The square of [`radial`]'s distance, rounded (for [`Side`]).
fn radial_squared<const D: usize>(x: &Vector<D>) -> f64 {
    if D >= 2 {
        x[0] * x[0] + x[1] * x[1]
    } else {
        x[0] * x[0]
    }
}

/// Which side of a radius `r` a distance lies on, decided from its rounded square `s` where
/// that is unambiguous, and from the distance itself (`exact`: [`norm`] or [`radial`], the
/// `hypot` chain that `project` uses) only within a relative `1e-12` of `r`. So `contains`
/// answers exactly as comparing `exact()` with `r` would, bit for bit, without a `hypot` for the
/// points away from the wall (the disc's `contains` was 6 % of a disc_2d step, mostly `hypot`).
///
/// Why the shortcut cannot disagree: `s` (at most 3 squares summed) is within `4e-16` relative
/// of the true squared distance and `r * r` within `1.2e-16` of `r^2`; so `s <= r^2 (1 - 1e-12)`
/// puts the true distance below `r (1 - 4e-13)`, and the `hypot` chain (at most 3 roundings of
/// under 1 ulp each, `7e-16`) cannot lift it to `r`; the other side likewise. Requires a normal
/// `r * r` (no underflow to subnormals, no overflow) and a finite `s`; otherwise, and for NaN,
/// the exact comparison.
struct Side {
    s: f64,
}

impl Side {
    const MARGIN: f64 = 1e-12;

    /// `exact() <= r`.
    #[inline]
    fn at_most(&self, r: f64, exact: impl FnOnce() -> f64) -> bool {
        let r2 = r * r;
        if r2.is_normal() && self.s.is_finite() {
            if self.s <= r2 * (1.0 - Self::MARGIN) {
                return true;
            }
            if self.s >= r2 * (1.0 + Self::MARGIN) {
                return false;
            }
        }
        exact() <= r
    }

    /// `exact() >= r`.
    #[inline]
    fn at_least(&self, r: f64, exact: impl FnOnce() -> f64) -> bool {
        let r2 = r * r;
        if r2.is_normal() && self.s.is_finite() {
            if self.s >= r2 * (1.0 + Self::MARGIN) {
                return true;
            }
            if self.s <= r2 * (1.0 - Self::MARGIN) {
                return false;
            }
        }
        exact() >= r
    }
}

/// The z coordinate (0 below 3-D, where the 3-D-only shapes are rejected by `validate`).
fn z_of<const D: usize>(x: &Vector<D>) -> f64 {
    if D >= 3 { x[2] } else { 0.0 }
}

/// Signed distance and its gradient for an axis-aligned box centred at the origin with half
/// extents `h`, at the point `p` (the standard exact box SDF). The gradient is the outward unit
/// normal of the nearest face / edge / corner.
fn box_sdf<const N: usize>(p: [f64; N], h: [f64; N]) -> (f64, [f64; N]) {
    let sign = |v: f64| if v < 0.0 { -1.0 } else { 1.0 };
    let q: [f64; N] = std::array::from_fn(|k| p[k].abs() - h[k]);
    let outside = q.iter().fold(0.0_f64, |acc, &qk| acc.hypot(qk.max(0.0)));
    if outside > 0.0 {
        let g = std::array::from_fn(|k| sign(p[k]) * q[k].max(0.0) / outside);
        (outside, g)
    } else {
        let mut kmax = 0;
        for k in 1..N {
            if q[k] > q[kmax] {
                kmax = k;
            }
        }
        let g = std::array::from_fn(|k| if k == kmax { sign(p[k]) } else { 0.0 });
        (q[kmax], g)
    }
}

/// Finds a scale factor near `s` for which `make(s)` satisfies `ok`, stepping `s` in direction
/// `dir` (-1 shrinks, +1 grows) by geometrically growing multiples of the machine epsilon; falls
/// back to `safe` (a point known to be inside). Rounding in `c + d * s` can leave the analytic
/// boundary point a few ulps outside; this makes `contains(project(x))` hold exactly.
fn settle<const D: usize>(
    s: f64,
    dir: f64,
    make: impl Fn(f64) -> Vector<D>,
    ok: impl Fn(&Vector<D>) -> bool,
    safe: Vector<D>,
) -> Vector<D> {
    let mut s = s;
    let mut k = 1.0;
    // 60 doublings take k * eps past 1: far more than any rounding can need.
    for _ in 0..60 {
        let y = make(s);
        if ok(&y) {
            return y;
        }
        s *= 1.0 + dir * k * f64::EPSILON;
        k *= 2.0;
    }
    safe
}

impl<const D: usize> Container<D> {
    /// Shape name as used in messages and scene files.
    pub fn kind(&self) -> &'static str {
        match self {
            Container::Unbounded => "unbounded",
            Container::Ball { .. } => "ball",
            Container::Cylinder { .. } => "cylinder",
            Container::SquareRing { .. } => "square_ring",
            Container::Annulus { .. } => "annulus",
            Container::Box { .. } => "box",
        }
    }

    /// Checks every parameter: finite, radii > 0, inner < outer, min < max, and the shape exists in
    /// dimension `D` (cylinder and square ring: 3-D only; annulus: 2-D only; D must be 2 or 3 for
    /// everything but `Unbounded` and `Box`).
    pub fn validate(&self) -> Result<(), ContainerError> {
        let shape = self.kind();
        let finite = |field: &'static str, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(ContainerError::NonFinite {
                    shape,
                    field,
                    value,
                })
            }
        };
        let positive = |field: &'static str, value: f64| {
            finite(field, value)?;
            if value > 0.0 {
                Ok(())
            } else {
                Err(ContainerError::NonPositive {
                    shape,
                    field,
                    value,
                })
            }
        };
        let range = |lower: &'static str, upper: &'static str, min: f64, max: f64| {
            finite(lower, min)?;
            finite(upper, max)?;
            if min < max {
                Ok(())
            } else {
                Err(ContainerError::EmptyRange {
                    shape,
                    lower,
                    upper,
                    min,
                    max,
                })
            }
        };
        let vector =
            |field: &'static str, v: &Vector<D>| v.iter().try_for_each(|&c| finite(field, c));
        const AXES: [(&str, &str); 3] =
            [("min.x", "max.x"), ("min.y", "max.y"), ("min.z", "max.z")];
        match self {
            Container::Unbounded => Ok(()),
            Container::Ball { center, radius } => {
                vector("center", center)?;
                positive("radius", *radius)
            }
            Container::Cylinder {
                radius,
                z_min,
                z_max,
            } => {
                if D != 3 {
                    return Err(ContainerError::ThreeDOnly { shape, dim: D });
                }
                positive("radius", *radius)?;
                range("z_min", "z_max", *z_min, *z_max)
            }
            Container::SquareRing {
                inner_radius,
                outer_radius,
                z_min,
                z_max,
            } => {
                if D != 3 {
                    return Err(ContainerError::ThreeDOnly { shape, dim: D });
                }
                positive("inner_radius", *inner_radius)?;
                positive("outer_radius", *outer_radius)?;
                range("inner_radius", "outer_radius", *inner_radius, *outer_radius)?;
                range("z_min", "z_max", *z_min, *z_max)
            }
            Container::Annulus {
                center,
                inner_radius,
                outer_radius,
            } => {
                if D != 2 {
                    return Err(ContainerError::TwoDOnly { shape, dim: D });
                }
                vector("center", center)?;
                positive("inner_radius", *inner_radius)?;
                positive("outer_radius", *outer_radius)?;
                range("inner_radius", "outer_radius", *inner_radius, *outer_radius)
            }
            Container::Box { min, max } => {
                for k in 0..D {
                    let (lo, hi) = AXES.get(k).copied().unwrap_or(("min", "max"));
                    range(lo, hi, min[k], max[k])?;
                }
                Ok(())
            }
        }
    }

    /// Whether `x` lies in the closed container (walls included).
    pub fn contains(&self, x: &Vector<D>) -> bool {
        match self {
            Container::Unbounded => true,
            Container::Ball { center, radius } => {
                let d = x - center;
                Side {
                    s: d.norm_squared(),
                }
                .at_most(*radius, || norm(&d))
            }
            Container::Cylinder {
                radius,
                z_min,
                z_max,
            } => {
                let z = z_of(x);
                *z_min <= z
                    && z <= *z_max
                    && Side {
                        s: radial_squared(x),
                    }
                    .at_most(*radius, || radial(x))
            }
            Container::SquareRing {
                inner_radius,
                outer_radius,
                z_min,
                z_max,
            } => {
                let z = z_of(x);
                let side = Side {
                    s: radial_squared(x),
                };
                *z_min <= z
                    && z <= *z_max
                    && side.at_least(*inner_radius, || radial(x))
                    && side.at_most(*outer_radius, || radial(x))
            }
            Container::Annulus {
                center,
                inner_radius,
                outer_radius,
            } => {
                let d = x - center;
                let side = Side {
                    s: d.norm_squared(),
                };
                side.at_least(*inner_radius, || norm(&d))
                    && side.at_most(*outer_radius, || norm(&d))
            }
            Container::Box { min, max } => (0..D).all(|k| min[k] <= x[k] && x[k] <= max[k]),
        }
    }

    /// Signed distance to the wall \[m\]: negative inside, zero on the wall, positive outside
    /// (exact, not a bound). `-inf` for `Unbounded`.
    pub fn signed_distance(&self, x: &Vector<D>) -> f64 {
        self.distance_and_normal(x).0
    }

    /// Outward unit normal of the nearest part of the wall (the gradient of the signed distance),
    /// defined everywhere: at a face the face normal, outside an edge or corner the direction from
    /// the nearest boundary point. On a symmetry set (a ball's centre, a point on the cylinder
    /// axis) an arbitrary one of the equally near walls is chosen. Zero for `Unbounded`.
    pub fn outward_normal(&self, x: &Vector<D>) -> Vector<D> {
        self.distance_and_normal(x).1
    }

    /// Signed distance \[m\] and outward unit normal, in one pass.
    pub fn distance_and_normal(&self, x: &Vector<D>) -> (f64, Vector<D>) {
        // Unit vector along `d`, or e_0 when `d` is zero.
        let unit = |d: Vector<D>, n: f64| {
            if n > 0.0 {
                d / n
            } else {
                let mut e = Vector::<D>::zeros();
                e[0] = 1.0;
                e
            }
        };
        // Lift a meridian-plane gradient (g_r, g_z) back to D dimensions.
        let lift = |g: [f64; 2]| {
            let r = radial(x);
            let mut n = Vector::<D>::zeros();
            if r > 0.0 {
                n[0] = g[0] * x[0] / r;
                n[1] = g[0] * x[1] / r;
            } else {
                n[0] = g[0];
            }
            if D >= 3 {
                n[2] = g[1];
            }
            n
        };
        match self {
            Container::Unbounded => (f64::NEG_INFINITY, Vector::zeros()),
            Container::Ball { center, radius } => {
                let d = x - center;
                let n = norm(&d);
                (n - radius, unit(d, n))
            }
            Container::Annulus {
                center,
                inner_radius,
                outer_radius,
            } => {
                let d = x - center;
                let n = norm(&d);
                let mid = 0.5 * (inner_radius + outer_radius);
                let half = 0.5 * (outer_radius - inner_radius);
                // Nearer the inner wall the outward normal points to the centre.
                let toward = if n < mid { -1.0 } else { 1.0 };
                ((n - mid).abs() - half, unit(d, n) * toward)
            }
            Container::Cylinder {
                radius,
                z_min,
                z_max,
            } => {
                let zc = 0.5 * (z_min + z_max);
                let (dist, g) =
                    box_sdf([radial(x), z_of(x) - zc], [*radius, 0.5 * (z_max - z_min)]);
                (dist, lift(g))
            }
            Container::SquareRing {
                inner_radius,
                outer_radius,
                z_min,
                z_max,
            } => {
                let rc = 0.5 * (inner_radius + outer_radius);
                let zc = 0.5 * (z_min + z_max);
                let (dist, g) = box_sdf(
                    [radial(x) - rc, z_of(x) - zc],
                    [0.5 * (outer_radius - inner_radius), 0.5 * (z_max - z_min)],
                );
                (dist, lift(g))
            }
            Container::Box { min, max } => {
                let p: [f64; D] = std::array::from_fn(|k| x[k] - 0.5 * (min[k] + max[k]));
                let h: [f64; D] = std::array::from_fn(|k| 0.5 * (max[k] - min[k]));
                let (dist, g) = box_sdf(p, h);
                (dist, Vector::<D>::from(g))
            }
        }
    }

    /// The closest point of the closed container to `x` (the paper's Neumann condition: "nodes
    /// exiting the domain are repositioned on the boundary").
    ///
    /// Guarantees, for every finite `x`: a point inside is returned bitwise unchanged, and the
    /// result always satisfies [`Container::contains`] (rounding in the analytic boundary point is
    /// corrected by a few-ulp nudge inward). Non-finite input gives a meaningless result.
    pub fn project(&self, x: &Vector<D>) -> Vector<D> {
        if self.contains(x) {
            return *x;
        }
        match self {
            Container::Unbounded => *x,
            Container::Ball { center, radius } => {
                let d = x - center;
                let s = radius / norm(&d);
                settle(s, -1.0, |s| center + d * s, |y| self.contains(y), *center)
            }
            Container::Annulus {
                center,
                inner_radius,
                outer_radius,
            } => {
                let d = x - center;
                let n = norm(&d);
                let mid = 0.5 * (inner_radius + outer_radius);
                let mut safe = *center;
                safe[0] += mid;
                if n == 0.0 {
                    let mut y = *center;
                    y[0] += inner_radius;
                    return if self.contains(&y) { y } else { safe };
                }
                let (target, dir) = if n < *inner_radius {
                    (*inner_radius, 1.0)
                } else {
                    (*outer_radius, -1.0)
                };
                settle(
                    target / n,
                    dir,
                    |s| center + d * s,
                    |y| self.contains(y),
                    safe,
                )
            }
            Container::Cylinder {
                radius,
                z_min,
                z_max,
            } => {
                let z = z_of(x).clamp(*z_min, *z_max);
                let r = radial(x);
                let with = |s: f64| {
                    let mut y = *x;
                    y[0] *= s;
                    y[1] *= s;
                    if D >= 3 {
                        y[2] = z;
                    }
                    y
                };
                let mut safe = Vector::<D>::zeros();
                if D >= 3 {
                    safe[2] = 0.5 * (z_min + z_max);
                }
                if r <= *radius {
                    let y = with(1.0);
                    return if self.contains(&y) { y } else { safe };
                }
                settle(radius / r, -1.0, with, |y| self.contains(y), safe)
            }
            Container::SquareRing {
                inner_radius,
                outer_radius,
                z_min,
                z_max,
            } => {
                let z = z_of(x).clamp(*z_min, *z_max);
                let r = radial(x);
                let mut safe = Vector::<D>::zeros();
                safe[0] = 0.5 * (inner_radius + outer_radius);
                if D >= 3 {
                    safe[2] = 0.5 * (z_min + z_max);
                }
                if r == 0.0 {
                    // On the axis every azimuth is equally near: take +x.
                    let mut y = Vector::<D>::zeros();
                    y[0] = *inner_radius;
                    if D >= 3 {
                        y[2] = z;
                    }
                    return if self.contains(&y) { y } else { safe };
                }
                let with = |s: f64| {
                    let mut y = *x;
                    y[0] *= s;
                    y[1] *= s;
                    if D >= 3 {
                        y[2] = z;
                    }
                    y
                };
                if *inner_radius <= r && r <= *outer_radius {
                    let y = with(1.0);
                    return if self.contains(&y) { y } else { safe };
                }
                let (target, dir) = if r < *inner_radius {
                    (*inner_radius, 1.0)
                } else {
                    (*outer_radius, -1.0)
                };
                settle(target / r, dir, with, |y| self.contains(y), safe)
            }
            Container::Box { min, max } => Vector::<D>::from_fn(|k, _| x[k].clamp(min[k], max[k])),
        }
    }

    /// Projects `x` in place; returns whether it moved (for the step report's projection counts).
    pub fn project_in_place(&self, x: &mut Vector<D>) -> bool {
        if self.contains(x) {
            false
        } else {
            *x = self.project(x);
            true
        }
    }

    /// Projects every point in place, in parallel (each point written by one task); returns how
    /// many moved. The result does not depend on the thread count.
    pub fn project_points(&self, xs: &mut [Vector<D>]) -> u64 {
        use rayon::prelude::*;
        xs.par_iter_mut()
            .map(|x| u64::from(self.project_in_place(x)))
            .sum()
    }

    /// Reference point for radii in the step report \[m\]: the ball's / annulus's centre, the box's
    /// midpoint, the point on the axis halfway between the planes; the origin when unbounded.
    pub fn center(&self) -> Vector<D> {
        match self {
            Container::Unbounded => Vector::zeros(),
            Container::Ball { center, .. } | Container::Annulus { center, .. } => *center,
            Container::Cylinder { z_min, z_max, .. }
            | Container::SquareRing { z_min, z_max, .. } => {
                let mut c = Vector::<D>::zeros();
                if D >= 3 {
                    c[2] = 0.5 * (z_min + z_max);
                }
                c
            }
            Container::Box { min, max } => (min + max) * 0.5,
        }
    }

    /// Largest distance from [`Container::center`] to a point of the container \[m\]; `inf` when
    /// unbounded.
    pub fn bounding_radius(&self) -> f64 {
        match self {
            Container::Unbounded => f64::INFINITY,
            Container::Ball { radius, .. } => *radius,
            Container::Annulus { outer_radius, .. } => *outer_radius,
            Container::Cylinder {
                radius,
                z_min,
                z_max,
            } => radius.hypot(0.5 * (z_max - z_min)),
            Container::SquareRing {
                outer_radius,
                z_min,
                z_max,
                ..
            } => outer_radius.hypot(0.5 * (z_max - z_min)),
            Container::Box { min, max } => norm(&((max - min) * 0.5)),
        }
    }

    /// The smallest radius of curvature of a concave part of the wall \[m\]: the feature size R of
    /// the paper's resolution requirements dx << R (eq. 47) and dt << R^2 / kappa (eq. 48). The
    /// inner radius of the square ring and of the annulus; `None` for convex containers (ball,
    /// cylinder, box) and when unbounded.
    pub fn min_concave_radius(&self) -> Option<f64> {
        match self {
            Container::SquareRing { inner_radius, .. }
            | Container::Annulus { inner_radius, .. } => Some(*inner_radius),
            _ => None,
        }
    }

    /// Volume (3-D) or area (2-D) of the container \[m^D\], for the uniform-density limit M / V;
    /// `inf` when unbounded.
    pub fn volume(&self) -> f64 {
        use std::f64::consts::PI;
        match self {
            Container::Unbounded => f64::INFINITY,
            Container::Ball { radius, .. } => match D {
                1 => 2.0 * radius,
                2 => PI * radius * radius,
                _ => 4.0 / 3.0 * PI * radius.powi(3),
            },
            Container::Annulus {
                inner_radius,
                outer_radius,
                ..
            } => PI * (outer_radius * outer_radius - inner_radius * inner_radius),
            Container::Cylinder {
                radius,
                z_min,
                z_max,
            } => PI * radius * radius * (z_max - z_min),
            Container::SquareRing {
                inner_radius,
                outer_radius,
                z_min,
                z_max,
            } => PI * (outer_radius * outer_radius - inner_radius * inner_radius) * (z_max - z_min),
            Container::Box { min, max } => (max - min).iter().product(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn ring() -> Container<3> {
        // The paper's channel (Sec. 3.2): radii 0.25 to 0.5, height 0.25.
        Container::SquareRing {
            inner_radius: 0.25,
            outer_radius: 0.5,
            z_min: -0.125,
            z_max: 0.125,
        }
    }
    fn bucket() -> Container<3> {
        Container::Cylinder {
            radius: 0.5,
            z_min: -0.125,
            z_max: 0.125,
        }
    }
    fn sphere() -> Container<3> {
        Container::Ball {
            center: Vector::<3>::new(0.1, -0.2, 0.3),
            radius: 7.0,
        }
    }
    fn box3() -> Container<3> {
        Container::Box {
            min: Vector::<3>::new(-1.0, 0.0, 2.0),
            max: Vector::<3>::new(1.0, 0.5, 3.0),
        }
    }
    fn disc() -> Container<2> {
        Container::Ball {
            center: Vector::<2>::new(0.3, 0.1),
            radius: 0.5,
        }
    }
    fn annulus() -> Container<2> {
        Container::Annulus {
            center: Vector::<2>::new(0.3, -0.2),
            inner_radius: 0.25,
            outer_radius: 0.5,
        }
    }
    fn box2() -> Container<2> {
        Container::Box {
            min: Vector::<2>::new(0.0, 0.0),
            max: Vector::<2>::new(1.0, 2.0),
        }
    }

    /// Everything `project` promises, checked at one point `x`, against `samples` points of the
    /// container (the closest-point oracle by brute force).
    fn check_projection<const D: usize>(c: &Container<D>, x: Vector<D>, samples: &[Vector<D>]) {
        let p = c.project(&x);
        assert!(
            c.contains(&p),
            "{}: project({x:?}) = {p:?} is outside",
            c.kind()
        );
        if c.contains(&x) {
            // Bitwise identity inside.
            assert_eq!(p, x);
            return;
        }
        // Idempotent: the projected point is inside, hence returned unchanged.
        assert_eq!(c.project(&p), p);
        let dist = (x - p).norm();
        let scale = 1.0 + x.norm();
        // The projection realises the exact signed distance (to rounding: 1e-12 of the scale).
        let sd = c.signed_distance(&x);
        assert!(
            sd > 0.0,
            "{}: sd({x:?}) = {sd} for a point outside",
            c.kind()
        );
        assert!(
            (dist - sd).abs() <= 1e-12 * scale,
            "{}: |x - P x| = {dist}, sd = {sd}",
            c.kind()
        );
        // No sampled container point is nearer than the projection (rounding as above).
        for y in samples {
            assert!(
                (x - y).norm() >= dist - 1e-12 * scale,
                "{}: {y:?} nearer to {x:?} than {p:?}",
                c.kind()
            );
        }
        // The outward normal points from the wall to x.
        let n = c.outward_normal(&x);
        assert!((n.norm() - 1.0).abs() < 1e-14);
        if dist > 1e-9 * scale {
            let e = (x - p) / dist;
            assert!((n - e).norm() < 1e-8, "{}: normal {n:?} vs {e:?}", c.kind());
        }
    }

    /// Deterministic sample of points inside the container, by rejection from its bounding box.
    fn inside_samples<const D: usize>(c: &Container<D>, n: usize) -> Vec<Vector<D>> {
        let (ctr, r) = (c.center(), c.bounding_radius());
        let mut state = 0x9E37_79B9_7F4A_7C15_u64;
        let mut next = || {
            // xorshift64*: reproducible, good enough for a sample.
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let y = Vector::<D>::from_fn(|k, _| ctr[k] + r * (2.0 * next() - 1.0));
            if c.contains(&y) {
                out.push(y);
            }
        }
        out
    }

    /// `contains`'s shortcut from the squared distance answers as the `hypot` comparison does:
    /// at distances a few ulps to `1e-11` relative from the radius on both sides, exactly on
    /// it, far inside and outside, for radii from 1e-150 to 1e150 and points whose squares
    /// underflow, overflow or are NaN.
    #[test]
    fn the_squared_shortcut_decides_as_the_exact_distance() {
        let mut next = crate::solver::types::uniform_sequence(7);
        let rel = [
            0.0, 1e-16, 2e-16, 5e-16, 1e-15, 1e-14, 1e-13, 5e-13, 1e-12, 2e-12, 1e-11, 0.5,
        ];
        let mut checked = 0;
        for r in [1e-150, 1e-20, 0.0375, 0.5, 1.0, 3.0, 1e20, 1e150] {
            for _ in 0..400 {
                let u = Vector::<3>::from_fn(|_, _| next());
                let u = u / norm(&u);
                for e in rel {
                    for sign in [-1.0, 1.0] {
                        let v = u * (r * (1.0 + sign * e));
                        let side = Side {
                            s: v.norm_squared(),
                        };
                        assert_eq!(side.at_most(r, || norm(&v)), norm(&v) <= r, "{v:?} {r}");
                        assert_eq!(side.at_least(r, || norm(&v)), norm(&v) >= r, "{v:?} {r}");
                        let w = Vector::<2>::new(v[0], v[1]);
                        let side = Side {
                            s: radial_squared(&w),
                        };
                        let exact = radial(&w);
                        assert_eq!(side.at_most(r, || exact), exact <= r);
                        assert_eq!(side.at_least(r, || exact), exact >= r);
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 70_000);
        for v in [
            Vector::<3>::new(1e-170, 0.0, 0.0),
            Vector::<3>::new(1e170, 1e170, 0.0),
            Vector::<3>::new(f64::NAN, 0.0, 0.0),
            Vector::<3>::new(f64::INFINITY, 0.0, 0.0),
        ] {
            for r in [1e-160, 1e-150, 1.0, 1e150, 1e160] {
                let side = Side {
                    s: v.norm_squared(),
                };
                assert_eq!(side.at_most(r, || norm(&v)), norm(&v) <= r, "{v:?} {r}");
                assert_eq!(side.at_least(r, || norm(&v)), norm(&v) >= r, "{v:?} {r}");
            }
        }
    }

    fn vec3(scale: f64) -> impl Strategy<Value = Vector<3>> {
        prop::array::uniform3(-scale..scale).prop_map(Vector::<3>::from)
    }
    fn vec2(scale: f64) -> impl Strategy<Value = Vector<2>> {
        prop::array::uniform2(-scale..scale).prop_map(Vector::<2>::from)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        #[test]
        fn projection_3d(x in vec3(2.0), far in vec3(1e6)) {
            for c in [ring(), bucket(), box3()] {
                let s = inside_samples(&c, 2000);
                check_projection(&c, x, &s);
                check_projection(&c, far, &s);
            }
            let c = sphere();
            let s = inside_samples(&c, 2000);
            check_projection(&c, x * 10.0, &s);
            check_projection(&c, far, &s);
        }

        #[test]
        fn projection_2d(x in vec2(2.0), far in vec2(1e6)) {
            for c in [disc(), annulus(), box2()] {
                let s = inside_samples(&c, 2000);
                check_projection(&c, x, &s);
                check_projection(&c, far, &s);
            }
        }

        /// On the axis and in the hole of the ring, beyond the planes.
        #[test]
        fn projection_on_axis(z in -1e3..1e3f64, eps in 0.0..1e-6f64) {
            for c in [ring(), bucket()] {
                let s = inside_samples(&c, 500);
                check_projection(&c, Vector::<3>::new(0.0, 0.0, z), &s);
                check_projection(&c, Vector::<3>::new(eps, -eps, z), &s);
                check_projection(&c, Vector::<3>::new(0.0, 0.0, z * 1e-4), &s);
            }
        }

        /// Signed distance: sign agrees with `contains`, and it is 1-Lipschitz.
        #[test]
        fn distance_signs(x in vec3(1.0), y in vec3(1.0)) {
            for c in [ring(), bucket(), box3(), sphere()] {
                let (dx, dy) = (c.signed_distance(&x), c.signed_distance(&y));
                prop_assert_eq!(dx <= 0.0, c.contains(&x), "{} at {:?}: {}", c.kind(), x, dx);
                prop_assert!((dx - dy).abs() <= (x - y).norm() * (1.0 + 1e-12) + 1e-15);
            }
        }
    }

    /// Points a few ulps from the walls, corners and edges: the nudge in `settle` must put every
    /// projection inside.
    #[test]
    fn projection_at_walls_edges_and_corners() {
        let c = ring();
        let s = inside_samples(&c, 500);
        let ulp = |v: f64, k: f64| v + k * v.abs().max(1e-300) * f64::EPSILON;
        for &theta in &[0.0, 0.3, 1.0, 2.5, -2.0, std::f64::consts::FRAC_PI_4] {
            let (co, si) = (f64::cos(theta), f64::sin(theta));
            for &r in &[
                0.0,
                1e-300,
                0.1,
                ulp(0.25, -3.0),
                0.25,
                ulp(0.25, 3.0),
                ulp(0.5, -3.0),
                0.5,
                ulp(0.5, 3.0),
                0.7,
                1e8,
            ] {
                for &z in &[
                    -1e8,
                    -0.2,
                    ulp(-0.125, 3.0),
                    -0.125,
                    ulp(-0.125, -3.0),
                    0.0,
                    0.125,
                    ulp(0.125, 3.0),
                    3.0,
                ] {
                    let x = Vector::<3>::new(r * co, r * si, z);
                    check_projection(&c, x, &s);
                    check_projection(&bucket(), x, &s);
                }
            }
        }
        // A ball far from the origin with a small radius: rounding of c + d s is large relative
        // to the radius.
        let b = Container::Ball {
            center: Vector::<3>::new(1e6, -3e5, 7e5),
            radius: 1e-3,
        };
        for k in 0..50 {
            let a = k as f64;
            let x = Vector::<3>::new(
                1e6 + (a * 0.7).cos(),
                -3e5 + (a * 1.3).sin(),
                7e5 + a.cos() * 1e-3,
            );
            let p = b.project(&x);
            assert!(b.contains(&p));
        }
        let an = annulus();
        let s = inside_samples(&an, 500);
        check_projection(&an, Vector::<2>::new(0.3, -0.2), &s);
        check_projection(&an, Vector::<2>::new(0.3 + 1e-9, -0.2), &s);
    }

    #[test]
    fn normals_at_faces() {
        let c = ring();
        // Inside, nearer the inner wall: the outward normal points to the axis.
        let n = c.outward_normal(&Vector::<3>::new(0.0, 0.26, 0.0));
        assert!((n - Vector::<3>::new(0.0, -1.0, 0.0)).norm() < 1e-15);
        let n = c.outward_normal(&Vector::<3>::new(0.49, 0.0, 0.0));
        assert!((n - Vector::<3>::new(1.0, 0.0, 0.0)).norm() < 1e-15);
        let n = c.outward_normal(&Vector::<3>::new(0.0, 0.375, 0.12));
        assert!((n - Vector::<3>::new(0.0, 0.0, 1.0)).norm() < 1e-15);
        let n = bucket().outward_normal(&Vector::<3>::new(0.0, 0.0, -0.1));
        assert!((n - Vector::<3>::new(0.0, 0.0, -1.0)).norm() < 1e-15);
        // Distances at known points.
        assert!((c.signed_distance(&Vector::<3>::new(0.0, 0.0, 0.0)) - 0.25).abs() < 1e-15);
        assert!((c.signed_distance(&Vector::<3>::new(0.375, 0.0, 0.0)) + 0.125).abs() < 1e-15);
        assert!((bucket().signed_distance(&Vector::<3>::new(0.0, 0.0, 0.0)) + 0.125).abs() < 1e-15);
        assert!((sphere().signed_distance(&Vector::<3>::new(0.1, -0.2, 0.3)) + 7.0).abs() < 1e-15);
    }

    #[test]
    fn validation_names_field_and_limit() {
        let msg = |e: ContainerError| e.to_string();
        let e = Container::<3>::Ball {
            center: Vector::zeros(),
            radius: -1.0,
        }
        .validate()
        .unwrap_err();
        assert_eq!(msg(e), "container ball: radius must be > 0 m, got -1 m");
        let e = Container::<3>::SquareRing {
            inner_radius: 0.5,
            outer_radius: 0.25,
            z_min: 0.0,
            z_max: 1.0,
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            msg(e),
            "container square_ring: inner_radius = 0.5 m must be < outer_radius = 0.25 m"
        );
        let e = Container::<3>::Cylinder {
            radius: 1.0,
            z_min: 1.0,
            z_max: 1.0,
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            msg(e),
            "container cylinder: z_min = 1 m must be < z_max = 1 m"
        );
        let e = Container::<2>::Cylinder {
            radius: 1.0,
            z_min: 0.0,
            z_max: 1.0,
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            msg(e),
            "container cylinder exists only in 3-D, the scene is 2-D"
        );
        let e = Container::<3>::Annulus {
            center: Vector::zeros(),
            inner_radius: 1.0,
            outer_radius: 2.0,
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            msg(e),
            "container annulus exists only in 2-D, the scene is 3-D"
        );
        let e = Container::<2>::Box {
            min: Vector::<2>::new(0.0, 1.0),
            max: Vector::<2>::new(1.0, f64::NAN),
        }
        .validate()
        .unwrap_err();
        assert_eq!(msg(e), "container box: max.y must be finite, got NaN");
        let e = Container::<2>::Box {
            min: Vector::<2>::new(0.0, 1.0),
            max: Vector::<2>::new(1.0, 0.5),
        }
        .validate()
        .unwrap_err();
        assert_eq!(msg(e), "container box: min.y = 1 m must be < max.y = 0.5 m");
        let e = Container::<2>::Ball {
            center: Vector::<2>::new(f64::INFINITY, 0.0),
            radius: 1.0,
        }
        .validate()
        .unwrap_err();
        assert_eq!(msg(e), "container ball: center must be finite, got inf");
        for c in [ring(), bucket(), sphere(), box3(), Container::Unbounded] {
            assert_eq!(c.validate(), Ok(()));
        }
        for c in [disc(), annulus(), box2()] {
            assert_eq!(c.validate(), Ok(()));
        }
    }

    #[test]
    fn volumes_feature_sizes_and_radii() {
        use std::f64::consts::PI;
        // Exact formulas, checked against a Monte Carlo estimate (1e5 samples: 1-sigma ~0.3 %
        // of the bounding cube, so 2 % is > 5 sigma).
        fn mc<const D: usize>(c: &Container<D>) -> f64 {
            let n = 100_000;
            let (ctr, r) = (c.center(), c.bounding_radius());
            let mut state = 12345_u64;
            let mut hits = 0;
            for _ in 0..n {
                let y = Vector::<D>::from_fn(|k, _| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    ctr[k] + r * (2.0 * ((state >> 11) as f64 / (1u64 << 53) as f64) - 1.0)
                });
                hits += usize::from(c.contains(&y));
            }
            hits as f64 / n as f64 * (2.0 * r).powi(D as i32)
        }
        assert!((ring().volume() - PI * (0.25 - 0.0625) * 0.25).abs() < 1e-15);
        assert!((sphere().volume() - 4.0 / 3.0 * PI * 343.0).abs() < 1e-12);
        assert!((disc().volume() - PI * 0.25).abs() < 1e-15);
        assert!((box3().volume() - 1.0).abs() < 1e-15);
        for (v, e) in [
            (ring().volume(), mc(&ring())),
            (bucket().volume(), mc(&bucket())),
            (sphere().volume(), mc(&sphere())),
        ] {
            assert!((v - e).abs() < 0.02 * v, "{v} vs {e}");
        }
        for (v, e) in [
            (annulus().volume(), mc(&annulus())),
            (box2().volume(), mc(&box2())),
        ] {
            assert!((v - e).abs() < 0.02 * v, "{v} vs {e}");
        }
        assert_eq!(ring().min_concave_radius(), Some(0.25));
        assert_eq!(annulus().min_concave_radius(), Some(0.25));
        assert_eq!(bucket().min_concave_radius(), None);
        assert_eq!(sphere().min_concave_radius(), None);
        assert_eq!(box3().min_concave_radius(), None);
        // The bounding radius bounds every point of the container.
        for y in inside_samples(&ring(), 1000) {
            assert!((y - ring().center()).norm() <= ring().bounding_radius());
        }
        assert_eq!(
            Container::<3>::Unbounded.project(&Vector::<3>::new(1e9, 0.0, 0.0)),
            Vector::<3>::new(1e9, 0.0, 0.0)
        );
    }

    #[test]
    fn project_points_counts_and_matches_serial() {
        let c = ring();
        let mut xs: Vec<Vector<3>> = (0..1000)
            .map(|i| {
                let a = i as f64 * 0.1;
                Vector::<3>::new(
                    0.6 * a.cos() * (i % 3) as f64 / 2.0,
                    0.6 * a.sin(),
                    0.2 * (a * 0.7).sin(),
                )
            })
            .collect();
        let serial: Vec<Vector<3>> = xs.iter().map(|x| c.project(x)).collect();
        let moved = xs.iter().filter(|x| !c.contains(x)).count() as u64;
        assert!(moved > 0);
        assert_eq!(c.project_points(&mut xs), moved);
        assert_eq!(xs, serial);
    }
}
