use otm_sim::config::scene::Scene;
use otm_sim::solver::AnySolver;
fn main() {
    let scene = Scene::load("config/scenes/expanding_sphere_fine.yaml").unwrap();
    let AnySolver::D3(mut s) = scene.build().unwrap() else { panic!() };
    let n0 = s.nodes().to_vec();
    s.advance(0.15).unwrap();
    let nodes = s.nodes();
    let (m, _) = s.nodal_mass_and_flux();
    let mean = s.report().total_mass / nodes.len() as f64;
    let mut best = (f64::INFINITY, 0, 0);
    for a in 0..nodes.len() { for b in a+1..nodes.len() {
        let d = (nodes[a]-nodes[b]).norm();
        if d < best.0 && m[a] > 1e-3*mean && m[b] > 1e-3*mean { best = (d, a, b); }
    }}
    let (d, a, b) = best;
    println!("closest carrying pair d={d:.4} a={a} b={b} r=({:.3},{:.3}) r0=({:.3},{:.3}) d0={:.4} M/mean=({:.3},{:.3})",
      nodes[a].norm(), nodes[b].norm(), n0[a].norm(), n0[b].norm(), (n0[a]-n0[b]).norm(), m[a]/mean, m[b]/mean);
    let mut sorted: Vec<(f64,usize)> = (0..nodes.len()).map(|a| (m[a]/mean, a)).collect();
    sorted.sort_by(|x,y| x.0.total_cmp(&y.0));
    println!("smallest M/mean: {:?}", &sorted[..5]);
}
