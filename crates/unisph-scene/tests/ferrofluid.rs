//! Ferrofluids (Huang et al. 2019, METHODS.md §12) in scenes at CI resolution: a point magnet
//! pulls a droplet with the force of its moment, a uniform field moves nothing as a whole, a
//! zero field changes nothing, results do not depend on the thread count, bad input is refused
//! with its JSON path.

#![allow(clippy::unwrap_used)]

mod common;

use std::path::Path;

use glam::DVec3;
use unisph::ferro::huang2019::dipole_gradient;
use unisph::ferro::kelvin::MU0;
use unisph::field::FieldValues;
use unisph::World;
use unisph_scene::{build, schema};

/// A 6 × 6 × 6 block of ferrofluid (ρ₀ 1200 kg/m³, d = 1 mm) in zero gravity, its corner at the
/// origin, with a magnetic block of parameters `magnetic` (none if None), and `extra`
/// simulation keys.
fn scene_text(magnetic: Option<&str>, extra: &str) -> String {
    let block = match magnetic {
        None => String::new(),
        Some("") => r#", "magnetic": { "method": "huang2019" }"#.to_string(),
        Some(m) => format!(r#", "magnetic": {{ "method": "huang2019", {m} }}"#),
    };
    format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.0005, "end_time": 1, "gravity": [0, 0, 0],
                  "pressure": {{ "method": "dfsph" }} {extra} }},
  "materials": {{ "ferro": {{ "density": 1200,
    "viscosity": {{ "method": "standard", "dynamic_viscosity": 0.01 }}{block} }} }},
  "objects": [{{ "type": "fluid_block", "material": "ferro", "min": [0, 0, 0], "max": [0.006, 0.006, 0.006] }}]
}}"#
    )
}

fn droplet(magnetic: &str) -> World {
    common::scene(&scene_text(Some(magnetic), "")).world
}

/// Where a refused scene's error points, and what it says.
fn refusal(magnetic: &str, extra: &str) -> (String, String) {
    let s = schema::parse(&scene_text(Some(magnetic), extra)).unwrap_or_else(|e| panic!("{e}"));
    match build(&s, Path::new("."), "test") {
        Ok(_) => panic!("accepted: {magnetic} {extra}"),
        Err(e) => (e.path, e.message),
    }
}

fn vectors(w: &World, name: &str) -> Vec<DVec3> {
    match w.field(name) {
        Some(FieldValues::Vector(v)) => v
            .iter()
            .map(|v| DVec3::new(v.x as f64, v.y as f64, v.z as f64))
            .collect(),
        other => panic!("field {name}: {other:?}"),
    }
}

/// Σ m_i v_i (kg·m/s).
fn momentum(w: &World) -> DVec3 {
    let p = &w.particles;
    (0..p.len())
        .map(|i| {
            let v = p.v[i];
            DVec3::new(v.x as f64, v.y as f64, v.z as f64) * p.mass[i] as f64
        })
        .sum()
}

fn centre(w: &World) -> DVec3 {
    let x = &w.particles.x;
    x.iter()
        .map(|v| DVec3::new(v.x as f64, v.y as f64, v.z as f64))
        .sum::<DVec3>()
        / x.len() as f64
}

#[test]
fn a_point_magnet_pulls_a_droplet_with_the_force_of_its_moment() {
    // The droplet starts at rest in zero gravity, a point magnet of 4 A·m² (about 10⁴ A/m at
    // the droplet) 40 d above its centre. The pressure and the Kelvin forces between the
    // particles are pairwise (no net force), so after the first step Σ m_i v_i / Δt is the
    // magnet's pull μ₀ Σ_i (m_i·∇) H_dip(x_i) (within 1 %). That is the pull on the droplet's
    // total moment at its centre within 10 % (the field varies over the droplet), towards the
    // magnet, and the moment points along the field there.
    let (mu, offset) = (DVec3::new(0.0, 4.0, 0.0), DVec3::new(0.0, 0.04, 0.0));
    let c0 = DVec3::splat(0.003);
    let at = c0 + offset;
    let mut w = droplet(&format!(
        r#""susceptibility": 1, "magnet_moment": {:?}, "magnet_position": {:?}"#,
        mu.to_array(),
        at.to_array()
    ));
    let c = centre(&w);
    assert!((c - c0).length() < 1e-7, "centre {c}");
    let dt = w.step(1e-4).unwrap_or_else(|e| panic!("{e}")) as f64;
    let pull = momentum(&w) / dt;
    let volume = w.particles.rest_volume[0] as f64;
    let moments: Vec<DVec3> = vectors(&w, "magnetisation")
        .iter()
        .map(|m| *m * volume)
        .collect();
    let x: Vec<DVec3> = w
        .particles
        .x
        .iter()
        .zip(&w.particles.v)
        .map(|(x, v)| {
            // Back to where the forces were evaluated.
            let (x, v) = (
                DVec3::new(x.x as f64, x.y as f64, x.z as f64),
                DVec3::new(v.x as f64, v.y as f64, v.z as f64),
            );
            x - v * dt
        })
        .collect();
    let summed: DVec3 = x
        .iter()
        .zip(&moments)
        .map(|(&xi, &mi)| dipole_gradient(xi - at, mu, mi) * MU0)
        .sum();
    let total: DVec3 = moments.iter().copied().sum();
    let lumped = dipole_gradient(c - at, mu, total) * MU0;
    println!(
        "pull {pull} N, summed {summed} N, lumped {lumped} N; total moment {total} A·m², {} iterations",
        w.stats.solve("magnetisation").unwrap().iterations
    );
    assert!(pull.y > 0.0, "the droplet is pushed away: {pull}");
    assert!(
        total.y > 0.0 && total.x.abs() + total.z.abs() < 1e-3 * total.y,
        "{total}"
    );
    let rel = |a: DVec3, b: DVec3| (a - b).length() / b.length();
    assert!(rel(pull, summed) < 0.01, "pull {pull} against {summed}");
    assert!(rel(pull, lumped) < 0.10, "pull {pull} against {lumped}");
}

#[test]
fn a_uniform_field_magnetises_the_droplet_but_moves_it_nowhere() {
    // 10⁴ A/m along z on the resting droplet: every particle is magnetised along the field (a
    // cube's mean magnetisation is near the sphere's 3χ/(3+χ) H₀ = 7500 A/m at χ = 1, its
    // demagnetising factor being ⅓ on average), the forces between the particles are pairwise,
    // so the momentum after a step is below 10⁻⁵ of Σ m_i |v_i| (5·10⁻⁹ here).
    let mut w = droplet(r#""susceptibility": 1, "applied_field": [0, 0, 10000]"#);
    w.step(1e-4).unwrap_or_else(|e| panic!("{e}"));
    let m = vectors(&w, "magnetisation");
    let mean = m.iter().copied().sum::<DVec3>() / m.len() as f64;
    println!("mean magnetisation {mean} A/m");
    assert!((mean.z / 7500.0 - 1.0).abs() < 0.1, "{mean}");
    assert!(m.iter().all(|m| m.z > 0.0), "a particle against the field");
    let p = &w.particles;
    let speed: f64 = (0..p.len())
        .map(|i| p.v[i].length() as f64 * p.mass[i] as f64)
        .sum();
    assert!(speed > 0.0, "nothing moved");
    let net = momentum(&w).length();
    println!("net momentum {net:.3e} of {speed:.3e}");
    assert!(net < 1e-5 * speed, "net momentum {net:.3e} of {speed:.3e}");
}

/// A layer 4 d deep of ferrofluid (χ = 1, d = 1 mm) on a floor, periodic along x and z with
/// period 16 d, in a vertical field of 10⁴ A/m, summed over `images` copies on each side: the
/// mean vertical magnetisation after one step.
fn periodic_layer(images: u32) -> f64 {
    let l = 0.016;
    let w = common::scene(&format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.0005, "end_time": 1,
                  "pressure": {{ "method": "dfsph" }},
                  "periodic": {{ "x": [0, {l}], "z": [0, {l}] }} }},
  "materials": {{ "ferro": {{ "density": 1200,
    "magnetic": {{ "method": "huang2019", "susceptibility": 1, "applied_field": [0, 10000, 0],
                   "periodic_images": {images} }} }} }},
  "objects": [{{ "type": "fluid_block", "material": "ferro", "min": [0, 0, 0], "max": [{l}, 0.004, {l}] }},
              {{ "type": "wall_block", "min": [0, -0.003, 0], "max": [{l}, 0, {l}] }}]
}}"#
    ));
    let mut w = w.world;
    w.step(1e-4).unwrap_or_else(|e| panic!("{e}"));
    let m = vectors(&w, "magnetisation");
    m.iter().map(|m| m.y).sum::<f64>() / m.len() as f64
}

#[test]
fn a_periodic_layer_is_magnetised_as_an_infinite_one() {
    // In an infinite flat layer across a normal field B is continuous: H = H₀/(1 + χ) inside,
    // M = χ H₀/(1 + χ) = 5000 A/m. The copies stand for the layer's far parts; the part beyond
    // them, a sheet of dipoles from distance R ≈ (k + ½) L on, would lower H by about
    // M t/(2R), so the magnetisation converges from above as the copies grow.
    // With that missing field M = χ H₀/(1 + χ (1 − t/(2R))): the measured means are within 1 %
    // of it, and within 5 % of the infinite layer's with 3 copies.
    let (one, three) = (periodic_layer(1), periodic_layer(3));
    let predicted = |k: f64| 1e4 / (2.0 - 0.004 / (2.0 * (k + 0.5) * 0.016));
    println!(
        "mean M_y: {one:.0} A/m with 1 copy ({:.0} predicted), {three:.0} with 3 on each side ({:.0}); 5000 for the infinite layer",
        predicted(1.0),
        predicted(3.0)
    );
    assert!((one / predicted(1.0) - 1.0).abs() < 0.01, "{one}");
    assert!((three / predicted(3.0) - 1.0).abs() < 0.01, "{three}");
    assert!((three / 5000.0 - 1.0).abs() < 0.05, "{three}");
}

#[test]
fn a_zero_field_leaves_the_scene_as_it_is_without_the_block() {
    let mut a = droplet(r#""susceptibility": 2, "applied_field": [0, 0, 0]"#);
    let mut b = common::scene(&scene_text(None, "")).world;
    for _ in 0..5 {
        a.step(1e-3).unwrap_or_else(|e| panic!("{e}"));
        b.step(1e-3).unwrap_or_else(|e| panic!("{e}"));
    }
    assert!(a.particles.x == b.particles.x && a.particles.v == b.particles.v);
}

#[test]
fn magnetic_runs_do_not_depend_on_the_thread_count() {
    // Five steps with a point magnet and a uniform field, by the octree and by the direct sums.
    for opening in [0.6, 0.0] {
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    let mut w = droplet(&format!(
                        r#""susceptibility": 1.5, "applied_field": [2000, 0, 5000], "magnet_moment": [0, 2, 0], "magnet_position": [0.003, 0.03, 0.003], "opening": {opening}"#
                    ));
                    for _ in 0..5 {
                        w.step(1e-4).unwrap_or_else(|e| panic!("{e}"));
                    }
                    (w.particles.x.clone(), vectors(&w, "magnetisation"))
                })
        };
        assert!(run(1) == run(2), "θ = {opening}: 1 and 2 threads differ");
    }
}

#[test]
fn bad_magnetic_input_is_refused_with_its_path() {
    let at = |key: &str| format!("materials.ferro.magnetic.{key}");
    for chi in ["0", "-1"] {
        let (path, message) = refusal(&format!(r#""susceptibility": {chi}"#), "");
        assert_eq!(path, at("susceptibility"), "{message}");
        assert!(message.contains("> 0"), "{message}");
    }
    let (path, message) = refusal("", "");
    assert_eq!(path, "materials.ferro.magnetic", "{message}");
    assert!(message.contains("susceptibility"), "{message}");
    // A magnet inside the droplet, and one a spacing from its face.
    for y in ["0.003", "0.0065"] {
        let (path, message) = refusal(
            &format!(
                r#""susceptibility": 1, "magnet_moment": [0, 1, 0], "magnet_position": [0.003, {y}, 0.003]"#
            ),
            "",
        );
        assert_eq!(path, at("magnet_position"), "{message}");
        assert!(message.contains("outside the magnetic fluid"), "{message}");
    }
    // A moment so large that the field at the particles overflows.
    let (path, message) = refusal(
        r#""susceptibility": 1, "magnet_moment": [0, 1e308, 0], "magnet_position": [0.003, 0.05, 0.003]"#,
        "",
    );
    assert_eq!(path, at("magnet_moment"), "{message}");
    assert!(message.contains("finite"), "{message}");
    // Vectors of the wrong length or type.
    let (path, message) = refusal(r#""susceptibility": 1, "applied_field": [0, 1000]"#, "");
    assert_eq!(path, at("applied_field"), "{message}");
    assert!(message.contains("[x, y, z]"), "{message}");
    let (path, message) = refusal(r#""susceptibility": 1, "applied_field": 1000"#, "");
    assert_eq!(path, at("applied_field"), "{message}");
    assert!(message.contains("[x, y, z]"), "{message}");
    // A point magnet has no periodic images.
    let (path, message) = refusal(
        r#""susceptibility": 1, "magnet_moment": [0, 1, 0], "magnet_position": [0.003, 0.05, 0.003]"#,
        r#", "periodic": { "x": [0, 0.006] }"#,
    );
    assert_eq!(path, at("magnet_moment"), "{message}");
    assert!(message.contains("periodic"), "{message}");
}
