use otm_sim::config::scene::Scene;
use otm_sim::solver::AnySolver;
fn main() {
    let t = std::time::Instant::now();
    let scene = Scene::load(std::env::args().nth(1).unwrap()).unwrap();
    let AnySolver::D3(mut s) = scene.build().unwrap() else { panic!() };
    println!("build {:.3}s, {} MPs {} nodes", t.elapsed().as_secs_f64(), s.points().len(), s.nodes().len());
    let t = std::time::Instant::now();
    let mut acc = otm_sim::solver::StageTimes::default();
    for _ in 0..20 { let r = s.step().unwrap(); let st = r.stage_seconds; acc.neighbors += st.neighbors; acc.shape_functions += st.shape_functions; acc.fluxes += st.fluxes; acc.update += st.update; acc.advection += st.advection; }
    let w = t.elapsed().as_secs_f64();
    println!("20 steps {:.3}s = {:.0} MP-steps/s; stages {:?}; K {:.1}", w, 20.0*s.points().len() as f64 / w, acc, s.report().neighbors_mean);
}
