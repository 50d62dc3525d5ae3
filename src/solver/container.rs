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
mod tests;
