//! The rigid motion's flow map in closed form (Rodrigues' formula and its integral).

use crate::solver::types::{Matrix, Vector};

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
pub(super) fn skew<const D: usize>(w: [f64; 3]) -> Matrix<D> {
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
pub(super) fn omega_norm<const D: usize>(w: [f64; 3]) -> f64 {
    if D == 2 {
        w[2].abs()
    } else {
        w[0].hypot(w[1]).hypot(w[2])
    }
}
