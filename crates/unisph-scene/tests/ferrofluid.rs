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

/// The Rosensweig layer: METHODS.md §12's set (ρ 1200 kg/m³, σ 0.03 N/m, χ = 1: λ_c =
/// 2π √(σ/(ρ g)) = 10.0 mm, M_c² = (2/μ₀)(1 + 1/μ_r) √(ρ g σ), H₀,c = M_c (1 + 1/χ) =
/// 13.4 kA/m), a layer 5 mm deep on a floor, periodic over L = 4 λ_c along x and z (an
/// infinite layer: a finite dish's edges draw the field and spike first), d = 1.25 mm (8
/// particles per λ_c), ν = 10⁻⁵ m²/s, the field `factor` × H₀,c ramped up over 20 ms. Akinci's
/// coefficient is 0.005 N/m: its droplets oscillate as a surface tension about 6 times larger
/// (the note of issue 24), 0.03 N/m. Every 20 ms to `end`, of the height field (each lattice
/// column's top particle): the RMS of its Fourier modes of wavelength ≥ λ_c/2 (|k| ≤ 8 in 2π/L:
/// the pattern, not the particles' jitter) and the |k| of its largest mode.
fn rosensweig(factor: f64, end: f64) -> Vec<(f64, usize)> {
    let (d, l, depth): (f64, f64, f64) = (0.00125, 0.04, 0.005);
    let (rho, g, sigma, chi): (f64, f64, f64, f64) = (1200.0, 9.81, 0.03, 1.0);
    let mu_r = 1.0 + chi;
    let mc = (2.0 / MU0 * (1.0 + 1.0 / mu_r) * (rho * g * sigma).sqrt()).sqrt();
    let hc = mc * (1.0 + 1.0 / chi);
    assert!((hc / 13396.0 - 1.0).abs() < 1e-3, "H₀,c {hc}");
    let mut w = common::scene(&format!(
        r#"{{
  "simulation": {{ "particle_radius": {r}, "end_time": 1, "pressure": {{ "method": "dfsph" }},
                  "periodic": {{ "x": [0, {l}], "z": [0, {l}] }} }},
  "materials": {{ "ferro": {{ "density": {rho},
    "viscosity": {{ "method": "standard", "dynamic_viscosity": 0.012 }},
    "surface_tension": {{ "method": "akinci2013", "surface_tension": 0.005 }},
    "magnetic": {{ "method": "huang2019", "susceptibility": {chi}, "applied_field": [0, {h}, 0],
                   "ramp_time": 0.02, "periodic_images": 1 }} }} }},
  "objects": [{{ "type": "fluid_block", "material": "ferro", "min": [0, 0, 0], "max": [{l}, {depth}, {l}] }},
              {{ "type": "wall_block", "min": [0, {floor}, 0], "max": [{l}, 0, {l}] }}]
}}"#,
        r = d / 2.0,
        h = factor * hc,
        floor = -3.0 * d
    ))
    .world;
    let n = (l / d).round() as usize;
    let pattern = |w: &World| {
        // A column the fluid has left shows the floor.
        let mut h = vec![0.0f64; n * n];
        for x in &w.particles.x {
            let (i, k) = ((x.x as f64 / d) as usize, (x.z as f64 / d) as usize);
            let c = &mut h[i.min(n - 1) * n + k.min(n - 1)];
            *c = c.max(x.y as f64);
        }
        // |ĥ(k)|² over the integer wavevectors, summed per |k| rounded (Parseval: the RMS of
        // the modes in a band is √(Σ|ĥ|²)/n²).
        let mut power = vec![0.0; n];
        let wrap = |q: usize| {
            if q <= n / 2 {
                q as f64
            } else {
                q as f64 - n as f64
            }
        };
        for a in 0..n {
            for b in 0..n {
                let (ka, kb) = (wrap(a), wrap(b));
                let k = (ka * ka + kb * kb).sqrt().round() as usize;
                if k == 0 || k >= n / 2 {
                    continue;
                }
                let (mut re, mut im) = (0.0, 0.0);
                for i in 0..n {
                    for j in 0..n {
                        let phase =
                            2.0 * std::f64::consts::PI * (ka * i as f64 + kb * j as f64) / n as f64;
                        re += h[i * n + j] * phase.cos();
                        im -= h[i * n + j] * phase.sin();
                    }
                }
                power[k] += re * re + im * im;
            }
        }
        let band = power[..=6].iter().sum::<f64>().sqrt() / (n * n) as f64;
        let peak = (1..n / 2)
            .max_by(|&a, &b| power[a].total_cmp(&power[b]))
            .unwrap_or(0);
        (band, peak)
    };
    let mut out = Vec::new();
    while w.time < end - 1e-9 {
        let next = w.time + 0.02;
        while w.time < next - 1e-9 {
            w.step((next - w.time) as unisph::Real)
                .unwrap_or_else(|e| panic!("{e}"));
        }
        out.push(pattern(&w));
    }
    out
}

#[test]
fn the_rosensweig_instability_sets_in_between_0_9_and_1_2_of_the_critical_field() {
    // After the ramp both layers ripple at the scale of the particles (the pattern below holds
    // |k| ≤ 6, λ ≥ 6.7 mm: a tenth of a spacing of it comes from that jitter). Below onset
    // (0.9 H₀,c) the pattern stays below a fifth of a spacing RMS and decays from 0.12 s on. At
    // 1.2 H₀,c it grows past 0.4 spacings, more than doubling from 0.12 s to 0.2 s, and at
    // 0.4 s the wavelength L/k of the spectrum's peak is within 15 % of λ_c (L = 4 λ_c: k = 4;
    // the neighbours k = 3 and 5 are 33 % and 20 % off). The fastest-growing mode of the linear
    // theory at 1.2 H₀,c is 1.73 k_c (k ≈ 7): the pattern starts near it (k = 6 to 0.24 s)
    // and coarsens to k_c (k = 4 from 0.30 s on).
    let d = 0.00125;
    let (flat, spiky) = (rosensweig(0.9, 0.2), rosensweig(1.2, 0.4));
    let show = |v: &[(f64, usize)]| {
        v.iter()
            .map(|&(h, k)| format!("{:.3} d (k {k})", h / d))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!("pattern RMS every 20 ms: 0.9 H₀,c: {}", show(&flat));
    println!("1.2 H₀,c: {}", show(&spiky));
    let at = |v: &[(f64, usize)], t: f64| v[(t / 0.02).round() as usize - 1];
    assert!(flat.iter().all(|&(h, _)| h < 0.2 * d), "0.9 H₀,c: {flat:?}");
    assert!(at(&flat, 0.2).0 < at(&flat, 0.12).0, "0.9 H₀,c: {flat:?}");
    let h = at(&spiky, 0.2).0;
    assert!(
        h > 0.4 * d && h > 2.0 * at(&spiky, 0.12).0,
        "1.2 H₀,c: {spiky:?}"
    );
    let k = at(&spiky, 0.4).1;
    let wavelength = 0.04 / k as f64;
    assert!(
        (wavelength / 0.01 - 1.0).abs() < 0.15,
        "λ = {wavelength} m (k = {k})"
    );
}

/// The uniform magnetisation M of a Langevin sphere (M_s `ms`, initial susceptibility `chi`) in
/// a uniform field `h0`: M = M_s L(3χ H/M_s) with the inside field H = H₀ − M/3, by bisection.
fn langevin_sphere(h0: f64, chi: f64, ms: f64) -> f64 {
    let langevin = |xi: f64| 1.0 / xi.tanh() - 1.0 / xi;
    let (mut lo, mut hi) = (0.0, ms);
    for _ in 0..100 {
        let m = 0.5 * (lo + hi);
        let h = h0 - m / 3.0;
        if ms * langevin(3.0 * chi * h / ms) > m {
            lo = m;
        } else {
            hi = m;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn a_saturating_sphere_levels_off_at_the_langevin_magnetisation() {
    // A ball of radius 8 d (2176 particles) in zero gravity in 3·10⁴ A/m, χ = 1, M_s = 10⁴ A/m:
    // the linear material would reach 3χ/(3 + χ) H₀ = 22.5 kA/m; Langevin's, with the inside
    // field H₀ − M/3, 8.77 kA/m. The secant susceptibility follows the last step's field (at
    // the first, the applied one), so after six steps of 10⁻⁴ s (the particles move less than
    // 10⁻³ d) the mean magnetisation is within 5 % of that, and no particle is above M_s.
    let w = common::scene(
        r#"{
  "simulation": { "particle_radius": 0.0005, "end_time": 1, "gravity": [0, 0, 0],
                  "pressure": { "method": "dfsph" } },
  "materials": { "ferro": { "density": 1200,
    "magnetic": { "method": "huang2019", "susceptibility": 1, "saturation": 10000,
                  "applied_field": [0, 30000, 0] } } },
  "objects": [{ "type": "fluid_sphere", "material": "ferro", "center": [0, 0, 0], "radius": 0.008 }]
}"#,
    );
    let mut w = w.world;
    let exact = langevin_sphere(30000.0, 1.0, 10000.0);
    let mut means = vec![];
    for _ in 0..6 {
        w.step(1e-4).unwrap_or_else(|e| panic!("{e}"));
        let m = vectors(&w, "magnetisation");
        means.push(m.iter().map(|m| m.y).sum::<f64>() / m.len() as f64);
        assert!(m.iter().all(|m| m.length() < 10000.0), "above saturation");
    }
    println!(
        "{} particles: mean M by step {means:.0?} A/m, Langevin sphere {exact:.0}",
        w.particles.len()
    );
    assert!((exact - 8770.0).abs() < 20.0, "{exact}");
    let last = means[means.len() - 1];
    assert!((last / exact - 1.0).abs() < 0.05, "{last} against {exact}");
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
    // Five steps with a point magnet and a uniform field on a saturating fluid, by the octree
    // and by the direct sums.
    for opening in [0.6, 0.0] {
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    let mut w = droplet(&format!(
                        r#""susceptibility": 1.5, "saturation": 4000, "applied_field": [2000, 0, 5000], "magnet_moment": [0, 2, 0], "magnet_position": [0.003, 0.03, 0.003], "opening": {opening}"#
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
