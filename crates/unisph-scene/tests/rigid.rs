//! Rigid bodies (Gissler et al. 2019, METHODS.md §11) at CI resolution: floating at the
//! Archimedes depth, momentum in a collision, friction on a tilted floor, refused bad input.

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

/// A box of side 0.16 m (8 spacings, d = 2 cm) and density `ratio` × 1000 kg/m³ dropped from
/// 2 cm above the water of a 0.4 × 0.2 × 0.4 m pool under DFSPH. Archimedes: it floats with its
/// bottom `ratio` × 0.16 m below the water level, which the volume it displaces raises to
/// (V_water + A_box h)/A_pool. Checked from 1.5 s on (its heave decays from ±5 cm within the first
/// second); returns the bottom's heights over [0.2, 0.7] s and [2.0, 2.5] s.
fn floats_at_archimedes_depth(ratio: f64) -> (Vec<f64>, Vec<f64>) {
    let (d, side, area) = (0.02, 0.16, 0.4 * 0.4);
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
    let water = w.particles.len() as f64 * d * d * d;
    let h = ratio * side;
    let level = (water + side * side * h) / area;
    let expected = level - h;
    let (mut early, mut late) = (Vec::new(), Vec::new());
    let mut t = 0.0;
    while t < 2.5 - 1e-9 {
        t += 0.05;
        run_until(w, t);
        let bottom = bodies(w).bodies[0].position.y as f64 - 0.5 * side;
        if (0.2..0.7).contains(&t) {
            early.push(bottom);
        }
        if t >= 1.5 {
            let depth = level - bottom;
            println!("ratio {ratio}: t {t:.2} s immersed depth {depth:.4} m, Archimedes {h:.4} m");
            // METHODS.md §11 / issue: within 3 % of (ρ_b/ρ_f) H_b or one particle diameter,
            // whichever is larger (here the diameter, 2 cm).
            assert!(
                (bottom - expected).abs() <= (0.03 * h).max(d),
                "ratio {ratio}, t = {t:.2} s: depth {depth:.4} m, expected {h:.4} m"
            );
        }
        if t >= 2.0 - 1e-9 {
            late.push(bottom);
        }
    }
    (early, late)
}

fn spread(v: &[f64]) -> f64 {
    let (lo, hi) = v
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    hi - lo
}

/// The heave of a floating box decays: its bottom moves over a range at least 4× smaller late
/// (2.0–2.5 s) than early (0.2–0.7 s, the first half period and more).
fn heave_decays(ratio: f64) {
    let (early, late) = floats_at_archimedes_depth(ratio);
    let (a, b) = (spread(&early), spread(&late));
    println!("ratio {ratio}: heave range early {a:.4} m, late {b:.4} m");
    assert!(
        b < 0.25 * a,
        "ratio {ratio}: heave {a:.4} m early, {b:.4} m late"
    );
}

#[test]
fn a_box_of_density_ratio_0_3_floats_at_its_archimedes_depth() {
    heave_decays(0.3);
}

#[test]
fn a_box_of_density_ratio_0_5_floats_at_its_archimedes_depth() {
    heave_decays(0.5);
}

#[test]
fn a_box_of_density_ratio_0_7_floats_at_its_archimedes_depth() {
    heave_decays(0.7);
}

// The light end of the density-ratio range (METHODS.md §11): ratio 0.1 stays stable at the
// fluid's own time step (no step is cut by the body) and floats at its depth.
#[test]
fn a_box_of_density_ratio_0_1_floats_stably_at_the_fluid_time_step() {
    let (_, late) = floats_at_archimedes_depth(0.1);
    assert!(spread(&late) < 0.005, "late heave {}", spread(&late));
}

/// Two boxes of 0.12 m (d = 2 cm) in zero gravity without fluid, one moving at `v` m/s onto the
/// other at rest, head on, under DFSPH.
fn collision(v: f64) -> World {
    common::scene(&format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.01, "end_time": 1, "gravity": [0, 0, 0], "pressure": {{ "method": "dfsph" }} }},
  "materials": {{ "water": {{ "density": 1000 }} }},
  "objects": [
    {{ "type": "rigid_box", "min": [0, 0, 0], "max": [0.12, 0.12, 0.12], "density": 500, "velocity": [{v}, 0, 0] }},
    {{ "type": "rigid_box", "min": [0.2, 0.0, 0.0], "max": [0.32, 0.12, 0.12], "density": 800 }}
  ]
}}"#
    ))
    .world
}

// Contact impulses are equal and opposite (the transpose of the constraint gradients): the total
// linear momentum of two colliding bodies is kept within 1 %, and the struck body is set moving.
#[test]
fn colliding_bodies_conserve_linear_momentum_in_zero_gravity() {
    let mut w = collision(1.0);
    let before = bodies(&w).momentum();
    run_until(&mut w, 0.3);
    let after = bodies(&w).momentum();
    let b = &bodies(&w).bodies;
    println!(
        "momentum {before} -> {after}; velocities {} {}",
        b[0].velocity, b[1].velocity
    );
    assert!(
        b[1].velocity.x > 0.3,
        "the struck body moves at {}",
        b[1].velocity.x
    );
    assert!(b[0].velocity.x < b[1].velocity.x, "they separate");
    assert!(
        (after - before).length() < 0.01 * before.length(),
        "momentum {before} -> {after}"
    );
}

/// A 0.12 m box (d = 2 cm, friction `mu`) resting on a floor under gravity tilted by `theta_deg`
/// along +x (the same as a floor tilted by θ), no fluid: its x position and velocity at 0.1 s
/// intervals over `t_end`.
fn on_tilted_floor(theta_deg: f64, mu: f64, t_end: f64) -> Vec<(f64, f64, f64)> {
    let th = theta_deg.to_radians();
    let (gx, gy) = (9.81 * th.sin(), -9.81 * th.cos());
    let mut w = common::scene(&format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.01, "end_time": 1, "gravity": [{gx}, {gy}, 0], "pressure": {{ "method": "dfsph" }} }},
  "materials": {{ "water": {{ "density": 1000 }} }},
  "objects": [
    {{ "type": "wall_block", "min": [-0.2, -0.06, -0.1], "max": [1.6, 0, 0.22] }},
    {{ "type": "rigid_box", "min": [0, 0, 0], "max": [0.12, 0.12, 0.12], "density": 500, "friction": {mu} }}
  ]
}}"#
    ))
    .world;
    let mut out = Vec::new();
    let mut t = 0.0;
    while t < t_end - 1e-9 {
        t += 0.1;
        run_until(&mut w, t);
        let b = &bodies(&w).bodies[0];
        out.push((t, b.position.x as f64, b.velocity.x as f64));
        println!(
            "theta {theta_deg}: t {t:.1} x {:.4} vx {:.4} y {:.4} contacts {}",
            b.position.x,
            b.velocity.x,
            b.position.y,
            w.stats.counted("rigid_contacts")
        );
    }
    out
}

// Coulomb friction (μ = 0.2, METHODS.md §11): on a floor tilted by 10° (tan θ = 0.18 < μ) the
// box sticks; at 30° it slides with a = g (sin θ − μ cos θ) = 3.21 m/s², within 5 %.
#[test]
fn a_box_sticks_below_the_friction_angle_and_slides_above_it() {
    let stick = on_tilted_floor(10.0, 0.2, 0.5);
    let (x0, x1) = (stick[0].1, stick[stick.len() - 1].1);
    assert!(
        (x1 - x0).abs() < 0.001,
        "at 10° the box moved {} m",
        x1 - x0
    );
    let slide = on_tilted_floor(30.0, 0.2, 0.8);
    let th = 30f64.to_radians();
    let expected = 9.81 * (th.sin() - 0.2 * th.cos());
    let (a, b) = (slide[0], slide[slide.len() - 1]);
    let accel = (b.2 - a.2) / (b.0 - a.0);
    println!("sliding at 30°: {accel:.3} m/s², expected {expected:.3}");
    assert!(
        (accel - expected).abs() < 0.05 * expected,
        "a = {accel:.3} m/s², expected {expected:.3}"
    );
}

/// The scene error of a rigid box with `extra` fields (JSON text after its corners).
fn refused(objects: &str) -> String {
    let text = format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.01, "end_time": 1, "pressure": {{ "method": "dfsph" }} }},
  "materials": {{ "water": {{ "density": 1000 }} }},
  "objects": [
    {{ "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.2, 0.1, 0.2] }},
    {{ "type": "box_container", "min": [0, 0, 0], "max": [0.6, 0.6, 0.6] }},
    {objects}
  ]
}}"#
    );
    let s = unisph_scene::schema::parse(&text).unwrap();
    match unisph_scene::build(&s, std::path::Path::new("."), "test") {
        Ok(_) => panic!("accepted: {objects}"),
        Err(e) => e.to_string(),
    }
}

// Bad rigid bodies are refused before the first step, naming the JSON path and what was wrong.
#[test]
fn bad_rigid_bodies_are_refused_with_their_json_path() {
    let body = r#""type": "rigid_box", "min": [0.3, 0.2, 0.3], "max": [0.4, 0.3, 0.4]"#;
    let cases = [
        (format!(r#"{{ {body}, "density": 0 }}"#), "objects[2].density", "positive"),
        (format!(r#"{{ {body}, "mass": -1 }}"#), "objects[2].mass", "positive"),
        (format!(r#"{{ {body}, "density": 500, "mass": 2 }}"#), "objects[2]", "not both"),
        (format!(r#"{{ {body} }}"#), "objects[2]", "density"),
        (
            format!(r#"{{ {body}, "density": 500, "friction": -0.1 }}"#),
            "objects[2].friction",
            "≥ 0",
        ),
        (
            r#"{ "type": "rigid_sphere", "center": [0.3, 0.3, 0.3], "radius": 0, "density": 500 }"#
                .to_string(),
            "objects[2].radius",
            "positive",
        ),
        (
            format!(
                r#"{{ {body}, "density": 500 }}, {{ "type": "rigid_box", "min": [0.35, 0.25, 0.35], "max": [0.45, 0.35, 0.45], "density": 500 }}"#
            ),
            "objects[2]",
            "overlapping objects[3] by",
        ),
        (
            r#"{ "type": "rigid_box", "min": [0.5, 0.2, 0.3], "max": [0.65, 0.3, 0.4], "density": 500 }"#
                .to_string(),
            "objects[2]",
            "inside a wall",
        ),
    ];
    for (objects, path, words) in cases {
        let e = refused(&objects);
        assert!(e.contains(path) && e.contains(words), "{objects}: {e}");
    }
}
