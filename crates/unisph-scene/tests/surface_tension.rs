//! Akinci 2013 surface tension (METHODS.md §13) at CI resolution: a block rounds into a sphere,
//! two droplets merge, a fluid filling a box stays at rest, bad coefficients are refused.

#![allow(clippy::unwrap_used)]

mod common;

use unisph::{Real, Vec3, World};

fn run_until(w: &mut World, t: f64) {
    while w.time < t - 1e-9 {
        w.step((t - w.time) as Real)
            .unwrap_or_else(|e| panic!("{e}"));
    }
}

/// Fluid blocks `blocks` (each `[min, max]`) of density 1000 kg/m³ (d = 1 cm) in zero gravity
/// under DFSPH, with surface tension `sigma` (N/m, none if 0) and viscosity `mu` (Pa·s), in a
/// closed box `container` if given.
fn droplets(
    blocks: &[([f64; 3], [f64; 3])],
    sigma: f64,
    mu: f64,
    container: Option<[f64; 3]>,
) -> World {
    let tension = if sigma > 0.0 {
        format!(r#", "surface_tension": {{ "method": "akinci2013", "surface_tension": {sigma} }}"#)
    } else {
        String::new()
    };
    let mut objects: Vec<String> = blocks
        .iter()
        .map(|(lo, hi)| {
            format!(
                r#"{{ "type": "fluid_block", "material": "water", "min": {lo:?}, "max": {hi:?} }}"#
            )
        })
        .collect();
    if let Some(hi) = container {
        objects.push(format!(
            r#"{{ "type": "box_container", "min": [0, 0, 0], "max": {hi:?} }}"#
        ));
    }
    common::scene(&format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.005, "end_time": 1, "gravity": [0, 0, 0],
                  "pressure": {{ "method": "dfsph" }} }},
  "materials": {{ "water": {{ "density": 1000,
    "viscosity": {{ "method": "standard", "dynamic_viscosity": {mu} }}{tension} }} }},
  "objects": [{}]
}}"#,
        objects.join(", ")
    ))
    .world
}

/// Principal radii of gyration (m), smallest first: the square roots of the eigenvalues of the
/// particles' position covariance.
fn radii_of_gyration(x: &[Vec3]) -> [f64; 3] {
    let n = x.len() as f64;
    let c = x.iter().fold([0.0f64; 3], |a, p| {
        [a[0] + p.x as f64, a[1] + p.y as f64, a[2] + p.z as f64]
    });
    let c = c.map(|s| s / n);
    let mut m = [[0.0f64; 3]; 3];
    for p in x {
        let d = [p.x as f64 - c[0], p.y as f64 - c[1], p.z as f64 - c[2]];
        for r in 0..3 {
            for s in 0..3 {
                m[r][s] += d[r] * d[s] / n;
            }
        }
    }
    // Eigenvalues of the symmetric 3×3 matrix in closed form (trigonometric solution).
    let q = (m[0][0] + m[1][1] + m[2][2]) / 3.0;
    let p1 = m[0][1].powi(2) + m[0][2].powi(2) + m[1][2].powi(2);
    let p2 = (m[0][0] - q).powi(2) + (m[1][1] - q).powi(2) + (m[2][2] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p < 1e-30 {
        return [q.sqrt(); 3];
    }
    let b: Vec<Vec<f64>> = (0..3)
        .map(|r| {
            (0..3)
                .map(|s| (m[r][s] - if r == s { q } else { 0.0 }) / p)
                .collect()
        })
        .collect();
    let det = b[0][0] * (b[1][1] * b[2][2] - b[1][2] * b[2][1])
        - b[0][1] * (b[1][0] * b[2][2] - b[1][2] * b[2][0])
        + b[0][2] * (b[1][0] * b[2][1] - b[1][1] * b[2][0]);
    let phi = (det / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    let big = q + 2.0 * p * phi.cos();
    let small = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    let mid = 3.0 * q - big - small;
    [small.sqrt(), mid.sqrt(), big.sqrt()]
}

/// Largest over smallest principal radius of gyration.
fn elongation(w: &World) -> f64 {
    let r = radii_of_gyration(&w.particles.x);
    r[2] / r[0]
}

#[test]
fn radii_of_gyration_of_a_box_and_a_rotated_box() {
    // A 4 × 2 × 2 lattice: radii in the ratio of the sides, whatever the orientation.
    let mut x = Vec::new();
    let rot = unisph::Quat::from_axis_angle(Vec3::new(1.0, 2.0, 3.0).normalize(), 0.7);
    for i in 0..40 {
        for j in 0..20 {
            for k in 0..20 {
                x.push(rot * Vec3::new(i as Real, j as Real, k as Real));
            }
        }
    }
    let r = radii_of_gyration(&x);
    // Radius of gyration of n evenly spaced points: √((n² − 1)/12).
    let expect = |n: f64| ((n * n - 1.0) / 12.0).sqrt();
    assert!((r[2] / expect(40.0) - 1.0).abs() < 1e-3, "{r:?}");
    assert!((r[0] / expect(20.0) - 1.0).abs() < 1e-3, "{r:?}");
}

/// Elongation every 0.05 s from `from` to `to` (s): the mean and the largest.
fn settled_elongation(w: &mut World, from: f64, to: f64) -> (f64, f64) {
    run_until(w, from);
    let mut samples = vec![elongation(w)];
    while w.time < to - 1e-9 {
        run_until(w, (w.time + 0.05).min(to));
        samples.push(elongation(w));
    }
    let mean = samples.iter().sum::<f64>() / samples.len() as f64;
    (mean, samples.iter().copied().fold(0.0, f64::max))
}

/// Surface tension σ = 5 N/m, viscosity 2 Pa·s: for a droplet of R ≈ 5 cm the capillary time
/// √(ρ R³/σ) is 0.06 s and the l = 2 mode's viscous decay time R²/(5ν) 0.25 s. The droplets'
/// shapes are measured from 0.5 s, when the oscillation has decayed; Akinci's particle-level
/// cohesion keeps the particles moving (about 0.25 m/s here), so the shape is averaged over 0.5 s.
const SIGMA: f64 = 5.0;
const MU: f64 = 2.0;

#[test]
fn an_elongated_block_in_zero_gravity_rounds_into_a_sphere() {
    // A 16 × 8 × 8 block (1024 particles): its radii of gyration start 2:1:1. (A cube's are all
    // equal, so the measure cannot tell a cube from a sphere; an elongated block shows the
    // rounding.)
    let block = [([0.0, 0.0, 0.0], [0.16, 0.08, 0.08])];
    let mut w = droplets(&block, SIGMA, MU, None);
    let start = elongation(&w);
    let (mean, worst) = settled_elongation(&mut w, 0.5, 1.0);
    // Without surface tension the same block keeps its shape (no force acts on it).
    let mut plain = droplets(&block, 0.0, MU, None);
    run_until(&mut plain, 1.0);
    let kept = elongation(&plain);
    println!(
        "elongation {start:.3} -> {mean:.3} (mean over 0.5-1 s, largest {worst:.3}) with surface tension, {kept:.3} without"
    );
    assert!(start > 1.9 && kept > 1.9, "{start}, {kept}");
    // Settled, the largest principal radius of gyration is within 5 % of the smallest.
    assert!(mean < 1.05 && worst < 1.1, "{mean}, {worst}");
}

#[test]
fn two_touching_droplets_merge_into_one() {
    // Two 8³ cubes side by side, one spacing apart (they touch: within the support).
    let blocks = [
        ([0.0, 0.0, 0.0], [0.08, 0.08, 0.08]),
        ([0.09, 0.0, 0.0], [0.17, 0.08, 0.08]),
    ];
    let mut w = droplets(&blocks, SIGMA, MU, None);
    let start = elongation(&w);
    let (mean, worst) = settled_elongation(&mut w, 0.5, 1.0);
    // One body: every particle is connected to every other through neighbours closer than 1.5 d.
    let x = &w.particles.x;
    let (n, link) = (x.len(), 1.5 * 0.01);
    let mut seen = vec![false; n];
    let mut stack = vec![0usize];
    seen[0] = true;
    while let Some(i) = stack.pop() {
        for j in 0..n {
            if !seen[j] && (x[i] - x[j]).length() < link {
                seen[j] = true;
                stack.push(j);
            }
        }
    }
    let reached = seen.iter().filter(|&&s| s).count();
    println!(
        "elongation {start:.3} -> {mean:.3} (largest {worst:.3}), {reached} of {n} particles connected"
    );
    assert_eq!(reached, n, "the droplets did not merge into one");
    // The pair starts as elongated as two touching cubes (≈ 2.2) and ends one round drop.
    assert!(start > 1.9 && mean < 1.1, "{start} -> {mean}");
}

#[test]
fn a_liquid_filling_a_closed_box_stays_at_rest() {
    // A liquid of water's surface tension (0.0728 N/m) and honey's viscosity (10 Pa·s) filling a
    // closed box: with no free surface, surface tension must not set it moving. After 0.25 s of
    // settling, over the next 0.25 s no particle moves faster than 1 % of the CFL velocity
    // λ d / Δt_max = 0.4 · 0.01 / 0.005 = 0.8 m/s. (Without surface tension the fastest moves at
    // 1e-6 m/s; a stronger σ = 0.5 N/m keeps particles at 2 % of the CFL velocity, Akinci's
    // cohesion acting between all pairs of the bulk.)
    let fill = [([0.0, 0.0, 0.0], [0.08, 0.08, 0.08])];
    let mut w = droplets(&fill, 0.0728, 10.0, Some([0.08, 0.08, 0.08]));
    run_until(&mut w, 0.25);
    let mut fastest: Real = 0.0;
    while w.time < 0.5 - 1e-9 {
        w.step((0.5 - w.time) as Real).unwrap();
        fastest = fastest.max(w.last_v_max);
    }
    let cfl_speed = 0.4 * 0.01 / 0.005;
    println!(
        "at rest in a box: fastest {fastest:.2e} m/s, {:.3} % of the CFL velocity",
        100.0 * fastest / cfl_speed
    );
    assert!(fastest < 0.01 * cfl_speed, "fastest {fastest} m/s");
}

#[test]
fn negative_or_missing_coefficients_are_refused_with_their_path() {
    for (value, needle) in [
        ("-1", "expected a number ≥ 0 N/m, found -1"),
        ("\"strong\"", "invalid type"),
        ("null", "invalid type"),
    ] {
        let text = format!(
            r#"{{
  "simulation": {{ "particle_radius": 0.05, "end_time": 0.1, "pressure": {{ "method": "dfsph" }} }},
  "materials": {{ "water": {{ "density": 1000,
    "surface_tension": {{ "method": "akinci2013", "surface_tension": {value} }} }} }},
  "objects": [ {{ "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.5, 0.5, 0.5] }} ]
}}"#
        );
        let scene = unisph_scene::schema::parse(&text).unwrap();
        let e = unisph_scene::build(&scene, std::path::Path::new("."), "t")
            .err()
            .expect("refused");
        assert_eq!(e.path, "materials.water.surface_tension.surface_tension");
        assert!(e.message.contains(needle), "{value}: {}", e.message);
    }
}

#[test]
fn a_fluid_sphere_holds_its_volume_and_an_ellipsoid_its_axes() {
    // R = 10 d: the lattice points inside hold (4/3)πR³/d³ = 4189 particles within 1 %; with
    // scale [1.2, 1, 0.8] the radii of gyration are in the ratio of the semi-axes (a solid
    // ellipsoid's are a/√5) within 2 %.
    let sphere = |scale: &str| {
        common::scene(&format!(
            r#"{{
  "simulation": {{ "particle_radius": 0.005, "end_time": 1, "gravity": [0, 0, 0],
                  "pressure": {{ "method": "dfsph" }} }},
  "materials": {{ "water": {{ "density": 1000 }} }},
  "objects": [{{ "type": "fluid_sphere", "material": "water", "center": [0.3, 0.2, 0.1],
                 "radius": 0.1 {scale} }}]
}}"#
        ))
        .world
    };
    let w = sphere("");
    let n = w.particles.len() as f64;
    let expect = 4.0 / 3.0 * std::f64::consts::PI * 1000.0;
    assert!(
        (n / expect - 1.0).abs() < 0.01,
        "{n} particles, {expect:.0} expected"
    );
    let w = sphere(r#", "scale": [1.2, 1, 0.8]"#);
    let r = radii_of_gyration(&w.particles.x);
    let axes = [0.08, 0.1, 0.12].map(|a: f64| a / 5f64.sqrt());
    println!(
        "sphere: {n} particles ({expect:.0} expected); ellipsoid radii {r:?}, {axes:?} expected"
    );
    for (got, want) in r.iter().zip(axes) {
        assert!((got / want - 1.0).abs() < 0.02, "{r:?} against {axes:?}");
    }
    // A radius below the spacing, or a non-positive scale, is refused with its path.
    for (key, text, path) in [
        ("radius", r#""radius": 0.004"#, "objects[0].radius"),
        (
            "scale",
            r#""radius": 0.1, "scale": [1, 0, 1]"#,
            "objects[0].scale[1]",
        ),
    ] {
        let scene = unisph_scene::schema::parse(&format!(
            r#"{{
  "simulation": {{ "particle_radius": 0.005, "end_time": 1, "pressure": {{ "method": "dfsph" }} }},
  "materials": {{ "water": {{ "density": 1000 }} }},
  "objects": [{{ "type": "fluid_sphere", "material": "water", "center": [0, 0, 0], {text} }}]
}}"#
        ))
        .unwrap();
        let e = unisph_scene::build(&scene, std::path::Path::new("."), "t")
            .err()
            .expect("refused");
        assert_eq!(e.path, path, "{key}: {}", e.message);
    }
}
