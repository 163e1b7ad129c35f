//! Developer probe: the resting column's top layers over time. Every 0.1 s it prints the mean
//! density iterations per step, the kinetic energy, and for the six top layers (ranked by
//! height, 900 particles each) the mean of p / ρ₀g(H − y) in integral form over ten snapshots
//! 10 ms apart, for the particles more than 4 cm from the side walls (the measure of
//! tests/implicit.rs) and for the central 60 % of the section, and the test's region once more
//! with the density solve's pressure alone.
//! Assumes the 0.6 × 0.6 m² column of tests/implicit.rs (d = 2 cm).
//! With `jitter`, every particle starts displaced by up to `jitter` × d along each axis
//! (deterministic pseudo-random), to tell an instability of the lattice from one seeded at walls.
//! `cargo run --release -p unisph-scene --example column_history -- scene.json [end_s] [jitter]`
use unisph::Real;

const LAYERS: usize = 6;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!("usage: column_history SCENE [END_S]");
        std::process::exit(2);
    };
    let t_end: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(3.0);
    let mut b = unisph_scene::load(std::path::Path::new(path)).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(2);
    });
    let w = &mut b.world;
    let jitter: Real = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0.0);
    if jitter > 0.0 {
        let d = w.spacing();
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut unit = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as Real / (1u64 << 53) as Real * 2.0 - 1.0
        };
        for x in &mut w.particles.x {
            *x += unisph::Vec3::new(unit(), unit(), unit()) * (jitter * d);
        }
    }
    let (g, side, per_layer) = (9.81 as Real, 0.6 as Real, 900usize);
    let (area, half) = (side * side, side / 2.0);
    // [region][layer]: (sum of ratios, count); region 0 the test's, 1 the centre, 2 the test's
    // with the density solve's pressure alone (DFSPH: without the divergence solve's share).
    let mut acc = [[(0.0 as Real, 0usize); LAYERS]; 3];
    let (mut t_next, mut snapshots, mut iterations, mut steps) = (0.01, 0, 0u64, 0u64);
    while w.time < t_end - 1e-9 {
        w.step((t_next - w.time) as Real)
            .unwrap_or_else(|e| panic!("{e}"));
        iterations += w.stats.solve("density").map_or(0, |r| r.iterations as u64);
        steps += 1;
        if w.time < t_next - 1e-9 {
            continue;
        }
        t_next += 0.01;
        let p = &w.particles;
        let solo = match w.field("density_pressure") {
            Some(unisph::field::FieldValues::Scalar(v)) => v,
            _ => p.pressure.clone(),
        };
        let mut by_height: Vec<usize> = (0..p.len()).collect();
        by_height.sort_by(|&a, &b| p.x[b].y.total_cmp(&p.x[a].y));
        for (rank, &i) in by_height.iter().take(LAYERS * per_layer).enumerate() {
            let x = p.x[i];
            let expected = g * p.mass[i] * (rank as Real + 0.5) / area;
            let ratio = p.pressure[i] / expected;
            let density_solve = solo[i] / expected;
            let (dx, dz) = ((x.x - half).abs(), (x.z - half).abs());
            let regions = [
                dx < half - 0.04 && dz < half - 0.04,
                dx < 0.3 * side && dz < 0.3 * side,
            ];
            for (k, (a, inside)) in acc
                .iter_mut()
                .zip([regions[0], regions[1], regions[0]])
                .enumerate()
            {
                if inside {
                    a[rank / per_layer].0 += if k == 2 { density_solve } else { ratio };
                    a[rank / per_layer].1 += 1;
                }
            }
        }
        snapshots += 1;
        if snapshots % 10 == 0 {
            let ke: f64 = (0..p.len())
                .map(|i| 0.5 * (p.mass[i] * p.v[i].length_squared()) as f64)
                .sum();
            print!(
                "t {:.2} it/step {:.1} ke {ke:.2e} |",
                w.time,
                iterations as f64 / steps as f64
            );
            for (name, a) in ["", " | centre", " | density solve only"]
                .iter()
                .zip(acc.iter_mut())
            {
                print!("{name}");
                for l in a.iter_mut() {
                    print!(" {:.4}", l.0 / l.1.max(1) as Real);
                    *l = (0.0, 0);
                }
            }
            println!();
            (iterations, steps) = (0, 0);
        }
    }
}
