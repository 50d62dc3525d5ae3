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
//!
//! Layout: this file is the facade (the field type, its checks and the maps it offers);
//! `rigid.rs` holds the closed-form rigid map, `swirl.rs` LeVeque's unit field and its
//! pseudo-time, `ode.rs` the Dormand-Prince integrator the swirl's map is computed with.

mod ode;
mod rigid;
mod swirl;
#[cfg(test)]
mod tests;

pub use ode::IntegrationStats;
pub use rigid::RigidStep;
pub use swirl::{SWIRL_DEFAULT_TOLERANCE, SWIRL_MAX_TOLERANCE, SWIRL_MIN_TOLERANCE};

use super::types::{self, Matrix, Vector};
use ode::{Augmented, dopri5};
use rigid::{omega_norm, skew};
use std::f64::consts::PI;
use swirl::{swirl_pseudo_time, swirl_unit};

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
