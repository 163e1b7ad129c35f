//! Rigid bodies (Gissler et al. 2019, METHODS.md §11) at CI resolution.

#![allow(clippy::unwrap_used)]

mod common;

use unisph::rigid::RigidBodies;
use unisph::{Real, World};

fn run_until(w: &mut World, t: f64) {
    while w.time < t - 1e-9 {
        w.step((t - w.time) as Real)
            .unwrap_or_else(|e| panic!("{e}"));
    }
}

fn bodies(w: &World) -> &RigidBodies {
    w.stage::<RigidBodies>().expect("rigid bodies")
}

/// Free-surface height (m) away from the body: the mean height of the top layer of particles
/// outside the box [lo, hi] in x and z, plus half a spacing.
fn level(w: &World, lo: f64, hi: f64, d: f64) -> f64 {
    let p = &w.particles;
    let outside: Vec<f64> = (0..p.len())
        .filter(|&i| {
            let (x, z) = (p.x[i].x as f64, p.x[i].z as f64);
            !(x > lo && x < hi && z > lo && z < hi)
        })
        .map(|i| p.x[i].y as f64)
        .collect();
    let top = outside.iter().copied().fold(f64::MIN, f64::max);
    let layer: Vec<f64> = outside.into_iter().filter(|&y| y > top - 0.5 * d).collect();
    layer.iter().sum::<f64>() / layer.len() as f64 + 0.5 * d
}

#[test]
fn explore_floating_box() {
    let ratio: f64 = std::env::var("RATIO")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.5);
    let d = 0.02;
    let mut b = common::scene(&format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.01, "end_time": 3, "pressure": {{ "method": "dfsph" }} }},
  "materials": {{ "water": {{ "density": 1000, "viscosity": {{ "method": "standard", "dynamic_viscosity": 1 }} }} }},
  "objects": [
    {{ "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.4, 0.2, 0.4] }},
    {{ "type": "rigid_box", "min": [0.12, 0.22, 0.12], "max": [0.28, 0.38, 0.28], "density": {} }},
    {{ "type": "box_container", "min": [0, 0, 0], "max": [0.4, 0.5, 0.4] }}
  ]
}}"#,
        1000.0 * ratio
    ));
    let w = &mut b.world;
    let mut t = 0.0;
    while t < 3.0 {
        t += if ratio > 2.0 { 0.02 } else { 0.1 };
        run_until(w, t);
        let body = &bodies(w).bodies[0];
        let bottom = body.position.y as f64 - 0.08;
        let lvl = level(w, 0.1, 0.3, d);
        let c = body.position;
        let inside = w
            .particles
            .x
            .iter()
            .filter(|x| {
                let q = (**x - c).abs();
                q.x < 0.08 && q.y < 0.08 && q.z < 0.08
            })
            .count();
        println!(
            "inside {inside} dt {:.5} limit {}",
            w.last_dt, w.last_limit_reason
        );
        for x in w
            .particles
            .x
            .iter()
            .filter(|x| {
                let q = (**x - c).abs();
                q.x < 0.08 && q.y < 0.08 && q.z < 0.08
            })
            .take(5)
        {
            println!("   rel {:?}", *x - c);
        }
        println!(
            "t {t:.1} steps {} bottom {bottom:.4} level {lvl:.4} depth {:.4} (expect {:.4}) vy {:.3} iters {:?} rigid {:?} contacts {}",
            w.steps,
            lvl - bottom,
            ratio * 0.16,
            body.velocity.y,
            w.stats.solve("density").map(|r| r.iterations),
            w.stats.solve("rigid"),
            w.stats.counted("rigid_contacts"),
        );
    }
}

#[test]
fn explore_heavy_steps() {
    let d = 0.02;
    let _ = d;
    let mut b = common::scene(
        r#"{
  "simulation": { "particle_radius": 0.01, "end_time": 3, "pressure": { "method": "dfsph" } },
  "materials": { "water": { "density": 1000, "viscosity": { "method": "standard", "dynamic_viscosity": 1 } } },
  "objects": [
    { "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.4, 0.2, 0.4] },
    { "type": "rigid_box", "min": [0.12, 0.22, 0.12], "max": [0.28, 0.38, 0.28], "density": 10000 },
    { "type": "box_container", "min": [0, 0, 0], "max": [0.4, 0.5, 0.4] }
  ]
}"#,
    );
    let w = &mut b.world;
    run_until(w, 0.18);
    for _ in 0..60 {
        let r = w.step(0.01);
        let body = &bodies(w).bodies[0];
        let vmax = w.particles.v.iter().map(|v| v.length()).fold(0.0, f32::max);
        println!(
            "t {:.4} dt {:.5} y {:.4} vy {:.3} vmax {vmax:.2} dens {:?} div {:?} rigid {:?} c {}",
            w.time,
            w.last_dt,
            body.position.y,
            body.velocity.y,
            w.stats.solve("density").map(|r| (r.iterations, r.error)),
            w.stats.solve("divergence").map(|r| (r.iterations, r.error)),
            w.stats.solve("rigid").map(|r| r.error),
            w.stats.counted("rigid_contacts"),
        );
        if r.is_err() {
            println!("{:?}", r);
            break;
        }
    }
}
