//! DFSPH and IISPH physics at CI resolution (issue #3): a water column at rest, a dam break
//! against Martin & Moyce 1952, and two fluids of density ratio 1:3. Every run asserts that the
//! density solve met its tolerance at every step.

#![allow(clippy::unwrap_used)]

mod common;

use common::scene;
use unisph::field::FieldValues;
use unisph::{Real, World};

const METHODS: [&str; 2] = ["dfsph", "iisph"];
/// DFSPH with the papers' Jacobi solver (CG is the default), spliced into the scenes'
/// `"method": "{method}"`.
const JACOBI_DFSPH: &str = r#"dfsph", "solver": "jacobi"#;

/// Largest density error and iteration count seen over a run.
#[derive(Default, Debug)]
struct Watch {
    steps: u64,
    worst_error: Real,
    max_iterations: u32,
    total_iterations: u64,
}

/// Step to `t_end`, asserting after every step that the density solve converged below the
/// scene's tolerance (the error is the mean compression, so this is the issue's "average density
/// error below the tolerance at every step").
fn run_until(world: &mut World, t_end: f64, watch: &mut Watch) {
    let tol = world.pipeline.pressure.density_tolerance().unwrap();
    while world.time < t_end - 1e-9 {
        let max_dt = (t_end - world.time) as Real;
        world.step(max_dt).unwrap_or_else(|e| panic!("{e}"));
        let s = world.stats.solve("density").unwrap();
        assert!(
            s.converged && s.error <= tol,
            "step {}: density error {} > tolerance {tol} after {} iterations",
            world.steps,
            s.error,
            s.iterations
        );
        watch.steps += 1;
        watch.worst_error = watch.worst_error.max(s.error);
        watch.max_iterations = watch.max_iterations.max(s.iterations);
        watch.total_iterations += s.iterations as u64;
    }
}

/// A water column `w` × 0.4 × `w` m (d = 2 cm: 20 layers) in a closed box 0.6 m high.
fn column_of(method: &str, w: f64) -> String {
    format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.01, "end_time": 2.0, "pressure": {{ "method": "{method}", "max_iterations": 1000 }} }},
  "materials": {{ "water": {{ "density": 1000,
      "viscosity": {{ "method": "standard", "dynamic_viscosity": 1, "boundary_viscosity": 1 }} }} }},
  "objects": [
    {{ "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [{w}, 0.4, {w}] }},
    {{ "type": "box_container", "min": [0, 0, 0], "max": [{w}, 0.6, {w}] }}
  ]
}}"#
    )
}

/// The 0.2 m wide column (10 × 20 × 10 particles).
fn column(method: &str) -> String {
    column_of(method, 0.2)
}

/// The column is 0.6 m wide (30 × 20 × 30 particles, 676 per layer away from the side walls).
/// Each particle's pressure scatters by ~10 % about its layer's mean, and the column at rest keeps
/// its arrangement, so averaging in time does not average that scatter away: in the 0.2 m column
/// (36 particles per layer) the layer means moved by 2–4 % when the wall volumes changed by
/// 3e-5 (d³ → 1/Σ W). 676 per layer bring it to ≈ 0.4 %.
fn hydrostatic(method: &str) {
    let side = 0.6;
    let mut b = scene(&column_of(method, side));
    let w = &mut b.world;
    let mut watch = Watch::default();
    // Settle for 2.5 s, then average over 50 snapshots in the last 0.5 s (every 10 ms: the
    // particle pressures of an incompressible solve jitter from step to step by a few % of the
    // layer mean, and 5 snapshots left ±1.5 % of that noise in the layer means). The block
    // starts as a cubic lattice, which compacts under gravity at 0.2–0.4 s (kinetic energy up
    // to 0.13 J); the top layers' pressures follow the decay of that motion for the next
    // seconds (IISPH's third layer 1.05 at 1 s, 1.02 at 1.5 s, 1.00 from 2 s on, with
    // `examples/column_history.rs`), so the measure waits for it.
    let settle = 2.5;
    run_until(w, settle, &mut watch);
    // Depth in integral form, as in tests/wcsph.rs: with r_i particles above particle i
    // (cross-section A = 0.6 × 0.6 m², 900 particles per layer), ρ₀ g (H − y_i) = g m (r_i + ½)/A.
    // Particles within two layers of the side walls are left out (METHODS.md §6).
    let (g, area, per_layer) = (9.81, (side * side) as Real, 900usize);
    let n = w.particles.len();
    let layers = n / per_layer;
    let (mut ratio, mut count) = (vec![0.0; layers], vec![0usize; layers]);
    // The same with the density solve's pressure alone, for the record (DFSPH's divergence solve
    // carries a share of the weight; IISPH has none).
    let (mut solo, mut solo_count) = (vec![0.0; layers], vec![0usize; layers]);
    for s in 0..50 {
        run_until(w, settle + 0.01 * (s + 1) as f64, &mut watch);
        let p = &w.particles;
        common::add_layer_ratios(p, &p.pressure, g, area, per_layer, &mut ratio, &mut count);
        let Some(FieldValues::Scalar(q)) = w.field("density_pressure") else {
            panic!("an implicit solver shows its density solve's pressure")
        };
        common::add_layer_ratios(p, &q, g, area, per_layer, &mut solo, &mut solo_count);
    }
    for layer in 2..layers {
        let r = ratio[layer] / count[layer] as Real;
        let d = solo[layer] / solo_count[layer] as Real;
        eprintln!(
            "{method} layer {layer} from the top: p / ρ₀g(H − y) = {r:.4} (density solve's \
             alone {d:.4})"
        );
    }
    // The measure reads two adjacent layers together (2d thick, every pair from the third layer
    // down). A settled column keeps a static alternation between neighbouring layers' means, whose
    // size depends on the packing the compaction happened to reach: a change of summation order
    // alone took IISPH's third and fourth layers from 0.990/0.996 to 0.980/1.016. The pair's mean
    // does not carry it, and the kernel (support 2d) resolves nothing finer.
    let mut worst = 0.0 as Real;
    for layer in 2..layers - 1 {
        let r = (ratio[layer] + ratio[layer + 1]) / (count[layer] + count[layer + 1]) as Real;
        worst = worst.max((r - 1.0).abs());
    }
    eprintln!("{method}: worst deviation of two adjacent layers {worst:.4}, {watch:?}");
    // Issue #3: hydrostatic pressure within 2 % of ρ g (H − y) below the top two layers, the
    // floor layer included. DFSPH's pressure is both solves' (see `Particles::pressure`).
    assert!(
        worst < 0.02,
        "{method}: worst deviation of two adjacent layers {worst}"
    );
    // Nearly at rest: mean speed below 1 % and the fastest particle below 5 % of √(2 g H),
    // H = 0.4 m (2.8 m/s). The fastest are single particles rattling next to the walls.
    let speeds: Vec<Real> = w.particles.v.iter().map(|v| v.length()).collect();
    let vmean = speeds.iter().sum::<Real>() / speeds.len() as Real;
    let vmax = speeds.iter().copied().fold(0.0, Real::max);
    let scale = (2.0 * g * 0.4 as Real).sqrt();
    eprintln!("{method}: mean speed {vmean:.4} m/s, max {vmax:.4} m/s");
    assert!(vmean < 0.01 * scale, "{method}: mean speed {vmean}");
    assert!(vmax < 0.05 * scale, "{method}: v_max {vmax}");
}

/// The resting column with the Wendland C2 kernel at the default support h = 2d, where a lattice
/// of spacing d reads 3.4 % above rest density (1.0000 with the cubic spline): the wall rows must
/// not blow it up (they did, at step 2, while lattice walls had volume d³ instead of the lattice's
/// own 1/Σ W). It settles more slowly than with the cubic spline; bounded, not hydrostatic, here.
fn wendland_column_stays_bounded(method: &str) {
    let text = column(method).replace(
        r#""particle_radius": 0.01,"#,
        r#""particle_radius": 0.01, "kernel": "wendland_c2","#,
    );
    let mut b = scene(&text);
    let w = &mut b.world;
    let mut watch = Watch::default();
    run_until(w, 1.0, &mut watch);
    let vmax = w
        .particles
        .v
        .iter()
        .map(|v| v.length())
        .fold(0.0, Real::max);
    eprintln!("{method} wendland: v_max {vmax:.4} m/s after 1 s, {watch:?}");
    // √(2 g H) = 2.8 m/s for H = 0.4 m: a blow-up or a collapse exceeds it, settling stays below.
    assert!(vmax < 0.5, "{method}: v_max {vmax}");
}

/// Water falling 5 cm onto an OBJ floor (one layer of Akinci samples, 0.4 × 0.4 m) raised to
/// y = 0.3 m inside a container. The container's side walls cross the floor's edge, and their
/// lattice samples next to it are compressed by the boundary alone (ρ̃_b ≈ 1.17): no fluid motion
/// can relieve them, so they take no part in the solve. While they still counted in the wall
/// rows' error, every density solve ran into its iteration limit (100, error 1.8 %); now
/// `run_until` asserts convergence below the tolerance at every step. The floor holds the water
/// (WCSPH's version is in tests/wcsph.rs).
fn rests_on_a_mesh_floor(method: &str) {
    let text = format!(
        r#"{{
      "simulation": {{ "particle_radius": 0.0125, "end_time": 0.6, "pressure": {{ "method": "{method}", "max_iterations": 1000 }} }},
      "materials": {{ "water": {{ "density": 1000,
          "viscosity": {{ "method": "standard", "dynamic_viscosity": 5 }} }} }},
      "objects": [
        {{ "type": "fluid_block", "material": "water", "min": [0, 0.35, 0], "max": [0.4, 0.55, 0.4] }},
        {{ "type": "box_container", "min": [0, 0, 0], "max": [0.4, 0.8, 0.4] }},
        {{ "type": "mesh_wall", "path": "meshes/floor.obj", "translation": [0, 0.3, 0] }}
      ]
    }}"#
    );
    let mut b = common::scene_with_meshes(&text);
    let mut watch = Watch::default();
    run_until(&mut b.world, 0.6, &mut watch);
    let p = &b.world.particles;
    let lowest = p.x.iter().map(|x| x.y).fold(Real::MAX, Real::min);
    let vmax = p.v.iter().map(|v| v.length()).fold(0.0, Real::max);
    eprintln!("{method}: lowest particle {lowest:.4} m, v_max {vmax:.3} m/s, {watch:?}");
    // Resting on the floor: the lowest layer stays above the samples (y = 0.3 m) by about d.
    assert!(
        lowest > 0.3 && lowest < 0.3 + 2.0 * 0.025,
        "{method}: lowest particle at y = {lowest}"
    );
    // Settling after the 5 cm drop (impact speed 1 m/s).
    assert!(vmax < 0.3, "{method}: v_max {vmax} m/s after 0.6 s");
}

#[test]
fn dfsph_rests_on_a_mesh_floor() {
    rests_on_a_mesh_floor(METHODS[0]);
}

#[test]
fn iisph_rests_on_a_mesh_floor() {
    rests_on_a_mesh_floor(METHODS[1]);
}

/// Water filling a closed OBJ box (one layer of Akinci samples on each face) from wall to wall:
/// the particles next to the faces sit r from the samples and would start 55 % compressed
/// (6.4 % at a gap of d), which threw the water up at 4 m/s in the first step and blew it up at
/// step 3. The builder leaves out what would start more than 1 % compressed; the rest settles.
fn fills_a_mesh_box(method: &str) {
    let text = format!(
        r#"{{
      "simulation": {{ "particle_radius": 0.01, "end_time": 1.0, "pressure": {{ "method": "{method}", "max_iterations": 1000 }} }},
      "materials": {{ "water": {{ "density": 1000,
          "viscosity": {{ "method": "standard", "dynamic_viscosity": 1 }} }} }},
      "objects": [
        {{ "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.3, 0.2, 0.3] }},
        {{ "type": "mesh_wall", "path": "meshes/unit_box.obj", "scale": 0.3 }}
      ]
    }}"#
    );
    let mut b = common::scene_with_meshes(&text);
    let (left, kept) = (b.summary.left_out, b.summary.fluid_particles);
    // 15 × 10 × 15 particles; those along the five wetted faces overlap them.
    assert_eq!(left + kept, 2250);
    assert!(left > 0, "{method}: nothing left out");
    // What is left starts within the 1 % (a second pass finds nothing to leave out).
    let again = b.world.start_overlaps(unisph_scene::START_OVERLAP, &[]);
    assert!(
        !again.iter().any(|&o| o),
        "{method}: a second pass still finds overlaps"
    );
    let mut watch = Watch::default();
    run_until(&mut b.world, 1.0, &mut watch);
    let p = &b.world.particles;
    let vmax = p.v.iter().map(|v| v.length()).fold(0.0, Real::max);
    let inside = p.x.iter().all(|x| (0..3).all(|a| x[a] > 0.0 && x[a] < 0.3));
    eprintln!("{method}: {left} left out, {kept} kept, v_max {vmax:.3} m/s after 1 s, {watch:?}");
    assert!(inside, "{method}: a particle left the box");
    assert!(vmax < 0.5, "{method}: v_max {vmax} m/s after 1 s");
}

#[test]
fn dfsph_fills_a_mesh_box() {
    fills_a_mesh_box(METHODS[0]);
}

#[test]
fn iisph_fills_a_mesh_box() {
    fills_a_mesh_box(METHODS[1]);
}

/// Two copies of the same block: every particle has a twin at distance 0 and reads twice the rest
/// density. Ideally one of each pair is left out (that brings its twin back to the lattice
/// density); the greedy choice (most compressed first) may empty a few sites, at most 2 % here
/// (measured 11 of 1000). Nothing left starts above the limit. A lattice-aligned block under
/// Wendland C2, which reads 3.4 % above 1 everywhere, is left whole: the limit is relative to a
/// full lattice neighbourhood, not to 1.
#[test]
fn overlapping_blocks_keep_one_of_each_twin() {
    let block = r#"{ "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.2, 0.2, 0.2] }"#;
    let text = format!(
        r#"{{
      "simulation": {{ "particle_radius": 0.01, "end_time": 0.1, "pressure": {{ "method": "dfsph" }} KERNEL }},
      "materials": {{ "water": {{ "density": 1000 }} }},
      "objects": [ {block}, BLOCK2
        {{ "type": "box_container", "min": [0, 0, 0], "max": [0.2, 0.4, 0.2] }} ]
    }}"#
    );
    let mut twins = scene(
        &text
            .replace("KERNEL", "")
            .replace("BLOCK2", &format!("{block},")),
    );
    let (left, kept) = (twins.summary.left_out, twins.summary.fluid_particles);
    eprintln!("twins: {left} left out, {kept} kept");
    assert_eq!(left + kept, 2000);
    assert!((980..=1000).contains(&kept), "{kept} kept of 1000 sites");
    let again = twins.world.start_overlaps(unisph_scene::START_OVERLAP, &[]);
    assert!(
        !again.iter().any(|&o| o),
        "a second pass still finds overlaps"
    );
    let wendland = scene(
        &text
            .replace("KERNEL", r#", "kernel": "wendland_c2""#)
            .replace("BLOCK2", ""),
    );
    assert_eq!(wendland.summary.left_out, 0);
    assert_eq!(wendland.summary.fluid_particles, 1000);
}

#[test]
fn dfsph_wendland_column_stays_bounded() {
    wendland_column_stays_bounded(METHODS[0]);
}

#[test]
fn iisph_wendland_column_stays_bounded() {
    wendland_column_stays_bounded(METHODS[1]);
}

/// A box of inviscid water at rest, 0.1 × 0.1 m at d = 5 mm (20 × 20 particles, 4 deep,
/// periodic in z), at the default time step for 0.3 s: the largest kinetic energy over its
/// potential energy m g H/2 (the lattice compacts a little under gravity).
fn resting_box_energy(method: &str) -> f64 {
    let text = r#"{
  "simulation": { "particle_radius": 0.0025, "end_time": 1, "pressure": { "method": "METHOD" },
    "periodic": { "z": [0, 0.02] } },
  "materials": { "water": { "density": 1000 } },
  "objects": [
    { "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.1, 0.1, 0.02] },
    { "type": "wall_block", "min": [-0.015, -0.015, 0], "max": [0.115, 0, 0.02] },
    { "type": "wall_block", "min": [-0.015, 0, 0], "max": [0, 0.15, 0.02] },
    { "type": "wall_block", "min": [0.1, 0, 0], "max": [0.115, 0.15, 0.02] }
  ]
}"#;
    let mut b = scene(&text.replace("METHOD", method));
    let w = &mut b.world;
    let p = &w.particles;
    let mass: f64 = p.mass.iter().map(|&m| m as f64).sum();
    let potential = mass * 9.81 * 0.05;
    let mut worst: f64 = 0.0;
    while w.time < 0.3 - 1e-9 {
        w.step(1.0).unwrap_or_else(|e| panic!("{e}"));
        let p = &w.particles;
        let kinetic: f64 = (0..p.len())
            .map(|i| 0.5 * (p.mass[i] * p.v[i].length_squared()) as f64)
            .sum();
        worst = worst.max(kinetic / potential);
    }
    eprintln!(
        "{method}: largest kinetic energy {worst:.2e} of the potential, last step {:.2e} s ({})",
        w.last_dt, w.last_limit_reason
    );
    worst
}

/// At d = 5 mm the default largest step, 5 ms, lets gravity compress the fluid by 5 % of a
/// spacing per step, and this box blew up (DFSPH: 7 m/s at 0.15 s, 4.4× the potential energy).
/// The implicit solves bound Δt by 0.12 √(d/|g|) (`pressure::gravity_limit`); with it the box
/// keeps below 0.2 % of its potential energy. Bound 1 %.
#[test]
fn a_resting_box_of_inviscid_water_does_not_blow_up_at_the_default_step() {
    for method in METHODS {
        let energy = resting_box_energy(method);
        assert!(
            energy < 0.01,
            "{method}: kinetic energy {energy:e} of the potential"
        );
    }
}

#[test]
fn dfsph_water_column_is_hydrostatic() {
    hydrostatic(METHODS[0]);
}

#[test]
fn iisph_water_column_is_hydrostatic() {
    hydrostatic(METHODS[1]);
}

/// Martin & Moyce 1952, n² = 2 (column width a, height 2a): surge front Z = z/a against
/// T = t √(2g/a) (METHODS.md §6, Tables 2/6).
const MARTIN_MOYCE: [(f64, f64); 15] = [
    (0.41, 1.11),
    (0.84, 1.22),
    (1.19, 1.44),
    (1.43, 1.67),
    (1.63, 1.89),
    (1.83, 2.11),
    (1.98, 2.33),
    (2.20, 2.56),
    (2.32, 2.78),
    (2.51, 3.00),
    (2.65, 3.22),
    (2.83, 3.44),
    (2.98, 3.67),
    (3.11, 3.89),
    (3.33, 4.11),
];

/// A column a = 0.2 m wide, 2a high, 0.1 m deep, against the back wall of a 1.2 m tank;
/// d = 1 cm (8000 particles). The walls are no-slip, as the experiment's: with free-slip walls
/// the front runs 13–18 % ahead of Martin & Moyce; with wall viscosity 0.001 / 0.01 / 0.05 m²/s
/// the worst deviation is 12.8 / 8.6 / 8.4 %, i.e. it saturates once the wall layer sticks.
fn dam_break(method: &str) -> String {
    format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.005, "end_time": 0.35, "pressure": {{ "method": "{method}", "max_iterations": 1000 }} }},
  "materials": {{ "water": {{ "density": 1000,
      "viscosity": {{ "method": "standard", "dynamic_viscosity": 0.01, "boundary_viscosity": 10 }} }} }},
  "objects": [
    {{ "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.2, 0.4, 0.1] }},
    {{ "type": "box_container", "min": [0, 0, 0], "max": [1.2, 0.6, 0.1] }}
  ]
}}"#
    )
}

fn surge_front(method: &str) {
    let mut b = scene(&dam_break(method));
    let w = &mut b.world;
    let (a, g) = (0.2f64, 9.81f64);
    let t_of = |tt: f64| tt / (2.0 * g / a).sqrt();
    let mut watch = Watch::default();
    let mut worst: f64 = 0.0;
    for &(tt, z_ref) in MARTIN_MOYCE.iter().filter(|(tt, _)| *tt <= 3.0) {
        run_until(w, t_of(tt), &mut watch);
        // The front: the farthest particle along the floor.
        let z = w.particles.x.iter().map(|x| x.x).fold(0.0, Real::max) as f64 / a;
        let err = (z - z_ref) / z_ref;
        eprintln!(
            "{method} T = {tt:.2}: Z = {z:.3} (Martin & Moyce {z_ref:.2}, {:+.1} %)",
            100.0 * err
        );
        worst = worst.max(err.abs());
    }
    eprintln!("{method}: worst {:.1} %, {watch:?}", 100.0 * worst);
    // Surge front within 10 % of Martin & Moyce 1952 for T ≤ 3 (issue #3).
    assert!(worst < 0.10, "{method}: worst front deviation {worst}");
}

#[test]
fn dfsph_dam_break_front_follows_martin_moyce() {
    surge_front(METHODS[0]);
}

// The papers' Jacobi solver, kept by name beside the default CG (issue #19), on the same dam
// break: the method block gains `"solver": "jacobi"`.
#[test]
fn dfsph_jacobi_dam_break_front_follows_martin_moyce() {
    surge_front(JACOBI_DFSPH);
}

#[test]
fn iisph_dam_break_front_follows_martin_moyce() {
    surge_front(METHODS[1]);
}

/// Heavy (3000 kg/m³) fluid beside light (1000 kg/m³) fluid in a 0.4 × 0.4 × 0.1 m box, each
/// 0.2 m wide and 0.2 m high: a lock exchange. The heavy fluid slumps under the light one.
fn two_fluids(method: &str) -> String {
    format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.005, "end_time": 3.0, "pressure": {{ "method": "{method}", "max_iterations": 1000 }} }},
  "materials": {{
    "light": {{ "density": 1000,
      "viscosity": {{ "method": "standard", "dynamic_viscosity": 2, "boundary_viscosity": 2 }} }},
    "heavy": {{ "density": 3000,
      "viscosity": {{ "method": "standard", "dynamic_viscosity": 6, "boundary_viscosity": 6 }} }} }},
  "objects": [
    {{ "type": "fluid_block", "material": "heavy", "min": [0, 0, 0], "max": [0.2, 0.2, 0.1] }},
    {{ "type": "fluid_block", "material": "light", "min": [0.2, 0, 0], "max": [0.4, 0.2, 0.1] }},
    {{ "type": "box_container", "min": [0, 0, 0], "max": [0.4, 0.4, 0.1] }}
  ]
}}"#
    )
}

fn layering(method: &str) {
    let mut b = scene(&two_fluids(method));
    let w = &mut b.world;
    let heavy = w.materials.iter().position(|m| m.name == "heavy").unwrap() as u16;
    let mut watch = Watch::default();
    run_until(w, 3.0, &mut watch);
    let p = &w.particles;
    // Equal volumes: the interface lies at half the total depth, y = 0.1 m. Layered with the
    // heavier below: at least 90 % of the heavy particles below y = 0.1 m + d and at least 90 %
    // of the light ones above y = 0.1 m − d.
    let d = 0.01;
    let (mut heavy_below, mut n_heavy, mut light_above, mut n_light) = (0, 0, 0, 0);
    for i in 0..p.len() {
        if p.material[i] == heavy {
            n_heavy += 1;
            heavy_below += (p.x[i].y < 0.1 + d) as usize;
        } else {
            n_light += 1;
            light_above += (p.x[i].y > 0.1 - d) as usize;
        }
    }
    let (fh, fl) = (
        heavy_below as f64 / n_heavy as f64,
        light_above as f64 / n_light as f64,
    );
    let vmean = p.v.iter().map(|v| v.length()).sum::<Real>() / p.len() as Real;
    eprintln!(
        "{method}: heavy below {:.1} %, light above {:.1} %, mean speed {vmean:.4} m/s, {watch:?}",
        100.0 * fh,
        100.0 * fl
    );
    assert!(fh > 0.9 && fl > 0.9, "{method}: not layered ({fh}, {fl})");
    // Stable: after 3 s the layers are nearly at rest, mean speed below 2 % of the slumping
    // speed √(g' H), g' = g (ρ_h − ρ_l)/ρ_h, H = 0.2 m, ≈ 1.1 m/s.
    assert!(vmean < 0.02 * 1.1, "{method}: mean speed {vmean}");
}

#[test]
fn dfsph_two_fluids_layer_heavy_below() {
    layering(METHODS[0]);
}

#[test]
fn iisph_two_fluids_layer_heavy_below() {
    layering(METHODS[1]);
}
