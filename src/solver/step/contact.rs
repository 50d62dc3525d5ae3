//! Nodes that carry mass ([`CARRYING_FRACTION`]) and nodes on the container's wall: which are ([`touches_wall`], within [`WALL_CONTACT`]) and the
//! part of a velocity that moves a wall node along or off its wall ([`sliding_velocity`]).

use rayon::prelude::*;

use crate::solver::container::Container;
use crate::solver::types::Vector;

/// Nodes whose lumped mass is below this fraction of the mean nodal mass `M / N` do not count as
/// carrying mass for the time-step limits: they are the massless runaway nodes of the front
/// (docs/numerics.md#the-front), which no MP sees, and whose spacing says nothing about the material.
pub(super) const CARRYING_FRACTION: f64 = 1e-3;

/// A node counts as on the wall within this fraction of the container's bounding radius
/// (stage 6 puts nodes on it to round-off).
pub(super) const WALL_CONTACT: f64 = 1e-9;

/// Whether a node that carries mass (`CARRYING_FRACTION`) lies on the container's wall
/// (`Integration::Walls`). Order-independent: the same for any thread count.
pub(super) fn touches_wall<const D: usize>(
    container: &Container<D>,
    nodes: &[Vector<D>],
    nodal_mass: &[f64],
    total_mass: f64,
) -> bool {
    let radius = container.bounding_radius();
    if !radius.is_finite() {
        return false;
    }
    let contact = WALL_CONTACT * radius;
    let carrying = CARRYING_FRACTION * total_mass / nodes.len() as f64;
    nodes.par_iter().zip(nodal_mass).any(|(x, &m)| {
        m > carrying && {
            let d = container.signed_distance(x);
            d.is_finite() && d.abs() <= contact
        }
    })
}

/// The part of a node's velocity that moves it: `v` without its outward normal component when
/// the node lies on the wall (within `contact` of it), where stage 6's projection removes that
/// component; `v` itself anywhere else. At an edge or corner only the nearest wall's component
/// is removed (a bound on the displacement, not the displacement).
pub(super) fn sliding_velocity<const D: usize>(
    container: &Container<D>,
    x: &Vector<D>,
    v: &Vector<D>,
    contact: f64,
) -> Vector<D> {
    let (distance, normal) = container.distance_and_normal(x);
    if !(distance.is_finite() && distance.abs() <= contact) {
        return *v;
    }
    let outward = v.dot(&normal);
    if outward > 0.0 {
        v - normal * outward
    } else {
        *v
    }
}
