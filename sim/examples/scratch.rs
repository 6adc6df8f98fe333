use acr_sim::*;
fn cpu_ns() -> u64 { std::fs::read_to_string("/proc/thread-self/schedstat").unwrap().split_whitespace().next().unwrap().parse().unwrap() }
fn main() {
    for name in Scene::NAMES {
        let t = std::time::Instant::now();
        let scene = Scene::builtin(name, 1).unwrap();
        let gen = t.elapsed();
        let k = default_intrinsics(640, 480);
        let mut r = Renderer::new();
        let pose = scene.default_world_from_camera();
        let c0 = cpu_ns();
        let t = std::time::Instant::now();
        let mut f = r.render(&scene, &k, &pose, 2).unwrap();
        for _ in 0..9 { f = r.render(&scene, &k, &pose, 2).unwrap(); }
        let rt = t.elapsed() / 10; eprintln!("samples {}", acr_sim::render::COUNT.swap(0, std::sync::atomic::Ordering::Relaxed) / 10); let cpu = (cpu_ns() - c0) as f64 / 1e7;
        let holes = f.depth.iter().filter(|&&d| d == 0.0).count();
        let mut d: Vec<f32> = f.depth.iter().copied().filter(|&d| d > 0.0).collect();
        d.sort_by(f32::total_cmp);
        println!("{name}: gen {gen:?} tris {} render {rt:?} cpu {cpu:.1} ms holes {holes} depth min {} p1 {} p99 {} max {}", scene.triangle_count(), d[0], d[d.len()/100], d[d.len()*99/100], d[d.len()-1]);
        write_png_rgb(format!("/tmp/sim_{name}.png"), &f.rgb).unwrap();
    }
}
