//! The flux corrections of `Integration` and `Scheme`: the consistent-integration correction of
//! the gradients (`consistent_correction`, `correct_flux`) and the removal of the mean velocity
//! of a free cloud (`remove_mean_velocity`).

use rayon::prelude::*;

use crate::solver::neighbors::Adjacency;
use crate::solver::par;
use crate::solver::types::Vector;

use super::contact::WALL_CONTACT;
use super::shape::ShapeStage;
use super::spacing::median;

/// Variationally consistent integration (`Integration::Consistent`): per node a constant
/// `xi_a = (B_a - S_a) / V_a`, with `S_a = sum_p v_p grad N_a(x_p)` and
/// `V_a = sum_p v_p N_a(x_p)`, so that the corrected gradients
/// `grad~N_a(x_p) = grad N_a(x_p) + N_a(x_p) xi_a` integrate to `B_a` over the MPs:
/// `sum_p v_p grad~N_a(x_p) = B_a`, the boundary integral `int N_a n dA` that the one-point
/// quadrature `S_a` only approximates. `B_a` is known where it matters:
/// * interior nodes (not on the initial mesh's boundary and not on a wall): `B_a = 0`;
/// * nodes on a wall: `B_a` is normal to the wall, so only the tangential part of `S_a` is
///   removed (the normal part is what the wall takes, by the projection of stage 6);
/// * nodes of the free surface (the initial boundary, off the walls): no correction, the
///   paper's expansion into empty space.
///
/// Why (docs/numerics.md#volumes): with plain gradients a uniform density rho gives node `a`
/// the flux `kappa rho S_a`, the quadrature error itself, and the volume of the MPs then grows
/// at the rate `sum_a kappa rho |S_a|^2 / M_a >= 0` over the interior and the tangential parts
/// at the walls: a filled container keeps inflating its MPs and never reaches a uniform
/// density. With the correction the interior flux of a uniform density is zero, and the first
/// order volume change of a step, `sum_p v_p tr(sum_a dx_a (x) grad~N_a) = sum_a dx_a . B_a`,
/// comes from the free surface alone. Nodes no MP sees get no correction. Sums in a fixed order:
/// bitwise independent of the thread count.
pub(super) fn consistent_correction<const D: usize>(
    adj: &Adjacency,
    shape: &ShapeStage<D>,
    volumes: &[f64],
    nodes: &[Vector<D>],
    container: &crate::solver::container::Container<D>,
    boundary: &[usize],
) -> Vec<Vector<D>> {
    let t = adj.transpose();
    let mut slots: Vec<(f64, Vector<D>)> = vec![(0.0, Vector::<D>::zeros()); adj.nodes.len()];
    // `t_position` is a permutation of the slots (`Transpose::of`): every slot's pair lands
    // in node order, written by the task of its MP.
    par::scatter(&mut slots, &t.t_position, &adj.offsets, |p, slot| {
        let vp = volumes[p];
        (vp * shape.n[slot], shape.grad[slot] * vp)
    });
    let mut free_surface = vec![false; nodes.len()];
    for &a in boundary {
        free_surface[a] = true;
    }
    let contact = WALL_CONTACT * container.bounding_radius();
    let sums: Vec<(f64, Vector<D>)> = (0..nodes.len())
        .into_par_iter()
        .map(|a| {
            let mut va = 0.0;
            let mut sa = Vector::<D>::zeros();
            for &(vn, vg) in &slots[t.t_offsets[a]..t.t_offsets[a + 1]] {
                va += vn;
                sa += vg;
            }
            (va, sa)
        })
        .collect();
    // A node that MPs barely see (V_a -> 0 at a diffusion front) would get an unbounded
    // correction and velocity; below a tenth of the median V_a the correction is that of a
    // node with that support (the same floor as `Scheme::LumpedFloor`'s).
    let floor = CONSISTENT_FLOOR * median(sums.iter().map(|s| s.0).filter(|v| *v > 0.0));
    (0..nodes.len())
        .into_par_iter()
        .map(|a| {
            let (va, sa) = sums[a];
            if va <= 0.0 {
                return Vector::<D>::zeros();
            }
            let (distance, normal) = container.distance_and_normal(&nodes[a]);
            let target = if distance.is_finite() && distance.abs() <= contact {
                normal * sa.dot(&normal)
            } else if free_surface[a] {
                sa
            } else {
                Vector::<D>::zeros()
            };
            (target - sa) / va.max(floor)
        })
        .collect()
}

/// The floor of `consistent_correction`'s nodal volumes, as a fraction of their median.
pub(super) const CONSISTENT_FLOOR: f64 = 0.1;

/// The flux of the corrected gradients: `f_a += kappa M_a xi_a` (= `kappa sum_p m_p N_a xi_a`).
///
/// The paper's flux sums to zero over the nodes (partition of unity); the correction does not
/// where it replaces the quadrature by the boundary it stands for: at a uniform density its sum
/// is the walls' normal parts and the free surface's push, as in the continuum, where a wall
/// exerts the force that keeps the material in. Off the walls the sum is the quadrature error of
/// the free surface (interior nodes get `B_a = 0`, free-surface nodes keep `S_a`, and the two do
/// not cancel), and the MP centre of mass drifts by it: `remove_mean_velocity` takes it out.
pub(super) fn correct_flux<const D: usize>(
    flux: &mut [Vector<D>],
    nodal_mass: &[f64],
    xi: &[Vector<D>],
    kappa: f64,
) {
    for ((f, m), x) in flux.iter_mut().zip(nodal_mass).zip(xi) {
        *f += x * (kappa * m);
    }
}

/// Makes the nodal momentum off the walls zero, `sum_a M_a v_a = 0` over the nodes not in wall
/// contact, by a uniform velocity shift of those nodes (`Integration::Consistent`).
///
/// Why: the incremental update moves the MP centre of mass by exactly the nodal momentum,
/// `sum_p m_p dx_p = sum_a (sum_p m_p N_a(x_p)) dx_a = dt sum_a M_a v_a`. In free space diffusion
/// does not move the centre of mass (`d/dt int x rho = -kappa int_boundary rho n dA = 0`), and
/// the paper's lumped scheme keeps it exactly (`M_a v_a = f_a`, `sum_a f_a = 0` by the partition of
/// unity); the consistent correction's free-surface quadrature error breaks that (measured: the
/// expanding sphere, coarse, floor 0.1: 1.7e-3 R by kappa t = 0.2; docs/accuracy.md). A uniform shift is a
/// rigid translation: it changes no gradient, no F and no volume, only the drift. Wall nodes are
/// left out and their momentum kept: a wall legitimately pushes the material (the boundary
/// integral above is not zero there), so a filled container at uniform density (zero interior
/// flux) gets no shift. Sums in node order: bitwise independent of the thread count.
pub(super) fn remove_mean_velocity<const D: usize>(
    velocity: &mut [Vector<D>],
    nodal_mass: &[f64],
    nodes: &[Vector<D>],
    container: &crate::solver::container::Container<D>,
) {
    let contact = WALL_CONTACT * container.bounding_radius();
    let free: Vec<bool> = nodes
        .par_iter()
        .zip(nodal_mass)
        .map(|(x, m)| {
            let (distance, _) = container.distance_and_normal(x);
            *m > 0.0 && !(distance.is_finite() && distance.abs() <= contact)
        })
        .collect();
    let mut momentum = Vector::<D>::zeros();
    let mut mass = 0.0;
    for a in 0..nodes.len() {
        if free[a] {
            momentum += velocity[a] * nodal_mass[a];
            mass += nodal_mass[a];
        }
    }
    if mass > 0.0 {
        let shift = momentum / mass;
        for (v, f) in velocity.iter_mut().zip(&free) {
            if *f {
                *v -= shift;
            }
        }
    }
}
