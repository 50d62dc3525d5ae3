//! Accuracy and cost settings of the solver, with their defaults (measured: see `docs/`).

/// How nodal velocities are obtained from the lumped mass and the flux (eqs. 44-45).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scheme {
    /// The paper's row-sum lumped mass (eq. 45): `v_a = f_a / M_a` (`v_a = 0` where `M_a = 0`).
    Lumped,
    /// Lumped mass with a floor: `v_a = f_a / max(M_a, floor * median_b M_b)`.
    ///
    /// Nodes at the front lose their MP support (`M_a -> 0`) while their flux does not vanish as
    /// fast, so the plain scheme throws them ahead of the material (docs/numerics.md#the-front) and the
    /// front MPs over-expand. The floor bounds the velocity of poorly supported nodes by that of
    /// a node with `floor` times the typical support; it changes nothing where `M_a` is above the
    /// floor, i.e. in the bulk, and keeps the flux identities (`sum f_a = 0`) untouched since it
    /// acts on velocities only.
    LumpedFloor {
        /// Fraction of the median nodal mass (dimensionless, > 0). 0.1 in the prototype.
        floor: f64,
    },
}

/// How MP volumes follow the step map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum VolumeUpdate {
    /// The paper's `v_p *= det F_p` at the MP (Algorithm 1, step 6).
    PointJacobian,
    /// `v_p *= sum_a N_a(x_p) J_a` with `J_a` the volume-weighted average of `det F` over the MPs
    /// that node `a` serves: same total volume change, without the point-to-point noise of a
    /// one-point quadrature.
    NodalAverage,
}

/// How the shape-function gradients are integrated over the MPs (the flux and the step map's
/// gradient both use them).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Integration {
    /// The paper's: `grad N_a(x_p)` as evaluated, MP sums as a one-point quadrature each.
    Point,
    /// Variationally consistent (VCI; Chen, Wu, Yoon & You 2001): each node's gradients get a
    /// correction `N_a(x_p) xi_a` so that `sum_p v_p grad~N_a(x_p)` equals `B_a`: zero for an
    /// interior node, the normal part of the quadrature for a node on a wall, the quadrature
    /// itself on the free surface (`step/correction.rs`). Then a uniform density
    /// has no interior flux and the summed MP volume stops growing once a container is filled;
    /// what the front adds before that stays (disc_2d 1.14x the container; docs/numerics.md#volumes).
    /// Needs the mesh boundary (it tells the free surface); without one it acts as `Point`.
    /// The mean velocity of the nodes off the walls is removed, so that the MP centre of mass
    /// stays put in free space as with `Point` (`step/correction.rs` `remove_mean_velocity`).
    Consistent,
    /// `Point` while the material is in free space, `Consistent` at every step that starts
    /// with a node carrying mass on a wall. On the paper meshes the consistent correction costs
    /// free-space accuracy (medium sphere density 0.038 -> 0.052 with the floor and gamma 1.2)
    /// and in a filled container it is what keeps the density right (walled sphere 0.14 ->
    /// 0.015; docs/accuracy.md): this takes each where it is better. Free-space runs are
    /// those of `Point`, bit for bit.
    Walls,
}

/// How the max-ent locality `beta_p` of each MP is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BetaSchedule {
    /// The paper's: `beta_p = gamma / h_p^2` at every step.
    Fixed,
    /// A width that follows the diffusion length while it is shorter than the node spacing
    /// (accuracy-study FINDINGS, "Recommendation" 2):
    ///
    /// ```text
    ///   beta_p = clip( 1 / (2 c^2 (K + kappa dt / 2)),  gamma / h_p^2,  gamma_max / h_p^2 )
    ///   dt    <= max(0.25 K / kappa, first_dt h_min^2 / kappa)   while some beta_p > gamma / h_p^2
    ///   dt    <= 0.5 / (kappa max_p beta_p)
    /// ```
    ///
    /// with `K = int kappa dt` the diffusion integral since the initial state (`2 K` is the
    /// variance of the heat kernel the material has been smoothed by; it is `kappa t` for a
    /// constant kappa) and `h_min` the smallest node spacing. Early on the initial
    /// discontinuity is narrower than the nodes, and the paper's width puts a third of an interior
    /// MP's weight on the fast surface nodes; a sharper width keeps the early flux local. Once
    /// `K` has passed `h_p^2 / (2 c^2 gamma)` every MP is back at `gamma / h_p^2` and the step
    /// is the paper's. The neighbour lists stay those of `gamma` (a superset of what a sharper
    /// width needs, at least 12 nodes on every mesh here).
    Diffusion {
        /// `c`: the width as a multiple of the diffusion length `sqrt(2 K)` (> 0). Default 1.
        width: f64,
        /// Sharpest locality `gamma_max >= gamma` (dimensionless). Default 8.
        gamma_max: f64,
        /// The first step, `dt_0 = first_dt h_min^2 / kappa` (dimensionless, > 0). Default 0.005
        /// (the study's 2e-4 s on the paper meshes).
        first_dt: f64,
    },
}

impl BetaSchedule {
    /// The schedule with the study's values (`c = 1`, `gamma_max = 8`, `first_dt = 0.005`).
    pub const DIFFUSION: Self = Self::Diffusion {
        width: 1.0,
        gamma_max: 8.0,
        first_dt: 0.005,
    };
}

/// Solver settings. Every field has a default that the accuracy tables in `docs/` justify.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// Locality of the max-ent shape functions, `beta = gamma / h^2` (dimensionless, > 0).
    /// Default 1.8 (best accuracy of 0.5..10 in the prototype's sweep; docs/accuracy.md).
    pub gamma: f64,
    /// Which nearest node defines the local spacing `h_p` of an MP (>= 1). Default `D + 1`
    /// (4th nearest in 3-D): the smallest number of nodes that can enclose a point.
    pub spacing_neighbor: Option<usize>,
    /// Neighbour cutoff: nodes with `exp(-beta r^2) < neighbor_tolerance` are dropped
    /// (dimensionless, in (0, 1)). Default 1e-6.
    pub neighbor_tolerance: f64,
    /// Diffusive time-step factor `c` in `dt <= c h_min^2 / kappa` (eq. 46), dimensionless, > 0.
    /// Default 0.25.
    pub dt_factor: f64,
    /// Largest nodal displacement per step as a fraction of the node's nearest-node distance
    /// (dimensionless, > 0). Default 0.5 (docs/numerics.md#stability: the failure mode is a fold after one
    /// large first step).
    pub max_displacement: f64,
    /// Advective Courant number: `dt <= courant * h_min / max |u|` when diffusion and a non-rigid
    /// field are both active (dimensionless, > 0). Default 0.5.
    pub courant: f64,
    /// Rebuild the neighbour lists when the largest stretch since the last rebuild,
    /// `max_p |F_p^T F_p - I|`, passes this (dimensionless, >= 0; 0 rebuilds every step).
    /// Default 0.3: every density and position error of the accuracy table agrees within
    /// 3e-4 from 0.05 to 1.0, and 0.3 costs ~25 % less CPU than 0.05, which rebuilt every step
    /// (docs/performance.md).
    pub rebuild_tolerance: f64,
    /// Mass matrix / velocity scheme. Default [`Scheme::Lumped`] (the paper's).
    pub scheme: Scheme,
    /// MP volume update. Default [`VolumeUpdate::PointJacobian`] (the paper's).
    pub volume_update: VolumeUpdate,
    /// Integration of the gradients. Default [`Integration::Point`] (the paper's).
    pub integration: Integration,
    /// Max-ent width schedule. Default [`BetaSchedule::Fixed`] (the paper's).
    pub beta_schedule: BetaSchedule,
    /// Newton settings of the shape functions.
    pub newton: super::max_ent::NewtonSettings,
    /// Worker threads of the solver's own pool (0: one per core). Results do not depend on it.
    pub threads: usize,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            gamma: 1.8,
            spacing_neighbor: None,
            neighbor_tolerance: 1e-6,
            dt_factor: 0.25,
            max_displacement: 0.5,
            courant: 0.5,
            rebuild_tolerance: 0.3,
            scheme: Scheme::Lumped,
            volume_update: VolumeUpdate::PointJacobian,
            integration: Integration::Point,
            beta_schedule: BetaSchedule::Fixed,
            newton: Default::default(),
            threads: 0,
        }
    }
}

impl Settings {
    /// Checks every field; the error names the field and its limit.
    pub fn validate(&self) -> Result<(), super::SolverError> {
        use super::error::SolverError::InvalidSetting as E;
        let pos = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(E {
                    name,
                    value: v,
                    limit: "must be finite and > 0",
                })
            }
        };
        pos("gamma", self.gamma)?;
        pos("dt_factor", self.dt_factor)?;
        pos("max_displacement", self.max_displacement)?;
        pos("courant", self.courant)?;
        pos("newton.tolerance", self.newton.tolerance)?;
        if !(self.neighbor_tolerance > 0.0 && self.neighbor_tolerance < 1.0) {
            return Err(E {
                name: "neighbor_tolerance",
                value: self.neighbor_tolerance,
                limit: "must be in (0, 1)",
            });
        }
        if !(self.rebuild_tolerance.is_finite() && self.rebuild_tolerance >= 0.0) {
            return Err(E {
                name: "rebuild_tolerance",
                value: self.rebuild_tolerance,
                limit: "must be finite and >= 0",
            });
        }
        if let Scheme::LumpedFloor { floor } = self.scheme {
            pos("scheme.floor", floor)?;
        }
        if let BetaSchedule::Diffusion {
            width,
            gamma_max,
            first_dt,
        } = self.beta_schedule
        {
            pos("beta_schedule.width", width)?;
            pos("beta_schedule.first_dt", first_dt)?;
            if !(gamma_max.is_finite() && gamma_max >= self.gamma) {
                return Err(E {
                    name: "beta_schedule.gamma_max",
                    value: gamma_max,
                    limit: "must be finite and >= gamma",
                });
            }
        }
        if self.spacing_neighbor == Some(0) {
            return Err(E {
                name: "spacing_neighbor",
                value: 0.0,
                limit: "must be >= 1",
            });
        }
        if self.newton.max_iterations == 0 {
            return Err(E {
                name: "newton.max_iterations",
                value: 0.0,
                limit: "must be >= 1",
            });
        }
        Ok(())
    }
}

/// Names of the accuracy presets, cheapest first.
pub const PRESETS: [&str; 3] = ["draft", "balanced", "precise"];

impl Settings {
    /// The settings of a named accuracy preset (`draft`, `balanced`, `precise`), or None.
    ///
    /// Chosen from the measured speed/accuracy map (`otm_sim study`, docs/accuracy.md; expanding
    /// sphere, kappa t = 0.2, density RMS / position error):
    /// * `draft`: longer steps (displacement limit 1.0), a 1e-4 cutoff (34 instead of 57
    ///   neighbours per MP on medium) and rare rebuilds: 0.55-0.75x the steps and 0.45x the wall
    ///   time at the same error (medium 0.040 / 0.044, fine 0.037 / 0.058), a lower min det F.
    /// * `balanced`: the defaults (medium 0.040 / 0.043, fine 0.037 / 0.058).
    /// * `precise`: gamma 1.2 and [`Integration::Walls`] (`otm_sim study --only matrix`,
    ///   docs/accuracy.md#combinations): of the 20 combinations measured on the paper meshes
    ///   the best density on medium and fine with a position error within 5 % of the best,
    ///   medium 0.037 / 0.038, fine 0.026 / 0.040, and in a filled container (walled, kappa t =
    ///   0.5) density 0.015 against `balanced`'s 0.112; 0.89x / 1.07x the MP-steps of `balanced`
    ///   on medium / fine (1.2x / 1.6x the wall time: gamma 1.2 has more neighbours) and 1.4x in
    ///   the container. The consistent integration everywhere would cost free-space accuracy
    ///   (medium 0.051 / 0.040) and the point integration everywhere the container's (0.139).
    ///   The mass floor would halve the free-space steps at fine position 0.033 but medium
    ///   position 0.040, and it moves the centre of mass (1e-4 R).
    pub fn preset(name: &str) -> Option<Self> {
        let base = Self::default();
        match name {
            "draft" => Some(Self {
                max_displacement: 1.0,
                neighbor_tolerance: 1e-4,
                rebuild_tolerance: 1.0,
                ..base
            }),
            "balanced" => Some(base),
            "precise" => Some(Self {
                gamma: 1.2,
                integration: Integration::Walls,
                ..base
            }),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_exists_and_is_valid() {
        for name in PRESETS {
            let s = Settings::preset(name).unwrap_or_else(|| panic!("preset {name}"));
            s.validate()
                .unwrap_or_else(|e| panic!("preset {name}: {e}"));
        }
        assert_eq!(Settings::preset("balanced"), Some(Settings::default()));
        assert!(Settings::preset("fast").is_none());
        // The presets differ where the study says they should.
        let precise = Settings::preset("precise").unwrap();
        assert_eq!(precise.scheme, Scheme::Lumped);
        assert_eq!(precise.integration, Integration::Walls);
        assert_eq!(precise.beta_schedule, BetaSchedule::Fixed);
        assert_eq!(precise.gamma, 1.2);
        assert!(Settings::preset("draft").unwrap().neighbor_tolerance > precise.neighbor_tolerance);
    }
}
