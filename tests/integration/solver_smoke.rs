//! Smoke checks while the mesh module is being written (replaced by ball meshes later).

use otm_sim::solver::{advection::Advection, container::Container, *};

/// A Kuhn (Freudenthal) tetrahedralisation of the cube [-a, a]^3 with n cells a side.
pub fn cube_mesh(n: usize, a: f64) -> Discretisation<3> {
    let h = 2.0 * a / n as f64;
    let idx = |i: usize, j: usize, k: usize| (i * (n + 1) + j) * (n + 1) + k;
    let mut nodes = Vec::new();
    for i in 0..=n {
        for j in 0..=n {
            for k in 0..=n {
                nodes.push(Vector::<3>::new(-a + i as f64 * h, -a + j as f64 * h, -a + k as f64 * h));
            }
        }
    }
    let perms = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];
    let mut points = Vec::new();
    let mut volumes = Vec::new();
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                for p in perms {
                    let mut c = [i, j, k];
                    let mut v = vec![nodes[idx(c[0], c[1], c[2])]];
                    for &ax in &p {
                        c[ax] += 1;
                        v.push(nodes[idx(c[0], c[1], c[2])]);
                    }
                    let vol = ((v[1] - v[0]).cross(&(v[2] - v[0]))).dot(&(v[3] - v[0])).abs() / 6.0;
                    points.push((v[0] + v[1] + v[2] + v[3]) / 4.0);
                    volumes.push(vol);
                }
            }
        }
    }
    Discretisation { nodes, points, volumes }
}

#[test]
fn smoke_steps() {
    let disc = cube_mesh(6, 1.0);
    let mut s = Solver::new(Setup {
        discretisation: disc,
        density: 1.0,
        kappa: 1.0,
        container: Container::Ball { center: Vector::<3>::zeros(), radius: 7.0 },
        advection: Advection::None,
        settings: Settings::default(),
    })
    .unwrap();
    let m0 = s.report().total_mass;
    for _ in 0..20 {
        let r = s.step().unwrap().clone();
        eprintln!(
            "t {:.4} dt {:.2e} (diff {:.2e} disp {:.2e}) h {:.3} detmin {:.4} it {}/{:.2} vol {:.3} rmax {:.3} reb {} fb {} gr {} rej {} K {:.1}",
            r.time, r.dt, r.dt_limit_diffusive, r.dt_limit_displacement, r.h_min, r.min_det_f,
            r.newton_iterations_max, r.newton_iterations_mean, r.occupied_volume, r.max_node_radius,
            r.rebuilds, r.newton_fallbacks, r.neighborhood_growths, r.rejected_steps, r.neighbors_mean
        );
    }
    assert_eq!(s.report().total_mass, m0);
}
