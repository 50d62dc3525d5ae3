//! Advection fields and their exact flow maps (seed paper, eqs. 12-14).
//!
//! The advective fractional step moves nodes and material points by the flow chi of the
//! prescribed velocity u, d chi / dt = u(chi, t) (eq. 12), over one step: x_{k+1} =
//! chi_{k -> k+1}(x_k) (eqs. 13-14), and scales each material point's volume by det F with
//! F = grad chi_{k -> k+1}. This module supplies that map and its Jacobian F:
//!
//! - [`Advection::Rigid`], u(x) = W (x - c) + v (rotation about c with angular velocity omega,
//!   W y = omega x y, plus the uniform translation v): closed form, see [`RigidStep`].
//! - [`Advection::Swirl`], LeVeque's time-reversing deformational flow: no closed form; the ODE
//!   for x and the variational equation dF/dt = grad u F are integrated together by an adaptive
//!   Dormand-Prince 5(4) method with error control on both (see [`Advection::flow_map`]).
//!
//! Every map here is volume preserving (tr W = 0; the swirl is divergence-free), so the exact
//! det F is 1. [`Advection::flow_map_points`] reports det F = 1.0 exactly for rigid motions
//! (Liouville: det exp(W dt) = exp(tr W dt) = 1), so that rigid advection leaves volumes bitwise
//! unchanged, and the integrated det F for the swirl (1 to within the integrator's tolerance).

use super::types::{self, Matrix, Vector};
use std::f64::consts::PI;
use std::ops::{Add, Mul, Sub};

/// Default local error tolerance of the swirl integrator (mixed absolute / relative, per
/// component of x / scale and of F, per step). 1e-10 returns points to ~1e-10 of the scale
/// after the full reversal period (measured in the tests) at a cost of a few hundred
/// right-hand-side evaluations per point and period.
pub const SWIRL_DEFAULT_TOLERANCE: f64 = 1e-10;

/// Tightest swirl tolerance accepted: below ~1e-14 the per-step error is round-off and the
/// error control cannot meet it.
pub const SWIRL_MIN_TOLERANCE: f64 = 1e-14;
/// Loosest swirl tolerance accepted.
pub const SWIRL_MAX_TOLERANCE: f64 = 1e-3;

/// An advection field that is not well defined; the message names the field and the limit.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum AdvectionError {
    /// A parameter is NaN or infinite.
    #[error("advection {kind}: {field} must be finite, got {value}")]
    NonFinite {
        /// Field type.
        kind: &'static str,
        /// Parameter name.
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A parameter that must be positive is not.
    #[error("advection {kind}: {field} must be > 0 {unit}, got {value} {unit}")]
    NonPositive {
        /// Field type.
        kind: &'static str,
        /// Parameter name.
        field: &'static str,
        /// Its unit.
        unit: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A 2-D rotation about an axis other than z.
    #[error(
        "advection rigid: in 2-D the angular velocity must be about z, got x = {x} rad/s, y = {y} rad/s (must be 0)"
    )]
    NotAboutZ {
        /// x component \[rad/s\].
        x: f64,
        /// y component \[rad/s\].
        y: f64,
    },
    /// Integrator tolerance out of range.
    #[error(
        "advection swirl: tolerance must be in [{SWIRL_MIN_TOLERANCE:e}, {SWIRL_MAX_TOLERANCE:e}], got {value:e}"
    )]
    Tolerance {
        /// The offending value.
        value: f64,
    },
    /// The field exists only in 2-D and 3-D.
    #[error("advection {kind}: only 2-D and 3-D scenes are supported, the scene is {dim}-D")]
    Dimension {
        /// Field type.
        kind: &'static str,
        /// The scene's dimension.
        dim: usize,
    },
}

/// A prescribed advection velocity field u(x, t) \[m/s\].
#[derive(Clone, Debug, PartialEq)]
pub enum Advection<const D: usize> {
    /// No advection: the solver skips the advective stage.
    None,
    /// Rigid-body motion u(x) = omega x (x - center) + velocity (steady). Covers pure rotation
    /// (`velocity` = 0), pure translation (`angular_velocity` = 0) and their combination.
    Rigid {
        /// Angular velocity vector \[rad/s\]. In 2-D only the z component is used (rotation in the
        /// plane, counter-clockwise for > 0); x and y must be 0.
        angular_velocity: [f64; 3],
        /// A point on the rotation axis \[m\].
        center: Vector<D>,
        /// Translation velocity \[m/s\].
        velocity: Vector<D>,
    },
    /// LeVeque's time-reversing deformational flow (LeVeque 1996, SIAM J. Numer. Anal. 33; the
    /// 2-D "single vortex" and the 3-D deformation field), mapped onto the cube of side `scale`
    /// centred at `center`. In unit coordinates xi = (x - center) / scale + 1/2 in [0, 1]^D,
    /// u = amplitude * scale * g(t) * a(xi), g(t) = cos(pi t / period), with
    ///
    /// ```text
    ///   2-D: a = ( sin^2(pi x) sin(2 pi y),  -sin^2(pi y) sin(2 pi x) )
    ///   3-D: a = ( 2 sin^2(pi x) sin(2 pi y) sin(2 pi z),
    ///               -sin(2 pi x) sin^2(pi y) sin(2 pi z),
    ///               -sin(2 pi x) sin(2 pi y) sin^2(pi z) )
    /// ```
    ///
    /// Divergence-free, tangential on the faces of the cube (the cube is invariant; outside it
    /// the field continues 1-periodically), and reversing at t = period / 2 so that the flow map
    /// over [0, period] (times measured from t = 0) is the identity. LeVeque's tests: 2-D
    /// period 8 (or 4, 1.5), 3-D period 3, amplitude 1, scale 1.
    Swirl {
        /// Reversal period T \[s\], > 0: the map over [0, T] is the identity.
        period: f64,
        /// Rate \[1/s\]: the peak speed is amplitude * scale (2-D: times sqrt 2 at most; 3-D:
        /// sqrt 6).
        amplitude: f64,
        /// Centre of the cube \[m\].
        center: Vector<D>,
        /// Side of the cube \[m\], > 0.
        scale: f64,
        /// Local error tolerance of the integrator (relative to `scale` for positions, absolute
        /// and relative for F), in [1e-14, 1e-3]; default [`SWIRL_DEFAULT_TOLERANCE`].
        tolerance: f64,
    },
}

/// The rigid-motion flow map over one interval dt in closed form:
/// chi(x) = center + rotation (x - center) + shift.
///
/// With A = W dt (W the skew matrix of omega, theta = |omega| |dt|), the solution of
/// x' = W (x - c) + v is x(dt) = c + exp(A) (x0 - c) + (int_0^dt exp(W s) ds) v, and, because
/// A^3 = -theta^2 A for a skew matrix (in 2-D as in 3-D),
///
/// ```text
///   exp(A)                = I + a A + b A^2,        a = sin(theta) / theta,
///   int_0^dt exp(W s) ds  = dt (I + b A + c A^2),   b = (1 - cos theta) / theta^2
///                                                     = (1/2) (sin(theta/2) / (theta/2))^2,
///                                                   c = (theta - sin theta) / theta^3
/// ```
///
/// (Rodrigues' formula and its integral). b is evaluated in the half-angle form and c by its
/// Taylor series for theta < 1, so neither cancels for small angles; theta = 0 gives
/// exp(A) = I exactly and the shift dt v exactly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidStep<const D: usize> {
    /// exp(W dt): the Jacobian of the map (a rotation).
    pub rotation: Matrix<D>,
    /// The rotation centre \[m\].
    pub center: Vector<D>,
    /// (int_0^dt exp(W s) ds) v \[m\].
    pub shift: Vector<D>,
}

impl<const D: usize> RigidStep<D> {
    /// The map for `angular_velocity` \[rad/s\] about `center` \[m\] with translation `velocity`
    /// \[m/s\], over `dt` \[s\] (may be negative).
    pub fn new(
        angular_velocity: [f64; 3],
        center: Vector<D>,
        velocity: Vector<D>,
        dt: f64,
    ) -> Self {
        let a_mat = skew::<D>(angular_velocity) * dt;
        let theta = omega_norm::<D>(angular_velocity) * dt.abs();
        let a = if theta == 0.0 {
            1.0
        } else {
            theta.sin() / theta
        };
        let half = 0.5 * theta;
        let b = if half == 0.0 {
            0.5
        } else {
            let s = half.sin() / half;
            0.5 * s * s
        };
        let c = if theta < 1.0 {
            // (theta - sin theta) / theta^3 = sum_k (-1)^k theta^(2k) / (2k + 3)!; 9 terms leave
            // a remainder below theta^18 / 21! < 2e-20 for theta < 1.
            let t2 = theta * theta;
            let mut term = 1.0 / 6.0;
            let mut sum = term;
            for k in 1..9 {
                let n = (2 * k + 2) as f64 * (2 * k + 3) as f64;
                term *= -t2 / n;
                sum += term;
            }
            sum
        } else {
            (theta - theta.sin()) / (theta * theta * theta)
        };
        let a2 = a_mat * a_mat;
        let eye = Matrix::<D>::identity();
        let rotation = eye + a_mat * a + a2 * b;
        let integral = (eye + a_mat * b + a2 * c) * dt;
        RigidStep {
            rotation,
            center,
            shift: integral * velocity,
        }
    }

    /// chi(x) \[m\].
    pub fn apply(&self, x: &Vector<D>) -> Vector<D> {
        self.center + self.rotation * (x - self.center) + self.shift
    }
}

/// The skew matrix W of an angular velocity (W y = omega x y); in 2-D the z component only.
fn skew<const D: usize>(w: [f64; 3]) -> Matrix<D> {
    let mut m = Matrix::<D>::zeros();
    if D == 2 {
        m[(0, 1)] = -w[2];
        m[(1, 0)] = w[2];
    } else if D == 3 {
        m[(0, 1)] = -w[2];
        m[(0, 2)] = w[1];
        m[(1, 0)] = w[2];
        m[(1, 2)] = -w[0];
        m[(2, 0)] = -w[1];
        m[(2, 1)] = w[0];
    }
    m
}

/// |omega| as seen in dimension D \[rad/s\].
fn omega_norm<const D: usize>(w: [f64; 3]) -> f64 {
    if D == 2 {
        w[2].abs()
    } else {
        w[0].hypot(w[1]).hypot(w[2])
    }
}

/// LeVeque's unit field a(xi) and its gradient (row i = grad a_i), see [`Advection::Swirl`].
fn swirl_unit<const D: usize>(xi: &Vector<D>) -> (Vector<D>, Matrix<D>) {
    let mut a = Vector::<D>::zeros();
    let mut g = Matrix::<D>::zeros();
    if D == 2 {
        let (sx, cx) = (PI * xi[0]).sin_cos();
        let (sy, cy) = (PI * xi[1]).sin_cos();
        // sin(2 pi x) = 2 sx cx, cos(2 pi x) = cx^2 - sx^2, d/dx sin^2(pi x) = pi sin(2 pi x).
        let (s2x, c2x) = (2.0 * sx * cx, cx * cx - sx * sx);
        let (s2y, c2y) = (2.0 * sy * cy, cy * cy - sy * sy);
        let (qx, qy) = (sx * sx, sy * sy);
        a[0] = qx * s2y;
        a[1] = -qy * s2x;
        g[(0, 0)] = PI * s2x * s2y;
        g[(0, 1)] = 2.0 * PI * qx * c2y;
        g[(1, 0)] = -2.0 * PI * qy * c2x;
        g[(1, 1)] = -PI * s2y * s2x;
    } else if D == 3 {
        let (sx, cx) = (PI * xi[0]).sin_cos();
        let (sy, cy) = (PI * xi[1]).sin_cos();
        let (sz, cz) = (PI * xi[2]).sin_cos();
        let (s2x, c2x) = (2.0 * sx * cx, cx * cx - sx * sx);
        let (s2y, c2y) = (2.0 * sy * cy, cy * cy - sy * sy);
        let (s2z, c2z) = (2.0 * sz * cz, cz * cz - sz * sz);
        let (qx, qy, qz) = (sx * sx, sy * sy, sz * sz);
        a[0] = 2.0 * qx * s2y * s2z;
        a[1] = -s2x * qy * s2z;
        a[2] = -s2x * s2y * qz;
        g[(0, 0)] = 2.0 * PI * s2x * s2y * s2z;
        g[(0, 1)] = 4.0 * PI * qx * c2y * s2z;
        g[(0, 2)] = 4.0 * PI * qx * s2y * c2z;
        g[(1, 0)] = -2.0 * PI * c2x * qy * s2z;
        g[(1, 1)] = -PI * s2x * s2y * s2z;
        g[(1, 2)] = -2.0 * PI * s2x * qy * c2z;
        g[(2, 0)] = -2.0 * PI * c2x * s2y * qz;
        g[(2, 1)] = -2.0 * PI * s2x * c2y * qz;
        g[(2, 2)] = -PI * s2x * s2y * s2z;
    }
    (a, g)
}

/// The state of the augmented ODE: a position and the Jacobian of the flow, (x, F).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Augmented<const D: usize>(Vector<D>, Matrix<D>);

impl<const D: usize> Add for Augmented<D> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Augmented(self.0 + o.0, self.1 + o.1)
    }
}
impl<const D: usize> Sub for Augmented<D> {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Augmented(self.0 - o.0, self.1 - o.1)
    }
}
impl<const D: usize> Mul<f64> for Augmented<D> {
    type Output = Self;
    fn mul(self, s: f64) -> Self {
        Augmented(self.0 * s, self.1 * s)
    }
}

impl<const D: usize> Augmented<D> {
    /// Error norm of the embedded estimate `e` for the step `y -> z`: max over components of
    /// |e_i| / (1 + max(|y_i|, |z_i|)) (mixed absolute / relative, absolute and relative
    /// tolerance equal).
    fn error_ratio(e: &Self, y: &Self, z: &Self) -> f64 {
        let mut m = 0.0_f64;
        let mut acc = |e: f64, y: f64, z: f64| {
            let r = e.abs() / (1.0 + y.abs().max(z.abs()));
            // NaN propagates through max as "not NaN"; keep it.
            m = if r.is_nan() { f64::NAN } else { m.max(r) };
        };
        for i in 0..D {
            acc(e.0[i], y.0[i], z.0[i]);
        }
        for i in 0..D * D {
            acc(e.1[i], y.1[i], z.1[i]);
        }
        m
    }
}

/// Work done by one adaptive integration.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IntegrationStats {
    /// Accepted steps.
    pub accepted: u32,
    /// Rejected steps.
    pub rejected: u32,
    /// Right-hand-side evaluations.
    pub evaluations: u32,
}

/// Hard cap on the steps of one integration; unreachable for a valid field and tolerance (the
/// swirl over a full period at 1e-14 takes a few thousand), it only stops runaway input.
const MAX_STEPS: u32 = 1_000_000;

/// Integrates the autonomous ODE y' = f(y) from 0 to `span` (either sign) by the Dormand-Prince
/// 5(4) pair (Dormand & Prince 1980; coefficients as in Hairer, Norsett & Wanner, Solving ODEs
/// I, Table 5.2), local extrapolation (the 5th-order solution is kept), FSAL, and the standard
/// controller h_new = h min(5, max(0.2, 0.9 err^(-1/5))) with err the tolerance-scaled max norm.
fn dopri5<const D: usize>(
    f: impl Fn(&Augmented<D>) -> Augmented<D>,
    y0: Augmented<D>,
    span: f64,
    tol: f64,
) -> (Augmented<D>, IntegrationStats) {
    // The nodes c = (0, 1/5, 3/10, 4/5, 8/9, 1, 1) are not needed: the field is autonomous.
    const A21: f64 = 1.0 / 5.0;
    const A3: [f64; 2] = [3.0 / 40.0, 9.0 / 40.0];
    const A4: [f64; 3] = [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0];
    const A5: [f64; 4] = [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
    ];
    const A6: [f64; 5] = [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
    ];
    // 5th-order weights (also row 7 of A: first same as last).
    const B: [f64; 6] = [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ];
    // B - B* (the embedded 4th-order weights), for the error estimate.
    const E: [f64; 7] = [
        71.0 / 57600.0,
        0.0,
        -71.0 / 16695.0,
        71.0 / 1920.0,
        -17253.0 / 339200.0,
        22.0 / 525.0,
        -1.0 / 40.0,
    ];

    let mut stats = IntegrationStats::default();
    let total = span.abs();
    if total == 0.0 {
        return (y0, stats);
    }
    let dir = span.signum();
    let mut y = y0;
    let mut k1 = f(&y);
    stats.evaluations += 1;
    // Initial step: the local error of a step h is ~ (L h)^5 with L ~ |grad u| ~ 4 pi for the unit
    // swirl; h = 0.05 tol^(1/5) meets the tolerance with margin, the controller does the rest.
    let mut h = (0.05 * tol.powf(0.2)).min(total);
    let mut done = 0.0;
    while stats.accepted + stats.rejected < MAX_STEPS {
        let remaining = total - done;
        let last = h >= remaining;
        if last {
            h = remaining;
        }
        let dt = dir * h;
        let k2 = f(&(y + k1 * (dt * A21)));
        let k3 = f(&(y + (k1 * A3[0] + k2 * A3[1]) * dt));
        let k4 = f(&(y + (k1 * A4[0] + k2 * A4[1] + k3 * A4[2]) * dt));
        let k5 = f(&(y + (k1 * A5[0] + k2 * A5[1] + k3 * A5[2] + k4 * A5[3]) * dt));
        let k6 = f(&(y + (k1 * A6[0] + k2 * A6[1] + k3 * A6[2] + k4 * A6[3] + k5 * A6[4]) * dt));
        let z = y + (k1 * B[0] + k3 * B[2] + k4 * B[3] + k5 * B[4] + k6 * B[5]) * dt;
        let k7 = f(&z);
        stats.evaluations += 6;
        let e = (k1 * E[0] + k3 * E[2] + k4 * E[3] + k5 * E[4] + k6 * E[5] + k7 * E[6]) * dt;
        let err = Augmented::error_ratio(&e, &y, &z) / tol;
        if !err.is_finite() {
            // Non-finite input (or a blow-up): nothing sensible to integrate; hand NaN back.
            let nan = Augmented(Vector::repeat(f64::NAN), Matrix::repeat(f64::NAN));
            return (nan, stats);
        }
        let factor = if err == 0.0 {
            5.0
        } else {
            (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
        };
        if err <= 1.0 {
            stats.accepted += 1;
            y = z;
            k1 = k7;
            if last {
                return (y, stats);
            }
            done += h;
            h *= factor;
        } else {
            stats.rejected += 1;
            h *= factor.min(1.0);
        }
    }
    (y, stats)
}

impl<const D: usize> Advection<D> {
    /// LeVeque's swirl with the default tolerance, see [`Advection::Swirl`].
    pub fn swirl(period: f64, amplitude: f64, center: Vector<D>, scale: f64) -> Self {
        Advection::Swirl {
            period,
            amplitude,
            center,
            scale,
            tolerance: SWIRL_DEFAULT_TOLERANCE,
        }
    }

    /// Field type name as used in messages and scene files.
    pub fn kind(&self) -> &'static str {
        match self {
            Advection::None => "none",
            Advection::Rigid { .. } => "rigid",
            Advection::Swirl { .. } => "swirl",
        }
    }

    /// True when there is no field (the solver skips the advective stage).
    pub fn is_none(&self) -> bool {
        matches!(self, Advection::None)
    }

    /// True for a rigid motion (closed-form map, det F = 1 exactly, steady).
    pub fn is_rigid(&self) -> bool {
        matches!(self, Advection::Rigid { .. })
    }

    /// Checks every parameter: finite, D in {2, 3}, in 2-D a rotation about z only, swirl
    /// period and scale > 0, tolerance in [1e-14, 1e-3].
    pub fn validate(&self) -> Result<(), AdvectionError> {
        let kind = self.kind();
        let finite = |field: &'static str, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(AdvectionError::NonFinite { kind, field, value })
            }
        };
        let vector =
            |field: &'static str, v: &Vector<D>| v.iter().try_for_each(|&c| finite(field, c));
        let dims = || {
            if D == 2 || D == 3 {
                Ok(())
            } else {
                Err(AdvectionError::Dimension { kind, dim: D })
            }
        };
        match self {
            Advection::None => Ok(()),
            Advection::Rigid {
                angular_velocity,
                center,
                velocity,
            } => {
                dims()?;
                angular_velocity
                    .iter()
                    .try_for_each(|&c| finite("angular_velocity", c))?;
                vector("center", center)?;
                vector("velocity", velocity)?;
                if D == 2 && (angular_velocity[0] != 0.0 || angular_velocity[1] != 0.0) {
                    return Err(AdvectionError::NotAboutZ {
                        x: angular_velocity[0],
                        y: angular_velocity[1],
                    });
                }
                Ok(())
            }
            Advection::Swirl {
                period,
                amplitude,
                center,
                scale,
                tolerance,
            } => {
                dims()?;
                for (field, unit, value) in [("period", "s", *period), ("scale", "m", *scale)] {
                    finite(field, value)?;
                    if value <= 0.0 {
                        return Err(AdvectionError::NonPositive {
                            kind,
                            field,
                            unit,
                            value,
                        });
                    }
                }
                finite("amplitude", *amplitude)?;
                vector("center", center)?;
                if !(SWIRL_MIN_TOLERANCE..=SWIRL_MAX_TOLERANCE).contains(tolerance) {
                    return Err(AdvectionError::Tolerance { value: *tolerance });
                }
                Ok(())
            }
        }
    }

    /// The velocity u(x, t) \[m/s\] at `x` \[m\] and time `t` \[s\].
    pub fn velocity(&self, x: &Vector<D>, t: f64) -> Vector<D> {
        self.velocity_and_gradient(x, t).0
    }

    /// The velocity u(x, t) \[m/s\] and its gradient grad u (row i = grad u_i) \[1/s\].
    pub fn velocity_and_gradient(&self, x: &Vector<D>, t: f64) -> (Vector<D>, Matrix<D>) {
        match self {
            Advection::None => (Vector::zeros(), Matrix::zeros()),
            Advection::Rigid {
                angular_velocity,
                center,
                velocity,
            } => {
                let w = skew::<D>(*angular_velocity);
                (w * (x - center) + velocity, w)
            }
            Advection::Swirl {
                period,
                amplitude,
                center,
                scale,
                ..
            } => {
                let xi = (x - center) / *scale + Vector::repeat(0.5);
                let (a, g) = swirl_unit(&xi);
                let rate = amplitude * (PI * t / period).cos();
                (a * (rate * scale), g * rate)
            }
        }
    }

    /// Upper bound of the speed |u| \[m/s\] over the ball of radius `bounding_radius` \[m\] about
    /// `bounding_center` \[m\] at time `t` \[s\], for the advective Courant limit.
    ///
    /// Rigid: |omega| (|bounding_center - center| + bounding_radius) + |velocity| (infinite for an
    /// infinite radius with omega != 0: pass the extent of the nodes, not of an unbounded
    /// container). Swirl: the peak over all times, amplitude * scale * (sqrt 2 in 2-D, sqrt 6 in
    /// 3-D), independent of `t`, so that a step begun near the reversal (u ~ 0) is not over-long.
    pub fn max_speed(&self, bounding_center: &Vector<D>, bounding_radius: f64, _t: f64) -> f64 {
        match self {
            Advection::None => 0.0,
            Advection::Rigid {
                angular_velocity,
                center,
                velocity,
            } => {
                let w = omega_norm::<D>(*angular_velocity);
                let arm = (bounding_center - center).norm() + bounding_radius;
                let rot = if w == 0.0 { 0.0 } else { w * arm };
                rot + velocity.norm()
            }
            Advection::Swirl {
                amplitude, scale, ..
            } => {
                // |a_i| <= 1 (2-D), |a| <= (2, 1, 1) component-wise (3-D).
                let bound = if D == 2 {
                    2.0_f64.sqrt()
                } else {
                    6.0_f64.sqrt()
                };
                amplitude.abs() * scale * bound
            }
        }
    }

    /// The swirl's cube (lower and upper corner \[m\]), the natural container of a swirl scene
    /// (its faces are invariant); `None` for the other fields.
    pub fn swirl_cube(&self) -> Option<(Vector<D>, Vector<D>)> {
        match self {
            Advection::Swirl { center, scale, .. } => {
                let half = Vector::<D>::repeat(0.5 * scale);
                Some((center - half, center + half))
            }
            _ => None,
        }
    }

    /// The rigid map over [t0, t1] \[s\] in closed form, or `None` for the other fields.
    pub fn rigid_step(&self, t0: f64, t1: f64) -> Option<RigidStep<D>> {
        match self {
            Advection::Rigid {
                angular_velocity,
                center,
                velocity,
            } => Some(RigidStep::new(
                *angular_velocity,
                *center,
                *velocity,
                t1 - t0,
            )),
            _ => None,
        }
    }

    /// The exact flow map chi_{t0 -> t1}(x) (eq. 14) \[m\] and its Jacobian F = grad chi.
    ///
    /// - `None`: the identity.
    /// - `Rigid`: closed form ([`RigidStep`]); F = exp(W (t1 - t0)), a rotation.
    /// - `Swirl`: the field is separable, u = g(t) s a(xi) with g(t) = amplitude cos(pi t / T), so
    ///   with the reparametrised time sigma(t) = int g = amplitude T / pi sin(pi t / T) the flow is
    ///   the autonomous flow of a for the pseudo-time d sigma = sigma(t1) - sigma(t0) (evaluated
    ///   as 2 amplitude T / pi cos(pi (t0 + t1) / (2T)) sin(pi (t1 - t0) / (2T)), exact to
    ///   round-off even for tiny steps). In unit coordinates xi and F (F is the same in unit and
    ///   physical coordinates) the pair xi' = a(xi), F' = grad a(xi) F is integrated by adaptive
    ///   Dormand-Prince 5(4) to the field's `tolerance`. The map over a whole period has
    ///   d sigma = 0 and is the identity (to round-off); composed from shorter steps it returns
    ///   to within the tolerance.
    pub fn flow_map(&self, x: &Vector<D>, t0: f64, t1: f64) -> (Vector<D>, Matrix<D>) {
        self.flow_map_with_stats(x, t0, t1).0
    }

    /// [`Advection::flow_map`] and the integrator's work (zero for closed-form maps).
    pub fn flow_map_with_stats(
        &self,
        x: &Vector<D>,
        t0: f64,
        t1: f64,
    ) -> ((Vector<D>, Matrix<D>), IntegrationStats) {
        match self {
            Advection::None => ((*x, Matrix::identity()), IntegrationStats::default()),
            Advection::Rigid { .. } => {
                let step = RigidStep::new_from(self, t0, t1);
                ((step.apply(x), step.rotation), IntegrationStats::default())
            }
            Advection::Swirl {
                period,
                amplitude,
                center,
                scale,
                tolerance,
            } => {
                let span = swirl_pseudo_time(*period, *amplitude, t0, t1);
                let xi = (x - center) / *scale + Vector::repeat(0.5);
                let rhs = |y: &Augmented<D>| {
                    let (a, g) = swirl_unit(&y.0);
                    Augmented(a, g * y.1)
                };
                let (y, stats) = dopri5(rhs, Augmented(xi, Matrix::identity()), span, *tolerance);
                let x1 = center + (y.0 - Vector::repeat(0.5)) * *scale;
                ((x1, y.1), stats)
            }
        }
    }

    /// Applies chi_{t0 -> t1} to every point in place, in parallel (rayon, each point written by
    /// one task, so the result is bitwise independent of the thread count), and writes det F of
    /// each point's map to `det_f` when given (same length as `xs`; overwritten, not
    /// multiplied): exactly 1.0 for `None` and `Rigid` (volume preservation holds exactly, see
    /// the module doc), the integrated determinant for `Swirl`. `None` leaves `xs` untouched.
    pub fn flow_map_points(
        &self,
        xs: &mut [Vector<D>],
        det_f: Option<&mut [f64]>,
        t0: f64,
        t1: f64,
    ) {
        use rayon::prelude::*;
        if let Some(d) = &det_f {
            assert_eq!(
                d.len(),
                xs.len(),
                "flow_map_points: det_f and xs differ in length"
            );
        }
        match self {
            Advection::None => {
                if let Some(d) = det_f {
                    d.fill(1.0);
                }
            }
            Advection::Rigid { .. } => {
                let step = RigidStep::new_from(self, t0, t1);
                xs.par_iter_mut().for_each(|x| *x = step.apply(x));
                if let Some(d) = det_f {
                    d.fill(1.0);
                }
            }
            Advection::Swirl { .. } => match det_f {
                Some(d) => xs.par_iter_mut().zip(d.par_iter_mut()).for_each(|(x, d)| {
                    let (y, f) = self.flow_map(x, t0, t1);
                    *x = y;
                    *d = types::det(&f);
                }),
                None => xs
                    .par_iter_mut()
                    .for_each(|x| *x = self.flow_map(x, t0, t1).0),
            },
        }
    }
}

impl<const D: usize> RigidStep<D> {
    /// The step of a rigid field over [t0, t1]; the identity for any other field.
    fn new_from(a: &Advection<D>, t0: f64, t1: f64) -> Self {
        match a {
            Advection::Rigid {
                angular_velocity,
                center,
                velocity,
            } => RigidStep::new(*angular_velocity, *center, *velocity, t1 - t0),
            _ => RigidStep {
                rotation: Matrix::identity(),
                center: Vector::zeros(),
                shift: Vector::zeros(),
            },
        }
    }
}

/// sigma(t1) - sigma(t0) for sigma(t) = amplitude T / pi sin(pi t / T), in the product form
/// that does not cancel for t1 - t0 << T.
fn swirl_pseudo_time(period: f64, amplitude: f64, t0: f64, t1: f64) -> f64 {
    let w = PI / period;
    2.0 * amplitude / w * (0.5 * w * (t0 + t1)).cos() * (0.5 * w * (t1 - t0)).sin()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rigid3(w: [f64; 3], c: [f64; 3], v: [f64; 3]) -> Advection<3> {
        Advection::Rigid {
            angular_velocity: w,
            center: Vector::<3>::from(c),
            velocity: Vector::<3>::from(v),
        }
    }

    /// Points spread over the paper's channel (radii 0.25..0.5, |z| <= 0.125).
    fn ring_points() -> Vec<Vector<3>> {
        (0..200)
            .map(|i| {
                let a = i as f64 * 0.731;
                let r = 0.25 + 0.25 * ((i * 37 % 101) as f64 / 100.0);
                Vector::<3>::new(r * a.cos(), r * a.sin(), 0.125 * (a * 1.7).sin())
            })
            .collect()
    }

    /// The rigid map by its Taylor series, an oracle independent of the closed form:
    /// x = c + sum A^n / n! (x0 - c) + dt sum A^n / (n + 1)! v, 60 terms (converged for
    /// theta <= 3: 3^60 / 60! ~ 1e-53).
    fn rigid_taylor(w: [f64; 3], c: Vector<3>, v: Vector<3>, dt: f64, x0: Vector<3>) -> Vector<3> {
        let a = skew::<3>(w) * dt;
        let (mut p, mut q) = (x0 - c, v * dt);
        let (mut sp, mut sq) = (p, q);
        for n in 1..60 {
            p = a * p / n as f64;
            q = a * q / (n + 1) as f64;
            sp += p;
            sq += q;
        }
        c + sp + sq
    }

    #[test]
    fn rigid_ten_revolutions_in_ten_thousand_steps() {
        // omega = 4 about z through the origin (the paper's scenes) and about a tilted axis
        // through an off-origin centre.
        for (w, c) in [
            ([0.0, 0.0, 4.0], [0.0; 3]),
            ([1.0, -2.0, 3.0], [0.1, 0.2, -0.3]),
        ] {
            let field = rigid3(w, c, [0.0; 3]);
            let wn = omega_norm::<3>(w);
            let rev = 2.0 * PI / wn;
            let steps = 10_000;
            let dt = 10.0 * rev / steps as f64;
            let start = ring_points();
            let mut xs = start.clone();
            let mut det = vec![0.0; xs.len()];
            for k in 0..steps {
                field.flow_map_points(&mut xs, Some(&mut det), k as f64 * dt, (k + 1) as f64 * dt);
                // Exactly 1: rigid advection leaves volumes bitwise unchanged.
                assert!(det.iter().all(|&d| d == 1.0));
            }
            let mut worst = 0.0_f64;
            for (x, x0) in xs.iter().zip(&start) {
                let once = field.flow_map(x0, 0.0, 10.0 * rev).0;
                // Relative to the distance from the axis point (the radius in the paper's scene).
                let r = (x0 - Vector::<3>::from(c)).norm();
                worst = worst.max((x - once).norm() / r).max((x - x0).norm() / r);
            }
            eprintln!(
                "rigid 10 revolutions in {steps} steps, |omega| = {wn}: max rel. error {worst:.2e}"
            );
            // 1e4 compositions of a rotation accurate to a few ulps: ~1e-12 expected; the issue
            // asks 1e-10.
            assert!(worst < 1e-10, "{worst}");
            // The Jacobian is a rotation: det 1 and orthogonal to round-off (1e-14: a few ulps of
            // the nine products in the determinant).
            let (_, f) = field.flow_map(&start[0], 0.0, 0.37);
            assert!((types::det(&f) - 1.0).abs() < 1e-14);
            assert!((f.transpose() * f - Matrix::<3>::identity()).norm() < 1e-14);
        }
    }

    #[test]
    fn rigid_2d_rotation() {
        let field = Advection::<2>::Rigid {
            angular_velocity: [0.0, 0.0, 4.0],
            center: Vector::<2>::new(0.5, -0.5),
            velocity: Vector::<2>::zeros(),
        };
        let x0 = Vector::<2>::new(1.5, -0.5);
        // A quarter turn about (0.5, -0.5) takes (1.5, -0.5) to (0.5, 0.5).
        let (x, f) = field.flow_map(&x0, 1.0, 1.0 + PI / 8.0);
        assert!((x - Vector::<2>::new(0.5, 0.5)).norm() < 1e-15);
        assert!((types::det(&f) - 1.0).abs() < 1e-15);
        let mut xs = vec![x0; 3];
        let dt = 2.0 * PI / 4.0 / 1000.0;
        for k in 0..10_000 {
            field.flow_map_points(&mut xs, None, k as f64 * dt, (k + 1) as f64 * dt);
        }
        // 10 revolutions: back to the start (1e-10 relative to the radius 1, as in 3-D).
        assert!((xs[0] - x0).norm() < 1e-10, "{}", (xs[0] - x0).norm());
    }

    #[test]
    fn rigid_composition_is_a_group() {
        let field = rigid3([0.3, -1.2, 4.0], [0.1, 0.0, 0.2], [0.5, 0.25, -1.0]);
        for x in ring_points().iter().take(20) {
            let (x1, f1) = field.flow_map(x, 0.2, 0.9);
            let (x2, f2) = field.flow_map(&x1, 0.9, 2.1);
            let (y, g) = field.flow_map(x, 0.2, 2.1);
            // Round-off: a few ulps of |x| + |v| t ~ 2.
            assert!((x2 - y).norm() < 1e-14, "{}", (x2 - y).norm());
            assert!((f2 * f1 - g).norm() < 1e-14);
            // Backward in time inverts.
            let (back, _) = field.flow_map(&y, 2.1, 0.2);
            assert!((back - x).norm() < 1e-14);
        }
    }

    #[test]
    fn rigid_matches_taylor_series_across_the_series_switch_and_at_zero() {
        let c = Vector::<3>::new(0.1, -0.2, 0.3);
        let v = Vector::<3>::new(0.7, -0.4, 0.2);
        let x0 = Vector::<3>::new(0.4, 0.3, -0.1);
        let axis = Vector::<3>::new(1.0, 2.0, -2.0) / 3.0;
        for theta in [
            0.0,
            1e-300,
            1e-12,
            1e-8,
            1e-4,
            0.1,
            0.5,
            1.0 - 1e-12,
            1.0,
            1.0 + 1e-12,
            2.0,
            3.0,
        ] {
            let dt = 0.5;
            let w = axis * (theta / dt);
            let w = [w[0], w[1], w[2]];
            let field = rigid3(w, [c[0], c[1], c[2]], [v[0], v[1], v[2]]);
            let x = field.flow_map(&x0, 1.0, 1.0 + dt).0;
            let oracle = rigid_taylor(w, c, v, dt, x0);
            // Both are accurate to a few ulps of |x| ~ 1.
            assert!(
                (x - oracle).norm() < 4e-16 * 4.0,
                "theta = {theta}: {}",
                (x - oracle).norm()
            );
        }
        // Zero angular velocity: exactly the translation, exactly the identity Jacobian.
        let field = rigid3([0.0; 3], [1.0, 2.0, 3.0], [v[0], v[1], v[2]]);
        let (x, f) = field.flow_map(&x0, 0.0, 0.25);
        assert_eq!(f, Matrix::<3>::identity());
        assert_eq!(
            x,
            Vector::<3>::new(1.0, 2.0, 3.0) + (x0 - Vector::<3>::new(1.0, 2.0, 3.0)) + v * 0.25
        );
        assert!((x - (x0 + v * 0.25)).norm() < 1e-15);
    }

    #[test]
    fn rigid_with_translation_matches_numerical_integration() {
        let w = [1.0, -2.0, 3.0];
        let c = Vector::<3>::new(0.3, 0.1, -0.2);
        let v = Vector::<3>::new(0.5, -1.0, 2.0);
        let field = Advection::Rigid {
            angular_velocity: w,
            center: c,
            velocity: v,
        };
        let wm = skew::<3>(w);
        let rhs = |y: &Augmented<3>| Augmented(wm * (y.0 - c) + v, wm * y.1);
        for x0 in ring_points().iter().take(10) {
            // theta = |omega| dt = 3.7 * 3 ~ 11 rad: well past the small-angle branch.
            let (y, stats) = dopri5(rhs, Augmented(*x0, Matrix::identity()), 3.0, 1e-13);
            let (x, f) = field.flow_map(x0, 0.0, 3.0);
            // DOP5 at 1e-13 per step over ~ 1e3 steps: global error ~ 1e-11.
            assert!((x - y.0).norm() < 1e-10, "{}", (x - y.0).norm());
            assert!((f - y.1).norm() < 1e-10);
            assert!(stats.accepted > 10);
        }
    }

    #[test]
    fn swirl_unit_field_gradient_and_divergence() {
        let h = 1e-6;
        for k in 0..50 {
            let a = k as f64;
            let p3 = Vector::<3>::new((a * 0.37).fract(), (a * 0.61).fract(), (a * 0.83).fract());
            let (_, g) = swirl_unit(&p3);
            // Divergence-free to round-off (terms ~ 2 pi).
            assert!(g.trace().abs() < 1e-14, "{}", g.trace());
            for j in 0..3 {
                let mut e = Vector::<3>::zeros();
                e[j] = h;
                let fd = (swirl_unit(&(p3 + e)).0 - swirl_unit(&(p3 - e)).0) / (2.0 * h);
                // Central differences: h^2 |a'''| ~ 1e-12 * (2 pi)^3 * 4 plus 1e-16 / h.
                assert!(
                    (fd - g.column(j)).norm() < 1e-8,
                    "{}",
                    (fd - g.column(j)).norm()
                );
            }
            let p2 = Vector::<2>::new(p3[0], p3[1]);
            let (_, g) = swirl_unit(&p2);
            assert!(g.trace().abs() < 1e-14);
            for j in 0..2 {
                let mut e = Vector::<2>::zeros();
                e[j] = h;
                let fd = (swirl_unit(&(p2 + e)).0 - swirl_unit(&(p2 - e)).0) / (2.0 * h);
                assert!((fd - g.column(j)).norm() < 1e-8);
            }
        }
    }

    /// Grid of points in the swirl's cube (of side `scale` about `center`).
    fn grid<const D: usize>(center: Vector<D>, scale: f64, n: usize) -> Vec<Vector<D>> {
        let total = n.pow(D as u32);
        (0..total)
            .map(|mut i| {
                Vector::<D>::from_fn(|_, _| {
                    let k = i % n;
                    i /= n;
                    // Cell centres, off the invariant faces.
                    (k as f64 + 0.5) / n as f64 - 0.5
                }) * scale
                    + center
            })
            .collect()
    }

    /// Composes `steps` equal steps over [0, T] and returns (max |x_T - x_0| / scale,
    /// max |det F_{T/2 step product} - 1| over the steps, RHS evaluations per point).
    fn swirl_return<const D: usize>(
        field: &Advection<D>,
        pts: &[Vector<D>],
        steps: usize,
    ) -> (f64, f64, f64) {
        let Advection::Swirl { period, scale, .. } = *field else {
            unreachable!()
        };
        let mut worst = 0.0_f64;
        let mut worst_det = 0.0_f64;
        let mut evals = 0u64;
        for x0 in pts {
            let mut x = *x0;
            let mut det = 1.0;
            for k in 0..steps {
                let (t0, t1) = (
                    period * k as f64 / steps as f64,
                    period * (k + 1) as f64 / steps as f64,
                );
                let ((y, f), st) = field.flow_map_with_stats(&x, t0, t1);
                evals += u64::from(st.evaluations);
                x = y;
                det *= types::det(&f);
                worst_det = worst_det.max((det - 1.0).abs());
            }
            worst = worst.max((x - x0).norm() / scale);
        }
        (worst, worst_det, evals as f64 / pts.len() as f64)
    }

    #[test]
    fn swirl_2d_returns_after_the_period() {
        // LeVeque's single vortex on a 2 m square centred at (1, -1): T = 4 s, amplitude 1 / s.
        let tol = SWIRL_DEFAULT_TOLERANCE;
        let field = Advection::<2>::swirl(4.0, 1.0, Vector::<2>::new(1.0, -1.0), 2.0);
        field.validate().unwrap();
        let pts = grid(Vector::<2>::new(1.0, -1.0), 2.0, 12);
        for steps in [1, 2, 40] {
            let (ret, det, evals) = swirl_return(&field, &pts, steps);
            eprintln!(
                "swirl 2-D T = 4, tol {tol:e}, {steps} steps: return {ret:.2e} of scale, |det F - 1| <= {det:.2e}, {evals:.0} RHS evals / point"
            );
            // Global error of an adaptive DP5 run: a small multiple of the local tolerance;
            // 100 tol leaves room for the error growth in the strongly sheared vortex.
            assert!(ret < 100.0 * tol, "{ret}");
            assert!(det < 100.0 * tol, "{det}");
        }
        // A tighter tolerance tightens the return error (the error control works).
        let tight = Advection::Swirl {
            period: 4.0,
            amplitude: 1.0,
            center: Vector::<2>::new(1.0, -1.0),
            scale: 2.0,
            tolerance: 1e-13,
        };
        let (ret, det, evals) = swirl_return(&tight, &pts, 2);
        eprintln!(
            "swirl 2-D T = 4, tol 1e-13, 2 steps: return {ret:.2e}, |det F - 1| <= {det:.2e}, {evals:.0} RHS evals / point"
        );
        assert!(ret < 1e-11 && det < 1e-11, "{ret} {det}");
    }

    #[test]
    fn swirl_3d_returns_after_the_period() {
        // LeVeque's 3-D deformation: T = 3 s on the unit cube (here of side 0.5 m about the origin).
        let tol = SWIRL_DEFAULT_TOLERANCE;
        let field = Advection::<3>::swirl(3.0, 1.0, Vector::<3>::zeros(), 0.5);
        field.validate().unwrap();
        let pts = grid(Vector::<3>::zeros(), 0.5, 6);
        for steps in [2, 30] {
            let (ret, det, evals) = swirl_return(&field, &pts, steps);
            eprintln!(
                "swirl 3-D T = 3, tol {tol:e}, {steps} steps: return {ret:.2e} of scale, |det F - 1| <= {det:.2e}, {evals:.0} RHS evals / point"
            );
            assert!(ret < 100.0 * tol, "{ret}");
            assert!(det < 100.0 * tol, "{det}");
        }
        // The map over the whole period in one call is the identity (d sigma = 0 to round-off).
        let x0 = Vector::<3>::new(0.1, -0.05, 0.2);
        let (x, f) = field.flow_map(&x0, 0.0, 3.0);
        assert!((x - x0).norm() < 1e-15 && (f - Matrix::<3>::identity()).norm() < 1e-15);
        // Half way the field has really deformed the points (the test above is not vacuous).
        let moved = pts
            .iter()
            .map(|p| (field.flow_map(p, 0.0, 1.5).0 - p).norm())
            .fold(0.0, f64::max);
        assert!(moved > 0.1, "{moved}");
        // Every point stays in its cube (the faces are invariant; 1e-12: the tolerance times
        // the global error growth, far below the spacing).
        let (lo, hi) = field.swirl_cube().unwrap();
        assert_eq!(
            (lo, hi),
            (Vector::<3>::repeat(-0.25), Vector::<3>::repeat(0.25))
        );
        for p in &pts {
            let y = field.flow_map(p, 0.0, 1.5).0;
            assert!(y.iter().all(|c| c.abs() <= 0.25 + 1e-12));
        }
    }

    #[test]
    fn swirl_jacobian_matches_central_differences() {
        let field = Advection::Swirl {
            period: 3.0,
            amplitude: 1.0,
            center: Vector::<3>::zeros(),
            scale: 1.0,
            tolerance: 1e-14,
        };
        let h = 1e-5;
        for x0 in grid(Vector::<3>::zeros(), 0.8, 3).iter().take(10) {
            let (_, f) = field.flow_map(x0, 0.2, 1.1);
            for j in 0..3 {
                let mut e = Vector::<3>::zeros();
                e[j] = h;
                let fd = (field.flow_map(&(x0 + e), 0.2, 1.1).0
                    - field.flow_map(&(x0 - e), 0.2, 1.1).0)
                    / (2.0 * h);
                // h^2 |chi'''| ~ 1e-10 * O(100) plus the integrator's step-sequence noise 1e-14 / h.
                assert!(
                    (fd - f.column(j)).norm() < 1e-6 * (1.0 + f.norm()),
                    "{}",
                    (fd - f.column(j)).norm()
                );
            }
            assert!((types::det(&f) - 1.0).abs() < 1e-11);
        }
    }

    #[test]
    fn flow_map_points_independent_of_thread_count() {
        let field = Advection::<3>::swirl(3.0, 1.0, Vector::<3>::zeros(), 1.0);
        let start = grid(Vector::<3>::zeros(), 1.0, 6);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut xs = start.clone();
                let mut det = vec![0.0; xs.len()];
                field.flow_map_points(&mut xs, Some(&mut det), 0.1, 0.6);
                (xs, det)
            })
        };
        let (a, da) = run(1);
        let (b, db) = run(3);
        assert_eq!(a, b);
        assert_eq!(
            da.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
            db.iter().map(|d| d.to_bits()).collect::<Vec<_>>()
        );
        // And equal to the serial map.
        for (x0, x) in start.iter().zip(&a) {
            assert_eq!(field.flow_map(x0, 0.1, 0.6).0, *x);
        }
        // No field: positions untouched, det 1.
        let mut xs = start.clone();
        let mut det = vec![0.5; xs.len()];
        Advection::<3>::None.flow_map_points(&mut xs, Some(&mut det), 0.0, 1.0);
        assert_eq!(xs, start);
        assert!(det.iter().all(|&d| d == 1.0));
    }

    #[test]
    fn max_speed_bounds_the_velocity() {
        let rigid = rigid3([0.0, 3.0, 4.0], [0.1, 0.0, 0.0], [0.3, 0.0, -0.4]);
        let swirl2 = Advection::<2>::swirl(4.0, 1.5, Vector::<2>::new(0.2, 0.1), 2.0);
        let swirl3 = Advection::<3>::swirl(3.0, 1.5, Vector::<3>::zeros(), 2.0);
        let bc = Vector::<3>::new(0.0, 0.0, 0.1);
        let mut best = [0.0_f64; 3];
        for k in 0..20_000 {
            let a = k as f64;
            let d = Vector::<3>::new((a * 0.37).sin(), (a * 0.61).cos(), (a * 0.83).sin());
            let x = bc + d / d.norm().max(1.0);
            let t = (a * 0.1).fract() * 4.0;
            best[0] = best[0].max(rigid.velocity(&x, t).norm() / rigid.max_speed(&bc, 1.0, t));
            best[1] = best[1].max(
                swirl2.velocity(&Vector::<2>::new(x[0], x[1]), t).norm()
                    / swirl2.max_speed(&Vector::zeros(), 1.0, t),
            );
            best[2] = best[2].max(swirl3.velocity(&x, t).norm() / swirl3.max_speed(&bc, 1.0, t));
        }
        for b in best {
            assert!(b <= 1.0 && b > 0.5, "{best:?}");
        }
        assert_eq!(Advection::<3>::None.max_speed(&bc, 1.0, 0.0), 0.0);
        // |omega| r + |v| for the paper's scenes: 4 * 0.5.
        let paper = rigid3([0.0, 0.0, 4.0], [0.0; 3], [0.0; 3]);
        assert_eq!(paper.max_speed(&Vector::zeros(), 0.5, 0.0), 2.0);
    }

    #[test]
    fn validation_names_field_and_limit() {
        let e = Advection::<2>::Rigid {
            angular_velocity: [1.0, 0.0, 4.0],
            center: Vector::zeros(),
            velocity: Vector::zeros(),
        };
        assert_eq!(
            e.validate().unwrap_err().to_string(),
            "advection rigid: in 2-D the angular velocity must be about z, got x = 1 rad/s, y = 0 rad/s (must be 0)"
        );
        let e = rigid3([0.0, f64::NAN, 4.0], [0.0; 3], [0.0; 3]);
        assert_eq!(
            e.validate().unwrap_err().to_string(),
            "advection rigid: angular_velocity must be finite, got NaN"
        );
        let e = rigid3([0.0, 0.0, 4.0], [0.0; 3], [0.0, f64::INFINITY, 0.0]);
        assert_eq!(
            e.validate().unwrap_err().to_string(),
            "advection rigid: velocity must be finite, got inf"
        );
        let e = Advection::<3>::swirl(0.0, 1.0, Vector::zeros(), 1.0);
        assert_eq!(
            e.validate().unwrap_err().to_string(),
            "advection swirl: period must be > 0 s, got 0 s"
        );
        let e = Advection::<3>::swirl(1.0, 1.0, Vector::zeros(), -2.0);
        assert_eq!(
            e.validate().unwrap_err().to_string(),
            "advection swirl: scale must be > 0 m, got -2 m"
        );
        let e = Advection::<2>::Swirl {
            period: 1.0,
            amplitude: 1.0,
            center: Vector::zeros(),
            scale: 1.0,
            tolerance: 1e-16,
        };
        assert_eq!(
            e.validate().unwrap_err().to_string(),
            "advection swirl: tolerance must be in [1e-14, 1e-3], got 1e-16"
        );
        let e = Advection::<4>::swirl(1.0, 1.0, Vector::zeros(), 1.0);
        assert_eq!(
            e.validate().unwrap_err().to_string(),
            "advection swirl: only 2-D and 3-D scenes are supported, the scene is 4-D"
        );
        assert_eq!(Advection::<3>::None.validate(), Ok(()));
        assert_eq!(
            rigid3([0.0, 0.0, 4.0], [0.0; 3], [0.0; 3]).validate(),
            Ok(())
        );
        assert!(
            Advection::<2>::swirl(4.0, 1.0, Vector::zeros(), 1.0)
                .validate()
                .is_ok()
        );
    }

    /// Cost of the swirl map (run by the full test command; prints the numbers quoted in the
    /// report): `cargo test --release --lib swirl_cost -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn swirl_cost() {
        for tol in [1e-8, 1e-10, 1e-12] {
            let field = Advection::Swirl {
                period: 3.0,
                amplitude: 1.0,
                center: Vector::<3>::zeros(),
                scale: 1.0,
                tolerance: tol,
            };
            let pts = grid(Vector::<3>::zeros(), 1.0, 10);
            for steps in [2, 100, 1000] {
                let t = std::time::Instant::now();
                let (ret, det, evals) = swirl_return(&field, &pts, steps);
                let secs = t.elapsed().as_secs_f64();
                eprintln!(
                    "3-D swirl tol {tol:e}, {steps:4} steps/period: return {ret:.1e}, |det-1| {det:.1e}, {evals:6.0} evals/point/period, {:.1} us/point/period ({:.0} ns/eval), 1 thread",
                    secs / pts.len() as f64 * 1e6,
                    secs / (evals * pts.len() as f64) * 1e9
                );
            }
        }
    }

    #[test]
    fn non_finite_points_do_not_hang() {
        let field = Advection::<2>::swirl(4.0, 1.0, Vector::zeros(), 1.0);
        let (x, _) = field.flow_map(&Vector::<2>::new(f64::NAN, 0.0), 0.0, 1.0);
        assert!(x[0].is_nan());
    }
}
