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
    floats_under(ratio, "dfsph")
}

/// As `floats_at_archimedes_depth`, under pressure solver `method`.
fn floats_under(ratio: f64, method: &str) -> (Vec<f64>, Vec<f64>) {
    let (d, side, area) = (0.02, 0.16, 0.4 * 0.4);
    let mut b = common::scene(&format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.01, "end_time": 3, "pressure": {{ "method": "{method}" }} }},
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
            println!("{method} ratio {ratio}: t {t:.2} s immersed depth {depth:.4} m, Archimedes {h:.4} m");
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

// IISPH takes the bodies into its density solve the same way.
#[test]
fn a_box_floats_at_its_archimedes_depth_under_iisph() {
    let (early, late) = floats_under(0.5, "iisph");
    assert!(
        spread(&late) < 0.25 * spread(&early),
        "heave {} early, {} late",
        spread(&early),
        spread(&late)
    );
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

// A stack of 5 boxes (0.1 m, d = 2 cm, 500 kg/m³) placed touching on a floor, no fluid: over 10 s
// no box drifts by more than a particle radius and the stack gains no energy (METHODS.md §11).
#[test]
fn a_stack_of_five_boxes_stays_put_for_ten_seconds() {
    let boxes: Vec<String> = (0..5)
        .map(|k| {
            let (lo, hi) = (0.1 * k as f64, 0.1 * (k + 1) as f64);
            format!(
                r#"{{ "type": "rigid_box", "min": [0, {lo}, 0], "max": [0.1, {hi}, 0.1], "density": 500 }}"#
            )
        })
        .collect();
    let mut w = common::scene(&format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.01, "end_time": 10, "pressure": {{ "method": "dfsph" }} }},
  "materials": {{ "water": {{ "density": 1000 }} }},
  "objects": [
    {{ "type": "wall_block", "min": [-0.2, -0.06, -0.2], "max": [0.3, 0, 0.3] }},
    {}
  ]
}}"#,
        boxes.join(", ")
    ))
    .world;
    let start: Vec<_> = bodies(&w).bodies.iter().map(|b| b.position).collect();
    let energy = |w: &World| -> f64 {
        bodies(w)
            .bodies
            .iter()
            .map(|b| b.kinetic_energy() as f64)
            .sum()
    };
    // Potential energy scale: the stack's weight times its height.
    let scale = bodies(&w).bodies.iter().map(|b| b.mass as f64).sum::<f64>() * 9.81 * 0.5;
    let (mut early, mut worst) = (0.0f64, 0.0f64);
    let mut t = 0.0;
    while t < 10.0 - 1e-9 {
        t += 0.5;
        run_until(&mut w, t);
        let e = energy(&w);
        if t <= 1.0 {
            early = early.max(e);
        }
        worst = worst.max(e);
        let drift = bodies(&w)
            .bodies
            .iter()
            .zip(&start)
            .map(|(b, s)| (b.position - *s).length() as f64)
            .fold(0.0, f64::max);
        println!("t {t:.1} s: largest drift {drift:.5} m, kinetic energy {e:.3e} J (scale {scale:.2} J), iterations {:?}", w.stats.solve("rigid").map(|r| r.iterations));
        assert!(drift < 0.01, "t = {t} s: a box drifted {drift} m");
    }
    assert!(worst < 1e-4 * scale, "kinetic energy up to {worst:.3e} J");
    assert!(
        worst <= early.max(1e-6 * scale),
        "energy grew: {early:.3e} J early, {worst:.3e} J at most"
    );
}

/// The height (m) of the free surface at (x, z): where the fluid's volume fraction
/// φ(y) = Σ_j V_j W(x − x_j) falls through ½, scanning down from above the highest particle.
fn surface_at(w: &World, x: f64, z: f64) -> f64 {
    use unisph::kernel::{CubicSpline, Kernel};
    let p = &w.particles;
    let k = CubicSpline::new(w.settings.support_radius);
    let top = p.x.iter().map(|x| x.y as f64).fold(f64::MIN, f64::max) + 0.05;
    let phi = |y: f64| -> f64 {
        let q = unisph::Vec3::new(x as Real, y as Real, z as Real);
        (0..p.len())
            .map(|j| (p.rest_volume[j] * k.value(q - p.x[j])) as f64)
            .sum()
    };
    let mut y = top;
    while y > 0.0 && phi(y) < 0.5 {
        y -= 0.0005;
    }
    y
}

/// A 0.32 × 0.2 × 0.32 m pool (d = 2 cm) after 1.5 s, with or without a sphere of radius 8 cm
/// and density 3000 kg/m³ dropped in at its centre; the mean surface height near the four
/// corners, and the world. Both pools solve by Jacobi: a scene with a rigid body solves by
/// Jacobi whatever its `solver` says, so the pool without the sphere must stand at the same
/// surface offset (under the default CG it stands 0.2 mm higher: 1 % of the rise).
fn pool_with_sphere(sphere: bool) -> (f64, World) {
    let body = if sphere {
        r#", { "type": "rigid_sphere", "center": [0.16, 0.3, 0.16], "radius": 0.08, "density": 3000 }"#
    } else {
        ""
    };
    let mut w = common::scene(&format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.01, "end_time": 2, "pressure": {{ "method": "dfsph", "solver": "jacobi" }} }},
  "materials": {{ "water": {{ "density": 1000, "viscosity": {{ "method": "standard", "dynamic_viscosity": 1 }} }} }},
  "objects": [
    {{ "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.32, 0.2, 0.32] }},
    {{ "type": "box_container", "min": [0, 0, 0], "max": [0.32, 0.5, 0.32] }}{body}
  ]
}}"#
    ))
    .world;
    run_until(&mut w, 1.5);
    let corners = [(0.05, 0.05), (0.27, 0.05), (0.05, 0.27), (0.27, 0.27)];
    let level = corners
        .iter()
        .map(|&(x, z)| surface_at(&w, x, z))
        .sum::<f64>()
        / 4.0;
    (level, w)
}

// Two-way coupling: a heavy sphere sunk to the floor of a pool raises its surface by its own
// volume over the pool's area, within 5 % (against the same pool without it, so that the
// surface measure's offset cancels).
#[test]
fn a_sunken_sphere_raises_the_water_by_its_volume() {
    let (without, _) = pool_with_sphere(false);
    let (with, w) = pool_with_sphere(true);
    let b = &bodies(&w).bodies[0];
    let expected = 4.0 / 3.0 * std::f64::consts::PI * 0.08f64.powi(3) / (0.32 * 0.32);
    let rise = with - without;
    println!(
        "surface {without:.4} m without, {with:.4} m with the sphere (centre at y = {:.4} m, v = {}): rise {rise:.4} m, expected {expected:.4} m",
        b.position.y, b.velocity
    );
    assert!(
        b.position.y < 0.1,
        "the sphere sank: centre at {}",
        b.position.y
    );
    assert!(
        (rise - expected).abs() < 0.05 * expected,
        "rise {rise:.4} m, expected {expected:.4} m"
    );
}

// Two-way coupling with a solid: a Peer 2018 elastic ball (radius 5 cm) dropped onto a rigid
// block bounces off it, and no elastic particle comes closer than half a spacing to a block
// sample.
#[test]
fn an_elastic_ball_bounces_off_a_rigid_block_without_interpenetration() {
    let mut w = common::scene_with_meshes(
        r#"{
  "simulation": { "particle_radius": 0.01, "end_time": 1, "pressure": { "method": "dfsph" } },
  "materials": { "rubber": { "density": 1000,
    "elasticity": { "method": "peer2018", "youngs_modulus": 1e5, "poisson_ratio": 0.3 } } },
  "objects": [
    { "type": "wall_block", "min": [-0.2, -0.06, -0.2], "max": [0.4, 0, 0.4] },
    { "type": "rigid_box", "min": [0, 0, 0], "max": [0.2, 0.1, 0.2], "density": 2000 },
    { "type": "elastic_mesh", "material": "rubber", "path": "meshes/sphere.obj", "scale": 0.05,
      "translation": [0.1, 0.24, 0.1] }
  ]
}"#,
    )
    .world;
    let d = 0.02;
    let (mut closest, mut rebound) = (f64::MAX, f64::MIN);
    let mut landed = false;
    let mut t = 0.0;
    while t < 0.6 - 1e-9 {
        t += 0.005;
        run_until(&mut w, t);
        let rigid = bodies(&w);
        let (first, n) = (rigid.first_sample(), rigid.sample_count());
        let samples = &w.boundary.x[first..first + n];
        for x in &w.particles.x {
            for s in samples {
                closest = closest.min((*x - *s).length() as f64);
            }
        }
        let vy = w.particles.v.iter().map(|v| v.y as f64).sum::<f64>() / w.particles.len() as f64;
        landed |= vy < -1.0;
        if landed {
            rebound = rebound.max(vy);
        }
    }
    println!(
        "closest approach {closest:.4} m (half a spacing {:.4}), largest rebound {rebound:.3} m/s",
        0.5 * d
    );
    assert!(
        closest >= 0.5 * d,
        "an elastic particle came {closest} m from the block"
    );
    assert!(
        rebound > 0.1,
        "the cube did not bounce: mean vertical velocity at most {rebound}"
    );
}

// The heavy end of the density-ratio range (METHODS.md §11): a box of ratio 10 dropped into the
// pool sinks to the floor and rests there, at the fluid's time step (the mean step over the run
// at least 1 ms; the fluid's CFL allows 2–4 ms here). It lands at about 1.7 m/s through the
// water under it, and the water takes most of the impact: after its bottom first comes within a
// spacing of the floor it rises at most 5 cm (a free bounce at 1.7 m/s would reach 14 cm), and no
// fluid particle is faster than 100 m/s at any step (all of the box's kinetic energy in one
// particle would give 120 m/s; the water squeezed from under the box jets out at 30-50 m/s).
#[test]
fn a_box_of_density_ratio_10_sinks_and_rests_stably() {
    let mut w = common::scene(
        r#"{
  "simulation": { "particle_radius": 0.01, "end_time": 3, "pressure": { "method": "dfsph" } },
  "materials": { "water": { "density": 1000, "viscosity": { "method": "standard", "dynamic_viscosity": 1 } } },
  "objects": [
    { "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.4, 0.2, 0.4] },
    { "type": "rigid_box", "min": [0.12, 0.22, 0.12], "max": [0.28, 0.38, 0.28], "density": 10000 },
    { "type": "box_container", "min": [0, 0, 0], "max": [0.4, 0.5, 0.4] }
  ]
}"#,
    )
    .world;
    let (mut t, mut landed, mut rebound, mut fastest) = (0.0, false, 0.0 as Real, 0.0 as Real);
    while t < 2.0 - 1e-9 {
        t += 0.1;
        while w.time < t - 1e-9 {
            w.step((t - w.time) as Real)
                .unwrap_or_else(|e| panic!("{e}"));
            let bottom = bodies(&w).bodies[0].position.y - 0.08;
            landed |= bottom < 0.02;
            if landed {
                rebound = rebound.max(bottom);
            }
            fastest = fastest.max(w.last_v_max);
        }
        let b = &bodies(&w).bodies[0];
        println!(
            "t {t:.1}: bottom {:.4} m, vy {:.3} m/s, steps {}, fastest particle {:.2} m/s (so far {fastest:.2}), highest since landing {rebound:.4} m",
            b.position.y - 0.08,
            b.velocity.y,
            w.steps,
            w.last_v_max
        );
    }
    let b = &bodies(&w).bodies[0];
    let bottom = b.position.y as f64 - 0.08;
    assert!(
        bottom < 0.03,
        "the box rests on the floor: its bottom is at {bottom} m"
    );
    assert!(
        b.velocity.length() < 0.05,
        "at rest: {} m/s",
        b.velocity.length()
    );
    assert!(
        rebound < 0.05,
        "the landing is inelastic: the bottom rose to {rebound} m after landing"
    );
    assert!(fastest < 100.0, "fastest particle {fastest} m/s");
    let mean_dt = w.time / w.steps as f64;
    assert!(mean_dt >= 1e-3, "mean step {mean_dt} s");
}

// A rigid body from a closed OBJ mesh: the unit cube scaled to 0.12 m has the mass, centre and
// inertia of the same rigid_box (from the solid, by the divergence theorem) within 1e-5, and
// about as many samples; an open mesh is refused, naming its path.
#[test]
fn a_mesh_body_has_the_mass_properties_of_its_solid() {
    let w = common::scene_with_meshes(
        r#"{
  "simulation": { "particle_radius": 0.01, "end_time": 1, "gravity": [0, 0, 0], "pressure": { "method": "dfsph" } },
  "materials": { "water": { "density": 1000 } },
  "objects": [
    { "type": "rigid_mesh", "path": "meshes/unit_box.obj", "scale": 0.12, "translation": [0.3, 0.3, 0.3], "density": 500 },
    { "type": "rigid_box", "min": [0, 0, 0], "max": [0.12, 0.12, 0.12], "density": 500 }
  ]
}"#,
    )
    .world;
    let b = &bodies(&w).bodies;
    let (mesh, cube) = (&b[0], &b[1]);
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-12);
    assert!(
        rel(mesh.mass as f64, cube.mass as f64) < 1e-5,
        "{} vs {}",
        mesh.mass,
        cube.mass
    );
    let shift = mesh.position - cube.position - unisph::Vec3::splat(0.3);
    assert!(
        shift.length() < 1e-5,
        "centre {} vs {}",
        mesh.position,
        cube.position
    );
    for (a, c) in mesh
        .inertia
        .to_cols_array()
        .iter()
        .zip(cube.inertia.to_cols_array())
    {
        assert!(
            (a - c).abs() < 1e-5 * cube.inertia.x_axis.x,
            "inertia {} vs {}",
            mesh.inertia,
            cube.inertia
        );
    }
    let counts: Vec<usize> = b.iter().map(|b| b.samples.len()).collect();
    println!("samples: mesh {}, box {}", counts[0], counts[1]);
    assert!(
        counts[0] as f64 > 0.7 * counts[1] as f64 && (counts[0] as f64) < 1.5 * counts[1] as f64
    );
    let open = r#"{
  "simulation": { "particle_radius": 0.01, "end_time": 1, "pressure": { "method": "dfsph" } },
  "materials": { "water": { "density": 1000 } },
  "objects": [ { "type": "rigid_mesh", "path": "meshes/floor.obj", "density": 500 } ]
}"#;
    let s = unisph_scene::schema::parse(open).unwrap();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes");
    let e = unisph_scene::build(&s, &dir, "test")
        .err()
        .expect("an open mesh is refused")
        .to_string();
    assert!(
        e.contains("objects[0].path") && e.contains("not closed"),
        "{e}"
    );
}

// Under WCSPH the coupling is explicit (the bodies take the step's pressure force on their
// samples): a box of density ratio 0.5 still floats at its Archimedes depth within a diameter.
#[test]
fn a_box_floats_under_wcsph_too() {
    let (d, side, area, ratio) = (0.02, 0.12, 0.3 * 0.3, 0.5);
    let mut w = common::scene(
        r#"{
  "simulation": { "particle_radius": 0.01, "end_time": 2, "pressure": { "method": "wcsph" } },
  "materials": { "water": { "density": 1000, "viscosity": { "method": "standard", "dynamic_viscosity": 1 } } },
  "objects": [
    { "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.3, 0.14, 0.3] },
    { "type": "rigid_box", "min": [0.09, 0.16, 0.09], "max": [0.21, 0.28, 0.21], "density": 500 },
    { "type": "box_container", "min": [0, 0, 0], "max": [0.3, 0.4, 0.3] }
  ]
}"#,
    )
    .world;
    let water = w.particles.len() as f64 * d * d * d;
    run_until(&mut w, 1.2);
    let h = ratio * side;
    let level = (water + side * side * h) / area;
    let bottom = bodies(&w).bodies[0].position.y as f64 - 0.5 * side;
    println!(
        "wcsph: immersed depth {:.4} m, Archimedes {h:.4} m",
        level - bottom
    );
    assert!(
        (level - bottom - h).abs() <= d,
        "depth {:.4} m, expected {h:.4} m",
        level - bottom
    );
}
