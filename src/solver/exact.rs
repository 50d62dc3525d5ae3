//! Exact references for tests and studies: a uniform ball (3-D) or disc (2-D) of radius `R`
//! \[m\] and density `rho0` [kg/m^D] diffusing in free space with diffusivity `kappa` [m^2/s].
//! Pure functions, no I/O.
//!
//! With `s = sqrt(4 kappa t)` \[m\] (the diffusion length), `h = R / s`, `m = r / s`:
//!
//! # 3-D density (closed form)
//! The solution is the convolution of the indicator with the heat kernel
//! `G(x, t) = (pi s^2)^(-3/2) exp(-|x|^2 / s^2)`. For a radial initial datum the 3-D heat
//! equation reduces to the 1-D one for `r u` (odd extension), so
//! ```text
//! rho(r, t) / rho0 = 1 / (r s sqrt(pi)) * int_0^R q [exp(-(r - q)^2/s^2) - exp(-(r + q)^2/s^2)] dq.
//! ```
//! With `int (u + r) exp(-u^2/s^2) du = -s^2/2 exp(-u^2/s^2) + r s sqrt(pi)/2 erf(u/s)` on both
//! exponentials:
//! ```text
//! rho / rho0 = 1/2 [erf((R - r)/s) + erf((R + r)/s)]
//!            - s / (2 r sqrt(pi)) [exp(-(R - r)^2/s^2) - exp(-(R + r)^2/s^2)]          (A)
//! ```
//! Evaluated without cancellation:
//! - `r -> 0`: the exponential difference is `2 exp(-(h^2 + m^2)) sinh(2 h m)`, so the second
//!   term is `(2 h / sqrt(pi)) exp(-(h^2 + m^2)) sinh(z)/z` with `z = 2 h m`, finite at `r = 0`
//!   (`sinh(z)/z -> 1`); for `z > 20` the two exponentials are used directly (no overflow).
//! - `r > R`: the first term is `1/2 [erfc((r - R)/s) - erfc((r + R)/s)]` (no `1 - 1`).
//! - `h < 1` (the ball is small against the diffusion length, late times): (A) cancels to
//!   `O(h^3)`. There the Taylor series in `h` about the midpoint `m` is used instead: with
//!   `phi(z) = exp(-z^2)/sqrt(pi)` and the Hermite polynomials `H_n`, the odd-order terms of
//!   `Phi(m - h) - Phi(m + h) - (phi(m - h) - phi(m + h)) / (2 m)` (`Phi = erfc / 2`) give
//!   `rho / rho0 = phi(m) sum_{k odd >= 3} h^k / k! * 2 (k - 1) H_{k-2}(m) / m`
//!   (the `k = 1` term vanishes exactly; `k = 3` is `4/3 h^3 phi(m)` = the point-source limit
//!   `M G(r, t)`). `H_{k-2}(m)/m` is a polynomial, run by a division-free scaled three-term
//!   recurrence (`a_n` below), summed until the terms fall below 1e-17 of the sum; for large `m`
//!   all terms are positive.
//! - far tail: where `(m - h)^2 > 745` the density underflows and 0 is returned.
//!
//! Accuracy (tests): the density agrees with a direct nested quadrature of the heat kernel over
//! the ball to 5e-14 relative (kappa t = 1e-3 to 5, r = 0 to 4 R), and the two branches agree to
//! 3e-13 for h in [0.5, 1.3].
//!
//! # 3-D enclosed mass (closed form)
//! `M(r, t) = 4 pi int_0^r q^2 rho(q, t) dq`. Inserting the 1-D form, extending the `q`
//! integral over `[-R, R]` (the two exponentials are mirror images) and integrating by parts in
//! the variable `w = R - q`:
//! ```text
//! M / (4 sqrt(pi) rho0 s^3) = sqrt(pi)/6 [(m^3 + h^3) erf(h + m) + (m^3 - h^3) erf(h - m)]
//!      + ((h^2 - h m + m^2)/6 - 1/12) exp(-(h + m)^2)
//!      - ((h^2 + h m + m^2)/6 - 1/12) exp(-(h - m)^2)
//! ```
//! symmetric in `(r, R)` as it must be (it is the Gaussian overlap of two balls). For `r > R`
//! the erf terms are rewritten with erfc so that the total mass `sqrt(pi)/3 h^3` is carried
//! exactly. Absolute accuracy ~1e-15 of the total mass for `h >~ 0.3` (the erf terms cancel to
//! `O(h^3)` below that: ~1e-16 / h^2).
//!
//! # 2-D disc
//! No elementary closed form: in polar coordinates the angular integral of the kernel gives
//! the modified Bessel function `I0`,
//! ```text
//! rho(r, t) / rho0 = 2/s^2 int_0^R q exp(-(r - q)^2/s^2) I0e(2 r q / s^2) dq,
//! ```
//! with the scaled `I0e(z) = exp(-z) I0(z)` (power series for `z <= 25`, all terms positive;
//! the asymptotic series beyond, truncated error `< exp(-2 z)`; ~1e-15 relative). The integrand
//! is positive; it is integrated by adaptive Gauss-Kronrod (7-15) to a relative tolerance of
//! 1e-13, on `[r - 27 s, r + 27 s]` clipped to `[0, R]` (outside, the kernel is below
//! `exp(-729)`). The enclosed mass is `2 pi int_0^r q rho dq`, by the same quadrature.
//! Tests: against a nested quadrature of the kernel over the disc to 5e-14 relative.
//!
//! # Lagrangian (mass-quantile) trajectories
//! Radial symmetry and monotonicity of `M(., t)` make the transport map between the initial
//! and the current density radial: a material point starting at radius `r0 <= R` moves along
//! its ray to the radius `r(t)` with `M(r(t), t) = M(r0, 0) = M_total (r0 / R)^D`. The root is
//! found by safeguarded Newton (derivative `dM/dr = |S^{D-1}| r^{D-1} rho`) inside a bracket
//! that is halved whenever the Newton step leaves it, to `|dr| <= 1e-14 s`. In 2-D, `M(., t)`
//! is first tabulated on panels of width `min(s, R)/4` with a degree-15 Legendre interpolant of
//! `dM/dr` per panel (16 Gauss points), so that a batch of radii costs one table (~1e4 density
//! evaluations) plus cheap Newton steps: 2,769 MPs in 0.03 s. Tests: `M(r(t), t)` equals
//! `M(r0, 0)` to 6e-15 of the total mass in both dimensions. `t = 0`
//! returns `r0` exactly; `r0 >= R` (all the mass inside) has no finite image for `t > 0` and
//! returns infinity.

use super::types::Vector;
use std::f64::consts::PI;

/// Invalid parameters of an exact solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExactError {
    /// Only 2-D and 3-D have exact references here.
    #[error("dimension {dim} has no exact reference (only 2 or 3)")]
    UnsupportedDimension {
        /// The dimension asked for.
        dim: usize,
    },
    /// The radius must be finite and > 0.
    #[error("ball radius {radius} m is invalid (must be finite and > 0)")]
    InvalidRadius {
        /// The radius given \[m\].
        radius: f64,
    },
    /// The density must be finite and > 0.
    #[error("density {density} kg/m^D is invalid (must be finite and > 0)")]
    InvalidDensity {
        /// The density given.
        density: f64,
    },
    /// The diffusivity must be finite and >= 0.
    #[error("diffusivity {kappa} m^2/s is invalid (must be finite and >= 0)")]
    InvalidKappa {
        /// The diffusivity given [m^2/s].
        kappa: f64,
    },
}

/// Mass-weighted RMS and max of a per-MP error (dimensionless).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorNorms {
    /// sqrt(sum m_p e_p^2 / sum m_p).
    pub rms: f64,
    /// max_p e_p.
    pub max: f64,
}

/// A uniform `D`-ball (`D` = 2: disc, 3: ball) diffusing in free space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiffusingBall<const D: usize> {
    /// Centre \[m\].
    pub center: Vector<D>,
    /// Initial radius R \[m\].
    pub radius: f64,
    /// Initial uniform density rho0 [kg/m^D].
    pub density: f64,
    /// Diffusivity kappa [m^2/s].
    pub kappa: f64,
}

/// Above this `h = R/s` the closed form (A) is used, below it the Hermite series.
const H_SERIES: f64 = 1.0;
/// Half-width of the integration window around `r` in the 2-D quadrature, in units of `s`:
/// the kernel factor exp(-v^2) is below 1e-313 beyond it.
const WINDOW: f64 = 27.0;
/// Relative tolerance of the adaptive quadrature.
const QUAD_TOL: f64 = 1e-13;

impl<const D: usize> DiffusingBall<D> {
    /// A ball of radius `radius` \[m\] and density `density` [kg/m^D] about `center` \[m\],
    /// diffusing with `kappa` [m^2/s].
    pub fn new(
        center: Vector<D>,
        radius: f64,
        density: f64,
        kappa: f64,
    ) -> Result<Self, ExactError> {
        if D != 2 && D != 3 {
            return Err(ExactError::UnsupportedDimension { dim: D });
        }
        if !(radius.is_finite() && radius > 0.0) {
            return Err(ExactError::InvalidRadius { radius });
        }
        if !(density.is_finite() && density > 0.0) {
            return Err(ExactError::InvalidDensity { density });
        }
        if !(kappa.is_finite() && kappa >= 0.0) {
            return Err(ExactError::InvalidKappa { kappa });
        }
        Ok(DiffusingBall {
            center,
            radius,
            density,
            kappa,
        })
    }

    /// Diffusion length `s = sqrt(4 kappa t)` \[m\]; NaN for `t < 0`.
    fn length(&self, t: f64) -> f64 {
        if t >= 0.0 {
            (4.0 * self.kappa * t).sqrt()
        } else {
            f64::NAN
        }
    }

    /// Total mass `rho0 |B_R|` \[kg\].
    pub fn total_mass(&self) -> f64 {
        let v = if D == 3 {
            4.0 / 3.0 * PI * self.radius.powi(3)
        } else {
            PI * self.radius * self.radius
        };
        self.density * v
    }

    /// Exact second moment `int |x - c|^2 rho dx` \[kg m^2\] at time `t` \[s\]:
    /// `D / (D + 2) R^2 M + 2 D kappa M t` (the free-space heat equation's moment law).
    pub fn second_moment(&self, t: f64) -> f64 {
        let d = D as f64;
        let m = self.total_mass();
        d / (d + 2.0) * self.radius * self.radius * m + 2.0 * d * self.kappa * m * t
    }

    /// Density [kg/m^D] at distance `r` \[m\] from the centre at time `t` \[s\] (`t < 0`: NaN).
    /// At `t = 0` (or `kappa = 0`) the initial data: `rho0` for `r <= R`, 0 beyond.
    pub fn density(&self, r: f64, t: f64) -> f64 {
        let r = r.abs();
        let s = self.length(t);
        if s.is_nan() || r.is_nan() {
            return f64::NAN;
        }
        if s == 0.0 {
            return if r <= self.radius { self.density } else { 0.0 };
        }
        let (h, m) = (self.radius / s, r / s);
        if m > h && (m - h) * (m - h) > 745.0 {
            return 0.0;
        }
        let u = if D == 3 {
            ball_density_unit(h, m)
        } else {
            disc_density_unit(h, m)
        };
        self.density * u.max(0.0)
    }

    /// Density [kg/m^D] at the point `x` \[m\] at time `t` \[s\].
    pub fn density_at(&self, x: Vector<D>, t: f64) -> f64 {
        self.density((x - self.center).norm(), t)
    }

    /// Mass \[kg\] inside the radius `r` \[m\] about the centre at time `t` \[s\].
    pub fn enclosed_mass(&self, r: f64, t: f64) -> f64 {
        let r = r.abs();
        let s = self.length(t);
        if s.is_nan() || r.is_nan() {
            return f64::NAN;
        }
        let total = self.total_mass();
        if s == 0.0 {
            return total * (r.min(self.radius) / self.radius).powi(D as i32);
        }
        if r == 0.0 {
            return 0.0;
        }
        if r.is_infinite() {
            return total;
        }
        if D == 3 {
            let (h, m) = (self.radius / s, r / s);
            (4.0 * PI.sqrt() * self.density * s.powi(3) * ball_mass_unit(h, m)).clamp(0.0, total)
        } else {
            let hi = r.min(self.radius + WINDOW * s);
            let f = |q: f64| 2.0 * PI * q * self.density(q, t);
            let mut breaks = vec![0.0];
            breaks.extend(
                [self.radius - s, self.radius, self.radius + s]
                    .into_iter()
                    .filter(|&b| b > 0.0 && b < hi),
            );
            breaks.push(hi);
            let mut sum = 0.0;
            for w in breaks.windows(2) {
                sum += adaptive(&f, w[0], w[1], QUAD_TOL);
            }
            sum.clamp(0.0, total)
        }
    }

    /// Radius \[m\] at time `t` \[s\] of the material point that started at radius `r0` \[m\]
    /// (`0 <= r0 < R`): the radius enclosing the same mass as `r0` did at `t = 0`.
    pub fn lagrangian_radius(&self, r0: f64, t: f64) -> f64 {
        self.lagrangian_radii(&[r0], t)[0]
    }

    /// [`Self::lagrangian_radius`] for many starting radii at one time (2-D shares one mass
    /// table between them).
    pub fn lagrangian_radii(&self, r0: &[f64], t: f64) -> Vec<f64> {
        let s = self.length(t);
        if s.is_nan() {
            return vec![f64::NAN; r0.len()];
        }
        if s == 0.0 {
            return r0.to_vec();
        }
        let total = self.total_mass();
        let d = D as i32;
        let tol = 1e-14 * s;
        if D == 3 {
            r0.iter()
                .map(|&r0| {
                    let r0 = r0.abs();
                    if r0 >= self.radius {
                        return f64::INFINITY;
                    }
                    let target = total * (r0 / self.radius).powi(d);
                    let mut hi = self.radius + s;
                    // Bounded: for r0 within round-off of R the target may exceed the
                    // computed total; the answer is then the (huge) last bracket end.
                    for _ in 0..200 {
                        if self.enclosed_mass(hi, t) >= target {
                            break;
                        }
                        hi *= 2.0;
                    }
                    solve_increasing(
                        |r| {
                            (
                                self.enclosed_mass(r, t) - target,
                                4.0 * PI * r * r * self.density(r, t),
                            )
                        },
                        0.0,
                        hi,
                        r0.clamp(0.0, hi),
                        tol,
                    )
                })
                .collect()
        } else {
            // Cumulative mass on panels of width min(s, R)/4 up to R + 27 s. On each panel the
            // mass flux f = 2 pi r rho is replaced by its degree-15 Legendre interpolant at 16
            // Gauss nodes (f varies on the scale s, so the interpolation error is ~(1/8)^16 of
            // f; the tests check M(r(t), t) against the adaptive quadrature to 1e-11 M), whose
            // integral from the panel start is a Legendre sum: Newton then costs no new
            // density evaluations.
            let width = 0.25 * s.min(self.radius);
            let end = self.radius + WINDOW * s;
            let panels = (end / width).ceil() as usize;
            let (nodes, weights) = gauss_legendre::<LEGENDRE_N>();
            let mut edges = Vec::with_capacity(panels + 1);
            let mut cum = Vec::with_capacity(panels + 1);
            let mut coef: Vec<[f64; LEGENDRE_N]> = Vec::with_capacity(panels);
            let mut acc = 0.0;
            edges.push(0.0);
            cum.push(0.0);
            for k in 0..panels {
                let (a, b) = (k as f64 * width, ((k + 1) as f64 * width).min(end));
                let values: [f64; LEGENDRE_N] = std::array::from_fn(|i| {
                    let q = 0.5 * (a + b) + 0.5 * (b - a) * nodes[i];
                    2.0 * PI * q * self.density(q, t)
                });
                let mut c = [0.0; LEGENDRE_N];
                for i in 0..LEGENDRE_N {
                    let p = legendre_all::<LEGENDRE_N>(nodes[i]);
                    for n in 0..LEGENDRE_N {
                        c[n] += (2 * n + 1) as f64 / 2.0 * weights[i] * values[i] * p[n];
                    }
                }
                acc += (b - a) * c[0];
                coef.push(c);
                edges.push(b);
                cum.push(acc);
            }
            r0.iter()
                .map(|&r0| {
                    let r0 = r0.abs();
                    if r0 >= self.radius {
                        return f64::INFINITY;
                    }
                    let target = total * (r0 / self.radius).powi(d);
                    let k = cum.partition_point(|&c| c < target).clamp(1, panels) - 1;
                    let (a, b) = (edges[k], edges[k + 1]);
                    let base = cum[k];
                    let c = &coef[k];
                    let guess =
                        a + (b - a) * ((target - base) / (cum[k + 1] - base)).clamp(0.0, 1.0);
                    solve_increasing(
                        |r| {
                            let tau = (2.0 * r - a - b) / (b - a);
                            // P_0 .. P_N at tau: the integral of P_n from -1 is
                            // (P_{n+1} - P_{n-1}) / (2 n + 1), that of P_0 is tau + 1.
                            let p = legendre_all::<{ LEGENDRE_N + 1 }>(tau);
                            let mut integral = c[0] * (tau + 1.0);
                            let mut value = c[0];
                            for n in 1..LEGENDRE_N {
                                integral += c[n] * (p[n + 1] - p[n - 1]) / (2 * n + 1) as f64;
                                value += c[n] * p[n];
                            }
                            (base + 0.5 * (b - a) * integral - target, value)
                        },
                        a,
                        b,
                        guess,
                        tol,
                    )
                })
                .collect()
        }
    }

    /// Error of a particle density against this solution, as the numpy prototype measured it (docs/numerics.md): the
    /// mass-weighted RMS and the max over MPs of `|m_p / v_p - rho(|x_p - c|, t)|`, both
    /// divided by the peak `rho(0, t)`. `points` \[m\], `masses` \[kg\], `volumes` \[m^D\] are
    /// per MP (equal lengths; extra entries of the longer ones are ignored).
    pub fn density_errors(
        &self,
        points: &[Vector<D>],
        masses: &[f64],
        volumes: &[f64],
        t: f64,
    ) -> ErrorNorms {
        let peak = self.density(0.0, t);
        let (mut sum, mut weight, mut max) = (0.0, 0.0, 0.0f64);
        for ((x, &m), &v) in points.iter().zip(masses).zip(volumes) {
            let e = (m / v - self.density_at(*x, t)).abs() / peak;
            sum += m * e * e;
            weight += m;
            max = max.max(e);
        }
        ErrorNorms {
            rms: (sum / weight).sqrt(),
            max,
        }
    }

    /// Error of particle positions against the exact Lagrangian trajectories: the
    /// mass-weighted RMS and the max over MPs of `|x_p - X(x0_p, t)|`, divided by the diffusion
    /// length `sqrt(2 D kappa t)` (the prototype's `sqrt(6 kappa t)` in 3-D). `initial` are the MPs'
    /// positions at `t = 0` \[m\], `points` at `t` \[m\], `masses` \[kg\].
    pub fn position_errors(
        &self,
        initial: &[Vector<D>],
        points: &[Vector<D>],
        masses: &[f64],
        t: f64,
    ) -> ErrorNorms {
        let r0: Vec<f64> = initial.iter().map(|x| (x - self.center).norm()).collect();
        let r = self.lagrangian_radii(&r0, t);
        let scale = (2.0 * D as f64 * self.kappa * t).sqrt();
        let (mut sum, mut weight, mut max) = (0.0, 0.0, 0.0f64);
        for (((x0, x), &m), (&a, &b)) in initial
            .iter()
            .zip(points)
            .zip(masses)
            .zip(r0.iter().zip(&r))
        {
            let d = x0 - self.center;
            let exact = if a == 0.0 {
                self.center
            } else {
                self.center + d * (b / a)
            };
            let e = (x - exact).norm() / scale;
            sum += m * e * e;
            weight += m;
            max = max.max(e);
        }
        ErrorNorms {
            rms: (sum / weight).sqrt(),
            max,
        }
    }

    /// Position \[m\] at time `t` \[s\] of the material point that started at `x0` \[m\] (inside the
    /// ball): same direction from the centre, radius [`Self::lagrangian_radius`].
    pub fn trajectory(&self, x0: Vector<D>, t: f64) -> Vector<D> {
        let d = x0 - self.center;
        let r0 = d.norm();
        if r0 == 0.0 || t == 0.0 {
            return x0;
        }
        self.center + d * (self.lagrangian_radius(r0, t) / r0)
    }
}

/// 3-D density / rho0 in units `h = R/s`, `m = r/s`.
fn ball_density_unit(h: f64, m: f64) -> f64 {
    if h < H_SERIES {
        ball_density_series(h, m)
    } else {
        ball_density_closed(h, m)
    }
}

/// The Hermite series branch of [`ball_density_unit`] (accurate for `h <~ 1.5`).
fn ball_density_series(h: f64, m: f64) -> f64 {
    let sqrt_pi = PI.sqrt();
    {
        // Scaled recurrence: a_n = h^n / n! * (H_n(m) if n even, H_n(m)/m if n odd);
        // rho = 2 h^2 / sqrt(pi) exp(-m^2) sum_{j odd} a_j / (j + 2).
        let (mut prev, mut cur) = (1.0, 2.0 * h); // a_0, a_1
        let mut sum = cur / 3.0;
        let mut n = 1usize;
        let mut small = 0;
        while n < 5000 {
            // a_{n+1} from a_n (n odd -> even), then a_{n+2} (even -> odd).
            let even = (2.0 * m * m * h * cur - 2.0 * h * h * prev) / (n + 1) as f64;
            let odd = (2.0 * h * even - 2.0 * h * h * cur) / (n + 2) as f64;
            prev = even;
            cur = odd;
            n += 2;
            let term = cur / (n + 2) as f64;
            sum += term;
            if term.abs() <= 1e-17 * sum.abs() && (n as f64) > 2.0 * m * h + 2.0 {
                small += 1;
                if small >= 2 {
                    break;
                }
            } else {
                small = 0;
            }
        }
        if sum <= 0.0 {
            return 0.0;
        }
        2.0 * h * h / sqrt_pi * (sum.ln() - m * m).exp()
    }
}

/// The closed-form branch (A) of [`ball_density_unit`] (accurate for `h >~ 0.5`).
fn ball_density_closed(h: f64, m: f64) -> f64 {
    let sqrt_pi = PI.sqrt();
    let first = if m <= h {
        0.5 * (libm::erf(h - m) + libm::erf(h + m))
    } else {
        0.5 * (libm::erfc(m - h) - libm::erfc(m + h))
    };
    let z = 2.0 * h * m;
    let second = if z == 0.0 {
        2.0 * h / sqrt_pi * (-h * h).exp()
    } else if z < 20.0 {
        2.0 * h / sqrt_pi * (-(h * h + m * m)).exp() * (z.sinh() / z)
    } else {
        (1.0 / (2.0 * m * sqrt_pi)) * ((-(m - h) * (m - h)).exp() - (-(m + h) * (m + h)).exp())
    };
    first - second
}

/// 3-D enclosed mass / (4 sqrt(pi) rho0 s^3) in units `h = R/s`, `m = r/s`.
fn ball_mass_unit(h: f64, m: f64) -> f64 {
    let sqrt_pi = PI.sqrt();
    let (m3, h3) = (m * m * m, h * h * h);
    let erf_part = if m <= h {
        sqrt_pi / 6.0 * ((m3 + h3) * libm::erf(h + m) + (m3 - h3) * libm::erf(h - m))
    } else {
        // erf(h + m) = 1 - erfc(h + m), erf(h - m) = -1 + erfc(m - h): the total mass
        // sqrt(pi)/3 h^3 comes out exactly.
        sqrt_pi / 6.0 * (2.0 * h3 - (m3 + h3) * libm::erfc(h + m) + (m3 - h3) * libm::erfc(m - h))
    };
    let exp_part = ((h * h - h * m + m * m) / 6.0 - 1.0 / 12.0) * (-(h + m) * (h + m)).exp()
        - ((h * h + h * m + m * m) / 6.0 - 1.0 / 12.0) * (-(h - m) * (h - m)).exp();
    erf_part + exp_part
}

/// 2-D density / rho0 in units `h = R/s`, `m = r/s` (quadrature over the disc's radius).
fn disc_density_unit(h: f64, m: f64) -> f64 {
    let f = |q: f64| 2.0 * q * (-(m - q) * (m - q)).exp() * bessel_i0e(2.0 * m * q);
    if m + WINDOW <= h {
        // The whole kernel window lies in the disc and the kernel integrates to 1 over the
        // plane: the missing tail is below exp(-729).
        return 1.0;
    }
    let lo = (m - WINDOW).max(0.0);
    let hi = (m + WINDOW).min(h);
    if lo >= hi {
        return 0.0;
    }
    // Break at the peak of the Gaussian factor and on its flanks, where the adaptive rule
    // needs resolution; outside m +- 8 the factor is below exp(-64) of the peak.
    let mut breaks = vec![lo];
    breaks.extend(
        [m - 8.0, m - 3.0, m - 1.0, m, m + 1.0, m + 3.0, m + 8.0]
            .into_iter()
            .filter(|&b| b > lo && b < hi),
    );
    breaks.push(hi);
    // Windows nearest the peak first; the far ones only need to be accurate against the sum.
    let mut windows: Vec<(f64, f64)> = breaks.windows(2).map(|w| (w[0], w[1])).collect();
    let gap = |w: &(f64, f64)| (w.0 - m).max(m - w.1).max(0.0);
    windows.sort_by(|x, y| gap(x).total_cmp(&gap(y)).then(x.0.total_cmp(&y.0)));
    let mut sum = 0.0;
    for (a, b) in windows {
        sum += adaptive_tol(&f, a, b, QUAD_TOL, QUAD_TOL * sum);
    }
    sum
}

/// `exp(-z) I0(z)` for `z >= 0`, ~1e-15 relative.
pub fn bessel_i0e(z: f64) -> f64 {
    let z = z.abs();
    if z <= 25.0 {
        // I0(z) = sum (z^2/4)^k / (k!)^2, positive terms.
        let q = 0.25 * z * z;
        let (mut term, mut sum) = (1.0f64, 1.0f64);
        let mut k = 1.0;
        while term > 1e-17 * sum {
            term *= q / (k * k);
            sum += term;
            k += 1.0;
        }
        sum * (-z).exp()
    } else {
        // I0e(z) ~ 1/sqrt(2 pi z) sum_k ((2k-1)!!)^2 / (k! 8^k z^k); the terms decrease
        // until k ~ 2 z, truncation error < exp(-2 z) relative.
        let (mut term, mut sum) = (1.0f64, 1.0f64);
        for k in 1..60 {
            let kk = k as f64;
            term *= (2.0 * kk - 1.0) * (2.0 * kk - 1.0) / (8.0 * kk * z);
            sum += term;
            if term < 1e-17 * sum {
                break;
            }
        }
        sum / (2.0 * PI * z).sqrt()
    }
}

/// Gauss-Legendre points per panel of the 2-D mass table.
const LEGENDRE_N: usize = 16;

/// Legendre polynomials `P_0 .. P_{N-1}` at `x` (three-term recurrence).
fn legendre_all<const N: usize>(x: f64) -> [f64; N] {
    let mut p = [0.0; N];
    p[0] = 1.0;
    if N > 1 {
        p[1] = x;
    }
    for n in 2..N {
        p[n] = ((2 * n - 1) as f64 * x * p[n - 1] - (n - 1) as f64 * p[n - 2]) / n as f64;
    }
    p
}

/// `N`-point Gauss-Legendre nodes and weights on [-1, 1] (Newton on `P_N` from the
/// Tricomi initial guesses; converged to round-off).
fn gauss_legendre<const N: usize>() -> ([f64; N], [f64; N]) {
    let mut x = [0.0; N];
    let mut w = [0.0; N];
    for i in 0..N {
        let mut z = (PI * (i as f64 + 0.75) / (N as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, z);
            for n in 2..=N {
                let p2 = ((2 * n - 1) as f64 * z * p1 - (n - 1) as f64 * p0) / n as f64;
                p0 = p1;
                p1 = p2;
            }
            dp = N as f64 * (z * p1 - p0) / (z * z - 1.0);
            let step = p1 / dp;
            z -= step;
            if step.abs() < 1e-16 {
                break;
            }
        }
        x[i] = z;
        w[i] = 2.0 / ((1.0 - z * z) * dp * dp);
    }
    (x, w)
}

/// Root of an increasing `f` (returning value and derivative) in `[lo, hi]` with
/// `f(lo) <= 0 <= f(hi)`: Newton from `guess`, falling back to bisection whenever the step
/// leaves the bracket; stops when the step or the bracket is below `tol`.
fn solve_increasing(
    f: impl Fn(f64) -> (f64, f64),
    mut lo: f64,
    mut hi: f64,
    guess: f64,
    tol: f64,
) -> f64 {
    let mut x = guess.clamp(lo, hi);
    for _ in 0..200 {
        let (v, dv) = f(x);
        if v == 0.0 {
            return x;
        }
        if v < 0.0 {
            lo = x;
        } else {
            hi = x;
        }
        let newton = x - v / dv;
        let next = if dv > 0.0 && newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        if (next - x).abs() <= tol || hi - lo <= tol {
            return next;
        }
        x = next;
    }
    x
}

/// Gauss-Kronrod 7-15 (QUADPACK qk15) nodes on [0, 1] of the half rule, Kronrod weights and
/// Gauss weights (for the odd-indexed nodes).
const XK: [f64; 8] = [
    0.991_455_371_120_812_6,
    0.949_107_912_342_758_5,
    0.864_864_423_359_769_1,
    0.741_531_185_599_394_4,
    0.586_087_235_467_691_1,
    0.405_845_151_377_397_2,
    0.207_784_955_007_898_5,
    0.0,
];
const WK: [f64; 8] = [
    0.022_935_322_010_529_22,
    0.063_092_092_629_978_55,
    0.104_790_010_322_250_2,
    0.140_653_259_715_525_9,
    0.169_004_726_639_267_9,
    0.190_350_578_064_785_4,
    0.204_432_940_075_298_9,
    0.209_482_141_084_727_8,
];
const WG: [f64; 4] = [
    0.129_484_966_168_869_7,
    0.279_705_391_489_276_7,
    0.381_830_050_505_118_9,
    0.417_959_183_673_469_4,
];

/// K15 estimate of `int_a^b f` and its error estimate |K15 - G7|.
fn kronrod(f: &impl Fn(f64) -> f64, a: f64, b: f64) -> (f64, f64) {
    let c = 0.5 * (a + b);
    let hw = 0.5 * (b - a);
    let fc = f(c);
    let mut k = WK[7] * fc;
    let mut g = WG[3] * fc;
    for j in 0..7 {
        let fs = f(c - hw * XK[j]) + f(c + hw * XK[j]);
        k += WK[j] * fs;
        if j % 2 == 1 {
            g += WG[j / 2] * fs;
        }
    }
    (k * hw, ((k - g) * hw).abs())
}

/// Globally adaptive Gauss-Kronrod quadrature of `f` over `[a, b]`: bisects the subinterval
/// with the largest error estimate until the total estimate is below `rel` of the integral
/// (or 1e-300 absolute), at most 4000 subintervals.
pub fn adaptive(f: &impl Fn(f64) -> f64, a: f64, b: f64, rel: f64) -> f64 {
    adaptive_tol(f, a, b, rel, 1e-300)
}

/// [`adaptive`] with the stopping rule `error <= max(rel |integral|, abs)`.
pub fn adaptive_tol(f: &impl Fn(f64) -> f64, a: f64, b: f64, rel: f64, abs: f64) -> f64 {
    if a == b {
        return 0.0;
    }
    let (k, e) = kronrod(f, a, b);
    let mut parts = vec![(a, b, k, e)];
    let (mut total, mut error) = (k, e);
    while error > (rel * total.abs()).max(abs).max(1e-300) && parts.len() < 4000 {
        let (i, _) =
            parts.iter().enumerate().fold(
                (0, -1.0),
                |best, (i, p)| if p.3 > best.1 { (i, p.3) } else { best },
            );
        let (pa, pb, pk, pe) = parts[i];
        let mid = 0.5 * (pa + pb);
        if mid <= pa || mid >= pb {
            break;
        }
        let (k1, e1) = kronrod(f, pa, mid);
        let (k2, e2) = kronrod(f, mid, pb);
        parts[i] = (pa, mid, k1, e1);
        parts.push((mid, pb, k2, e2));
        total += k1 + k2 - pk;
        error += e1 + e2 - pe;
    }
    // Re-sum in interval order for a total free of the running updates' round-off.
    parts.sort_by(|x, y| x.0.total_cmp(&y.0));
    parts.iter().map(|p| p.2).sum()
}

#[cfg(test)]
mod tests;
