//! Developer probe: settle a resting column, then print the vertical wall force from the fluid
//! particles' own pressures (not the wall rows' share: floor layers and
//! above, as a share of the weight, over 40 steps) and per layer (ranked by height) the mean height,
//! ρ/ρ₀, p/ρ₀g(H − y) in integral form and the vertical and horizontal gradient normalisations
//! N = −Σ V_j r_ij ∂W (1 in a full neighbourhood), for the particles away from the side walls.
//! Assumes the cubic spline. With `out.csv`, it also writes every particle's position, ρ/ρ₀, the
//! pressure averaged over the sampled steps, mass and velocity (for analyses by position, e.g. by
//! distance from the side walls); `samples` is the number of steps sampled (40).
//! `cargo run --release -p unisph-scene --example column -- scene.json [settle_s] [area] [per_layer] [out.csv] [samples]`
use unisph::Real;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = &args[1];
    let settle: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1.5);
    let area: Real = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0.04);
    let per_layer: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(100);
    let mut b = unisph_scene::load(std::path::Path::new(path)).unwrap_or_else(|e| panic!("{e}"));
    let w = &mut b.world;
    while w.time < settle - 1e-9 {
        w.step((settle - w.time) as Real)
            .unwrap_or_else(|e| panic!("{e}"));
    }
    use unisph::kernel::Kernel;
    let h = w.settings.support_radius;
    let k = unisph::kernel::CubicSpline::new(h);
    let (mut floor_f, mut side_f, mut weight, mut ke) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let samples: usize = args.get(6).and_then(|s| s.parse().ok()).unwrap_or(40);
    let mut pavg = vec![0.0f64; w.particles.len()];
    for _ in 0..samples {
        w.step(1.0).unwrap_or_else(|e| panic!("{e}"));
        let p = &w.particles;
        for (a, pr) in pavg.iter_mut().zip(&p.pressure) {
            *a += *pr as f64 / samples as f64;
        }
        for i in 0..p.len() {
            let mut gb = unisph::Vec3::ZERO;
            for (bx, bv) in w.boundary.x.iter().zip(&w.boundary.volume) {
                let r = p.x[i] - *bx;
                if r.length() < h {
                    gb += k.grad(r) * *bv;
                }
            }
            let f = -(gb * (p.pressure[i] * p.mass[i] / p.rest_density[i])).y as f64;
            if p.x[i].y < 0.03 {
                floor_f += f
            } else {
                side_f += f
            }
            weight += 9.81 * p.mass[i] as f64;
            ke += 0.5 * (p.mass[i] * p.v[i].length_squared()) as f64;
        }
    }
    println!(
        "wall force over {samples} steps: floor layers {:.4} W, above {:.4} W; mean ke {:.3e} J",
        floor_f / weight,
        side_f / weight,
        ke / samples as f64
    );
    let p = &w.particles;
    if let Some(out) = args.get(5) {
        let mut text = String::from("x,y,z,rho,p,m,vx,vy,vz\n");
        for (i, pa) in pavg.iter().enumerate() {
            let x = p.x[i];
            text += &format!(
                "{},{},{},{},{},{},{},{},{}\n",
                x.x,
                x.y,
                x.z,
                p.density[i] / p.rest_density[i],
                pa,
                p.mass[i],
                p.v[i].x,
                p.v[i].y,
                p.v[i].z
            );
        }
        if let Err(e) = std::fs::write(out, text) {
            eprintln!("{out}: {e}");
            std::process::exit(1);
        }
    }
    let n = p.len();
    let layers = n / per_layer;
    let side = area.sqrt();
    let mut by_height: Vec<usize> = (0..n).collect();
    by_height.sort_by(|&a, &b| p.x[b].y.total_cmp(&p.x[a].y));
    let mut acc = vec![(0.0, 0.0, 0.0, 0.0, 0usize, 0.0, 0.0); layers];
    let mut all = vec![(0.0, 0usize); layers];
    for (rank, &i) in by_height.iter().enumerate() {
        let x = p.x[i];
        let c = side / 2.0;
        if rank / per_layer < layers {
            let expected = 9.81 * p.mass[i] * (rank as Real + 0.5) / area;
            all[rank / per_layer].0 += p.pressure[i] / expected;
            all[rank / per_layer].1 += 1;
        }
        if (x.x - c).abs() < 0.3 * side && (x.z - c).abs() < 0.3 * side && rank / per_layer < layers
        {
            let expected = 9.81 * p.mass[i] * (rank as Real + 0.5) / area;
            let a = &mut acc[rank / per_layer];
            a.0 += x.y;
            a.1 += p.density[i] / p.rest_density[i];
            a.2 += p.pressure[i] / expected;
            a.3 += p.pressure[i];
            a.4 += 1;
            let (mut ny, mut nx) = (0.0, 0.0);
            for j in 0..n {
                let r = x - p.x[j];
                if r.length() < h && j != i {
                    let g = k.grad(r) * p.rest_volume[j];
                    ny += -r.y * g.y;
                    nx += -r.x * g.x;
                }
            }
            a.5 += ny;
            a.6 += nx;
        }
    }

    println!("layer  y        rho~      p/p_hyd   p   Ny  Nx  p/p_hyd(whole layer)");
    for (l, a) in acc.iter().enumerate() {
        let c = a.4 as Real;
        println!(
            "{l:3} {:.5} {:.5} {:.4} {:.1} {:.4} {:.4} {:.4}",
            a.0 / c,
            a.1 / c,
            a.2 / c,
            a.3 / c,
            a.5 / c,
            a.6 / c,
            all[l].0 / all[l].1 as Real
        );
    }
}
