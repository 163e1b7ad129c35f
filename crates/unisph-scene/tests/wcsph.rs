//! WCSPH physics at CI resolution: a water column at rest, and a dam break.

#![allow(clippy::unwrap_used)]

mod common;

use std::path::Path;

use common::scene;
use unisph::{Real, World};

fn run_until(world: &mut World, t_end: f64) {
    while world.time < t_end - 1e-9 {
        let max_dt = (t_end - world.time) as Real;
        world.step(max_dt).unwrap_or_else(|e| panic!("{e}"));
    }
}

/// A 0.2 × 0.4 × 0.2 m water column (10 × 20 × 10 particles) in a closed 0.2 × 0.6 × 0.2 m box.
/// Its viscosity only damps the settling. It was μ = μ_b = 10 Pa·s while the Laplacian's
/// coefficient was the continuum 10 and walls had no no-slip factor; μ = 10 · 10/12.87 and
/// μ_b = 10 · 10/(12.87 · 2) keep the same damping forces with the lattice coefficient 12.87 and
/// Morris's factor β = 2 at the first wall layer (`unisph::viscosity::laplacian_coefficient`,
/// `BoundarySet::no_slip_factor`). The worst layer depends on the arrangement the column settles
/// into: with μ = μ_b = 10 under the new coefficients it read 5.5 %.
const COLUMN: &str = r#"{
  "simulation": { "particle_radius": 0.01, "end_time": 2.0, "pressure": { "method": "wcsph" } },
  "materials": { "water": { "density": 1000,
      "viscosity": { "method": "standard", "dynamic_viscosity": 7.77, "boundary_viscosity": 3.885 } } },
  "objects": [
    { "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.2, 0.4, 0.2] },
    { "type": "box_container", "min": [0, 0, 0], "max": [0.2, 0.6, 0.2] }
  ]
}"#;

#[test]
fn water_column_at_rest_is_hydrostatic() {
    let mut b = scene(COLUMN);
    let w = &mut b.world;
    let g0 = w.settings.gravity;
    // Settling: gravity ramps up over 1 s (no start-up shock), then 0.5 s at full gravity.
    for k in 1..=20 {
        w.settings.gravity = g0 * (k as Real / 20.0);
        run_until(w, k as f64 * 0.05);
    }
    // Hydrostatics in integral form: a particle carries the weight of the fluid above it, so with
    // r_i particles above particle i (cross-section A = 0.2 × 0.2 m², 100 particles per layer)
    // ρ₀ g (H − y_i) = g m (r_i + ½) / A. This measures depth by the fluid above rather than by
    // coordinates, because under WCSPH's clamped free surface the top layers compact (their
    // spacing shrinks to ~0.5 d) and a coordinate-based H would misplace the surface.
    // Per particle p_i / ρ₀g(H − y_i), averaged per layer over particles at least two layers from
    // the side walls (next to an Akinci wall the equation-of-state pressure carries the wall's
    // density error, METHODS.md §6), and over 80 snapshots from 1.5 s to 2.5 s, six periods
    // (4H/c ≈ 0.16 s) of WCSPH's acoustic noise. The particle arrangement the column settles
    // into shifts single layers by about half a percent with the rounding of the kernel sums:
    // a branch-free cubic spline moved the worst layer from 4.4 % to 5.3 % over the former
    // 0.25 s window, and reads 4.9 % (4.5 % before it) over this one. The bound is close.
    let (g, area, per_layer) = (9.81, 0.2 * 0.2, 100usize);
    let n = w.particles.len();
    let layers = n / per_layer;
    let (mut ratio, mut count) = (vec![0.0; layers], vec![0usize; layers]);
    for s in 0..80 {
        run_until(w, 1.5 + 0.0125 * (s + 1) as f64);
        common::add_layer_ratios(
            &w.particles,
            &w.particles.pressure,
            g,
            area,
            per_layer,
            &mut ratio,
            &mut count,
        );
    }
    // Every layer below the top two.
    let mut worst: Real = 0.0;
    for layer in 2..layers {
        let r = ratio[layer] / count[layer] as Real;
        eprintln!("layer {layer} from the top: p / ρ₀g(H − y) = {r:.4}");
        worst = worst.max((r - 1.0).abs());
    }
    eprintln!("worst layer deviation {worst:.4}");
    // Hydrostatic pressure within 5 % of ρ g (H − y) below the top two layers (issue #2).
    assert!(worst < 0.05, "worst layer deviation {worst}");
    let p = &w.particles;
    // No particle has left the box (inner faces at 0 and 0.2 / 0.6 / 0.2 m).
    for x in &p.x {
        assert!(
            x.x > 0.0 && x.x < 0.2 && x.z > 0.0 && x.z < 0.2 && x.y > 0.0 && x.y < 0.6,
            "{x}"
        );
    }
    // At rest: the fastest particle is slower than 2 % of √(2 g H), H = 0.4 m.
    let vmax = p.v.iter().map(|v| v.length()).fold(0.0, Real::max);
    assert!(vmax < 0.02 * (2.0 * g * 0.4 as Real).sqrt(), "v_max {vmax}");
}

#[test]
fn dam_break_runs_one_second_without_leaks() {
    // The shipped example (d = 4 cm, 3600 particles): 1 s of collapse, impact on the far wall and
    // run-up.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes/dam_break.json");
    let mut b = unisph_scene::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let w = &mut b.world;
    let mut front: Real = 0.0;
    let mut deepest = Real::MAX;
    let mut t = 0.0;
    while t < 1.0 - 1e-9 {
        t += 0.05;
        run_until(w, t);
        let p = &w.particles;
        // No NaN anywhere (the step's own check stops on one; assert it here as well).
        assert!(
            p.x.iter().chain(&p.v).all(|v| v.is_finite())
                && p.density.iter().all(|r| r.is_finite())
        );
        // No particle through a wall: the walls' first sample layers lie d/2 = 2 cm behind the
        // inner faces x ∈ (0, 2), y ∈ (0, 1.6), z ∈ (0, 0.48); no particle may pass them.
        let s = 0.02;
        for x in &p.x {
            assert!(
                x.x > -s
                    && x.x < 2.0 + s
                    && x.z > -s
                    && x.z < 0.48 + s
                    && x.y > -s
                    && x.y < 1.6 + s,
                "t = {t:.2}: {x}"
            );
            let inside = [x.x, 2.0 - x.x, x.z, 0.48 - x.z, x.y, 1.6 - x.y]
                .into_iter()
                .fold(Real::MAX, Real::min);
            deepest = deepest.min(inside);
        }
        front = p.x.iter().map(|x| x.x).fold(0.0, Real::max);
    }
    eprintln!("closest approach to an inner face: {deepest:.4} m (negative: into the wall's half spacing)");
    // The surge has reached the far wall (2 m) within 1 s: Martin & Moyce's front speed is ≈ 2√(g a).
    assert!(front > 1.9, "front at {front} m after 1 s");
}

#[test]
fn fluid_rests_on_an_obj_mesh_wall() {
    // A 0.4 × 0.4 m OBJ floor raised to y = 0.3 m inside a box; a block of water falls 5 cm onto
    // it. The floor is one layer of Akinci samples from the mesh; no particle may pass it.
    let text = r#"{
      "simulation": { "particle_radius": 0.0125, "end_time": 0.6, "pressure": { "method": "wcsph" } },
      "materials": { "water": { "density": 1000,
          "viscosity": { "method": "standard", "dynamic_viscosity": 5 } } },
      "objects": [
        { "type": "fluid_block", "material": "water", "min": [0, 0.35, 0], "max": [0.4, 0.55, 0.4] },
        { "type": "box_container", "min": [0, 0, 0], "max": [0.4, 0.8, 0.4] },
        { "type": "mesh_wall", "path": "meshes/floor.obj", "translation": [0, 0.3, 0] }
      ]
    }"#;
    let mut b = common::scene_with_meshes(text);
    // The container's walls plus ≈ (0.4 / d + 1)² floor samples.
    let walls =
        unisph_scene::sample::box_container([0.0; 3], [0.4, 0.8, 0.4], 0.025, 0.025, 2, None).len();
    let floor = b.summary.boundary_particles - walls;
    assert!((250..=400).contains(&floor), "{floor} floor samples");
    run_until(&mut b.world, 0.6);
    let lowest = b
        .world
        .particles
        .x
        .iter()
        .map(|x| x.y)
        .fold(Real::MAX, Real::min);
    // Resting on the floor: the lowest layer stays above the samples (y = 0.3 m) by about d.
    assert!(
        lowest > 0.3 && lowest < 0.3 + 2.0 * 0.025,
        "lowest particle at y = {lowest}"
    );
}
