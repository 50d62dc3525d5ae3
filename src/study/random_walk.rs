//! Random-walk particle tracking (RWPT), the standard particle method for advection-dispersion
//! (as in RW3D and MODPATH-RW), with densities by kernel density estimation (KDE): the baseline
//! the OTM scheme is compared with in `otm_sim study`.
//!
//! * Particles: `n` equal masses `M / n`, sampled uniformly in the initial ball (seeded).
//! * Step: `x += sqrt(2 kappa dt) xi`, `xi` standard normal per coordinate (Box-Muller on
//!   `fastrand`), then reflection at a spherical container wall (`|x| > R_c`: `x <- x (2 R_c -
//!   |x|) / |x|`). For free-space diffusion the Gaussian increment is exact for any `dt`, so all
//!   of the error is sampling noise plus the KDE's bias; `dt` only sets the cost.
//! * Density: Gaussian-kernel KDE evaluated at the particles themselves, leave-one-out (the
//!   particle's own kernel would add `m / ((2 pi)^(D/2) h^D)`, a bias that does not vanish as
//!   the other particles converge), with the kernel truncated at `KDE_CUTOFF` bandwidths and
//!   renormalised by its mass inside the cutoff.
//! * Bandwidth: Silverman's rule of thumb for a `D`-variate Gaussian kernel,
//!   `h = sigma (4 / ((D + 2) n))^(1 / (D + 4))` with `sigma` the RMS of the per-axis standard
//!   deviations ([`silverman_bandwidth`]). It is optimal for Gaussian data and oversmooths
//!   sharper profiles; the study also reports the best bandwidth in hindsight (an oracle that
//!   needs the exact solution, so an optimistic bound for RWPT).

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::solver::Vector;

/// Kernel truncation radius in bandwidths. The 3-D Gaussian puts 1.1e-3 of its mass beyond 4 h;
/// the truncated kernel is renormalised, so the cutoff changes the estimate by less than that.
pub const KDE_CUTOFF: f64 = 4.0;

/// A standard normal deviate (Box-Muller; `fastrand` has no normal distribution).
fn normal(rng: &mut fastrand::Rng) -> f64 {
    loop {
        let u = rng.f64();
        if u > 0.0 {
            let v = rng.f64();
            return (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos();
        }
    }
}

/// Equal-mass particles of a random walk.
pub struct RandomWalk<const D: usize> {
    /// Positions \[m\].
    pub positions: Vec<Vector<D>>,
    /// Mass of each particle \[kg\].
    pub mass: f64,
    /// Diffusivity [m^2/s].
    pub kappa: f64,
    /// Radius of the reflecting spherical wall about the origin \[m\] (infinite: none).
    pub wall_radius: f64,
    /// Time \[s\].
    pub time: f64,
    rng: fastrand::Rng,
}

impl<const D: usize> RandomWalk<D> {
    /// `n` particles uniform in the ball of radius `radius` \[m\] about the origin carrying the
    /// ball's mass at density `density` [kg/m^D], with a reflecting wall at `wall_radius` \[m\].
    pub fn uniform_ball(
        n: usize,
        radius: f64,
        density: f64,
        kappa: f64,
        wall_radius: f64,
        seed: u64,
    ) -> Self {
        let mut rng = fastrand::Rng::with_seed(seed);
        let mut positions = Vec::with_capacity(n);
        while positions.len() < n {
            let x = Vector::<D>::from_fn(|_, _| radius * (2.0 * rng.f64() - 1.0));
            if x.norm() < radius {
                positions.push(x);
            }
        }
        let mass = density * crate::mesh::ball_volume::<D>(radius) / n as f64;
        Self {
            positions,
            mass,
            kappa,
            wall_radius,
            time: 0.0,
            rng,
        }
    }

    /// Advances to time `t` \[s\] in equal steps of at most `dt` \[s\].
    pub fn advance_to(&mut self, t: f64, dt: f64) {
        let remaining = t - self.time;
        if remaining <= 0.0 {
            return;
        }
        let steps = (remaining / dt).ceil().max(1.0) as usize;
        let h = remaining / steps as f64;
        let sigma = (2.0 * self.kappa * h).sqrt();
        let rc = self.wall_radius;
        for _ in 0..steps {
            for x in &mut self.positions {
                for k in 0..D {
                    x[k] += sigma * normal(&mut self.rng);
                }
                let r = x.norm();
                if r > rc {
                    // Reflection; a second crossing (r > 3 R_c) cannot happen for steps
                    // much shorter than R_c^2 / kappa.
                    *x *= (2.0 * rc - r).max(0.0) / r;
                }
            }
        }
        self.time = t;
    }

    /// [`Self::advance_to`] with a rigid rotation at `omega` \[rad/s\] about the origin in the
    /// (x, y) plane (the z axis in 3-D): each step rotates every particle exactly by `omega h`,
    /// then adds the Gaussian step. Diffusion commutes with the rotation, so the positions are
    /// exact in distribution for any `dt`. The wall is ignored (free space).
    pub fn advance_rotating_to(&mut self, t: f64, dt: f64, omega: f64) {
        let remaining = t - self.time;
        if remaining <= 0.0 || D < 2 {
            return;
        }
        let steps = (remaining / dt).ceil().max(1.0) as usize;
        let h = remaining / steps as f64;
        let sigma = (2.0 * self.kappa * h).sqrt();
        let (sn, cs) = (omega * h).sin_cos();
        for _ in 0..steps {
            for x in &mut self.positions {
                let (a, b) = (x[0], x[1]);
                x[0] = cs * a - sn * b;
                x[1] = sn * a + cs * b;
                for k in 0..D {
                    x[k] += sigma * normal(&mut self.rng);
                }
            }
        }
        self.time = t;
    }
}

/// Silverman's rule-of-thumb bandwidth \[m\] for a `D`-variate Gaussian KDE of `points`.
pub fn silverman_bandwidth<const D: usize>(points: &[Vector<D>]) -> f64 {
    let n = points.len() as f64;
    let mean: Vector<D> = points.iter().sum::<Vector<D>>() / n;
    let var: f64 = points
        .iter()
        .map(|x| (x - mean).norm_squared())
        .sum::<f64>()
        / (n - 1.0).max(1.0)
        / D as f64;
    var.sqrt() * (4.0 / ((D as f64 + 2.0) * n)).powf(1.0 / (D as f64 + 4.0))
}

/// Mass of the `D`-variate standard Gaussian inside radius `a`.
fn gaussian_mass_within<const D: usize>(a: f64) -> f64 {
    let e = libm::erf(a / std::f64::consts::SQRT_2);
    if D == 2 {
        1.0 - (-a * a / 2.0).exp()
    } else if D == 3 {
        e - (2.0 / std::f64::consts::PI).sqrt() * a * (-a * a / 2.0).exp()
    } else {
        e
    }
}

/// Leave-one-out Gaussian KDE of equal-mass particles, evaluated at each particle [kg/m^D]:
/// `rho_i = m sum_{j != i} K_h(x_i - x_j)`, truncated at [`KDE_CUTOFF`] `h` and renormalised.
pub fn kde_at_particles<const D: usize>(points: &[Vector<D>], mass: f64, h: f64) -> Vec<f64> {
    use rayon::prelude::*;
    let coords: Vec<[f64; D]> = points.iter().map(|x| (*x).into()).collect();
    let Ok(tree) = ImmutableKdTree::<f64, D>::new_from_slice(&coords) else {
        // Non-finite coordinates: no estimate.
        return vec![f64::NAN; points.len()];
    };
    let cut = KDE_CUTOFF * h;
    let norm = mass
        / ((2.0 * std::f64::consts::PI).powf(D as f64 / 2.0)
            * h.powi(D as i32)
            * gaussian_mass_within::<D>(KDE_CUTOFF));
    let inv = 1.0 / (2.0 * h * h);
    coords
        .par_iter()
        .enumerate()
        .map(|(i, q)| {
            let found = tree
                .query(q)
                .within::<SquaredEuclidean<f64>>(cut * cut)
                .unsorted()
                .execute();
            let s: f64 = found
                .iter()
                .filter(|nb| nb.item as usize != i)
                .map(|nb| (-nb.distance * inv).exp())
                .sum();
            s * norm
        })
        .collect()
}

/// Gaussian KDE of equal-mass particles at arbitrary points `at` [kg/m^D] (every particle
/// counts), truncated at [`KDE_CUTOFF`] `h` and renormalised as [`kde_at_particles`].
pub fn kde_at<const D: usize>(
    points: &[Vector<D>],
    mass: f64,
    h: f64,
    at: &[Vector<D>],
) -> Vec<f64> {
    use rayon::prelude::*;
    let coords: Vec<[f64; D]> = points.iter().map(|x| (*x).into()).collect();
    let Ok(tree) = ImmutableKdTree::<f64, D>::new_from_slice(&coords) else {
        return vec![f64::NAN; at.len()];
    };
    let cut = KDE_CUTOFF * h;
    let norm = mass
        / ((2.0 * std::f64::consts::PI).powf(D as f64 / 2.0)
            * h.powi(D as i32)
            * gaussian_mass_within::<D>(KDE_CUTOFF));
    let inv = 1.0 / (2.0 * h * h);
    at.par_iter()
        .map(|x| {
            let q: [f64; D] = (*x).into();
            let found = tree
                .query(&q)
                .within::<SquaredEuclidean<f64>>(cut * cut)
                .unsorted()
                .execute();
            found
                .iter()
                .map(|nb| (-nb.distance * inv).exp())
                .sum::<f64>()
                * norm
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_have_the_diffusive_variance() {
        // 20000 particles from the origin, kappa t = 0.5: per-axis variance 2 kappa t = 1.
        let mut rw = RandomWalk::<3>::uniform_ball(20_000, 1e-9, 1.0, 1.0, f64::INFINITY, 3);
        rw.advance_to(0.5, 0.05);
        let var = rw.positions.iter().map(|x| x.norm_squared()).sum::<f64>() / 20_000.0 / 3.0;
        // sampling error of a variance of 60000 squares: ~ sqrt(2/60000) = 0.6 %; 3 % is 5 sigma
        assert!((var - 1.0).abs() < 0.03, "variance {var}");
    }

    #[test]
    fn reflection_keeps_particles_inside() {
        let mut rw = RandomWalk::<3>::uniform_ball(2000, 1.0, 1.0, 1.0, 1.5, 4);
        rw.advance_to(1.0, 0.01);
        assert!(rw.positions.iter().all(|x| x.norm() <= 1.5));
    }
}
