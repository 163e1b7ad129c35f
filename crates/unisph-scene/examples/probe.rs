//! Developer probe: step a scene and print, per step, the fastest particle and the solver stats.
//! `cargo run --release -p unisph-scene --example probe -- scene.json [steps]`

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!("usage: probe SCENE [STEPS]");
        std::process::exit(2);
    };
    let steps: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(200);
    let mut b = match unisph_scene::load(std::path::Path::new(path)) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    let w = &mut b.world;
    for _ in 0..steps {
        if let Err(e) = w.step(1.0) {
            eprintln!("{e}");
            break;
        }
        let p = &w.particles;
        let (i, v) =
            p.v.iter()
                .enumerate()
                .map(|(i, v)| (i, v.length()))
                .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
        let s = &w.stats;
        let ke: f64 = (0..p.len())
            .map(|i| 0.5 * (p.mass[i] * p.v[i].length_squared()) as f64)
            .sum();
        let ymean: f64 = p.x.iter().map(|x| x.y as f64).sum::<f64>() / p.len() as f64;
        println!(
            "{:4} t {:.4} dt {:.2e} | ke {ke:.2e} ymean {ymean:.5} | vmax {v:.3} at {:.3?} rho {:.1} p {:.1} | rho it {:?} err {:.2e} | div it {:?}",
            w.steps,
            w.time,
            w.last_dt,
            p.x[i],
            p.density[i],
            p.pressure[i],
            s.solve("density").map(|r| r.iterations),
            s.solve("density").map_or(0.0, |r| r.error),
            s.solve("divergence").map(|r| r.iterations),
        );
    }
}
