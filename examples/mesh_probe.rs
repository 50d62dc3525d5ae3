//! Mesh probe (docs/numerics.md#meshes): builds a unit-ball mesh from a jittered
//! lattice plus Fibonacci sphere points with the given sizing, triangulates it with
//! `mesh::delaunay3`, puts MPs at the barycentres, scales to the exact volume, and runs the
//! default scheme (expanding sphere, kappa = 1) to kappa t = 0.05 and `t`, printing counts,
//! shape numbers and the errors. Arguments `key=value`: `lat=cubic|bcc`, `h` (cubic spacing or
//! BCC nearest-neighbour distance), `margin` (interior points kept inside 1 - margin h), `ns`
//! (surface points; 0: from `surf` as the reference generator does), `surf`, `jit` (jitter per
//! coordinate in units of h), `centre=1|0` (lattice centred on the origin or shifted by a
//! seeded offset), `seed`, `t` (default 0.2). The reference (numpy) generator is
//! `lat=cubic h=0.46 surf=0.35 jit=0.15 margin=0.5 centre=1` (coarse); our `Paper` sizes are
//! `lat=bcc centre=0 jit=0.1 margin=0.1` with (h, ns) = (0.53, 180), (0.40, 340), (0.25, 1150)
//! (statistically, not bitwise: the random streams differ).
use otm_sim::mesh::delaunay3;
use otm_sim::solver::{
    Discretisation, advection::Advection, container::Container, exact::DiffusingBall, metrics, *,
};

fn arg<T: std::str::FromStr>(args: &[String], k: &str, d: T) -> T {
    args.iter()
        .find_map(|a| {
            a.strip_prefix(&format!("{k}="))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(d)
}

fn fib(n: usize) -> Vec<[f64; 3]> {
    (0..n)
        .map(|i| {
            let i = i as f64 + 0.5;
            let ph = (1.0 - 2.0 * i / n as f64).acos();
            let th = std::f64::consts::PI * (1.0 + 5f64.sqrt()) * i;
            [th.cos() * ph.sin(), th.sin() * ph.sin(), ph.cos()]
        })
        .collect()
}

fn vol(x: &[[f64; 3]], t: &[usize; 4]) -> f64 {
    let a = x[t[0]];
    let d = |i: usize| [x[t[i]][0] - a[0], x[t[i]][1] - a[1], x[t[i]][2] - a[2]];
    let (b, c, e) = (d(1), d(2), d(3));
    (b[0] * (c[1] * e[2] - c[2] * e[1]) - b[1] * (c[0] * e[2] - c[2] * e[0])
        + b[2] * (c[0] * e[1] - c[1] * e[0]))
        / 6.0
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let h: f64 = arg(&args, "h", 0.46);
    let surf: f64 = arg(&args, "surf", 0.35);
    let ns_given: usize = arg(&args, "ns", 0);
    let jitter: f64 = arg(&args, "jit", 0.15);
    let margin: f64 = arg(&args, "margin", 0.5);
    let seed: u64 = arg(&args, "seed", 0);
    let lat: String = arg(&args, "lat", "cubic".to_string());
    let tend: f64 = arg(&args, "t", 0.2);
    let centre: bool = arg(&args, "centre", 1) == 1;
    let mut rng = fastrand::Rng::with_seed(seed);
    let mut pts: Vec<[f64; 3]> = Vec::new();
    if lat == "cubic" {
        let n = (2.0 / h + 0.5).floor() as i64 + 1;
        let g: Vec<f64> = (0..n).map(|i| -1.0 + i as f64 * h).collect();
        let mean = if centre {
            g.iter().sum::<f64>() / n as f64
        } else {
            0.0
        };
        let off: [f64; 3] = if centre {
            [0.0; 3]
        } else {
            std::array::from_fn(|_| (rng.f64() - 0.5) * h)
        };
        for &x in &g {
            for &y in &g {
                for &z in &g {
                    let p: [f64; 3] = std::array::from_fn(|k| {
                        [x, y, z][k] - mean + off[k] + jitter * h * (2.0 * rng.f64() - 1.0)
                    });
                    if (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() < 1.0 - margin * h {
                        pts.push(p);
                    }
                }
            }
        }
    } else {
        // BCC with nearest distance h
        let a = 2.0 * h / 3f64.sqrt();
        let n = (1.0 / a).ceil() as i64 + 2;
        let off: [f64; 3] = if centre {
            [0.0; 3]
        } else {
            std::array::from_fn(|_| rng.f64() - 0.5)
        };
        for i in -n..=n {
            for j in -n..=n {
                for k in -n..=n {
                    for s in [0.0, 0.5] {
                        let ijk = [i as f64, j as f64, k as f64];
                        let p: [f64; 3] = std::array::from_fn(|m| {
                            a * (ijk[m] + s + off[m]) + jitter * h * (2.0 * rng.f64() - 1.0)
                        });
                        if (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() < 1.0 - margin * h {
                            pts.push(p);
                        }
                    }
                }
            }
        }
    }
    let ns = if ns_given > 0 {
        ns_given
    } else {
        (4.0 * std::f64::consts::PI / (surf * h * h * 3f64.sqrt() / 2.0)).round() as usize
    };
    let n_int = pts.len();
    pts.extend(fib(ns));
    let tets = delaunay3::tetrahedralize(&pts).unwrap();
    let tets: Vec<[usize; 4]> = tets
        .into_iter()
        .filter(|t| vol(&pts, t).abs() > 1e-10 * h * h * h)
        .collect();
    let total: f64 = tets.iter().map(|t| vol(&pts, t).abs()).sum();
    let s = (4.0 / 3.0 * std::f64::consts::PI / total).cbrt();
    let nodes: Vec<Vector<3>> = pts
        .iter()
        .map(|p| Vector::<3>::new(p[0], p[1], p[2]) * s)
        .collect();
    let np: Vec<[f64; 3]> = nodes.iter().map(|x| [x[0], x[1], x[2]]).collect();
    let volumes: Vec<f64> = tets.iter().map(|t| vol(&np, t).abs()).collect();
    let points: Vec<Vector<3>> = tets
        .iter()
        .map(|t| (nodes[t[0]] + nodes[t[1]] + nodes[t[2]] + nodes[t[3]]) / 4.0)
        .collect();
    let vmean = volumes.iter().sum::<f64>() / volumes.len() as f64;
    let vmin = volumes.iter().copied().fold(f64::INFINITY, f64::min);
    let outer = points.iter().filter(|x| x.norm() > 0.8).count() as f64 / points.len() as f64;
    let small = volumes.iter().filter(|&&v| v < 0.1 * vmean).count() as f64 / volumes.len() as f64;
    let disc = Discretisation {
        nodes,
        points,
        volumes,
        boundary: Vec::new(),
    };
    let init = disc.points.clone();
    let (nn, nm) = (disc.nodes.len(), disc.points.len());
    let mut sv = Solver::new(Setup {
        discretisation: disc,
        density: 1.0,
        kappa: 1.0,
        container: Container::Ball {
            center: Vector::<3>::zeros(),
            radius: 7.0,
        },
        advection: Advection::None,
        settings: Settings::default(),
    })
    .unwrap();
    let exact = DiffusingBall::<3>::new(Vector::<3>::zeros(), 1.0, 1.0, 1.0).unwrap();
    let mut mps: u64 = 0;
    let mut out = format!(
        "{lat} h={h} surf={surf} jit={jitter} margin={margin} seed={seed} nodes={nn} (int {n_int} surf {ns}) mps={nm} vmin/vmean={:.3} small={:.3} outer={outer:.2} s={s:.4}",
        vmin / vmean,
        small
    );
    for t in [0.05, tend] {
        while sv.time() < t {
            let r = sv.step_until(t).unwrap();
            mps += r.point_count as u64;
        }
        let e = metrics::ball_errors(&exact, t, &init, sv.points(), sv.masses(), sv.volumes());
        out += &format!(
            " | t={t} rms={:.4} max={:.3} pos={:.4} vol={:.3} steps={} mpsteps={mps}",
            e.density_rms,
            e.density_max,
            e.position_rms,
            e.volume_ratio,
            sv.report().step
        );
    }
    println!("{out}");
}
