//! Viscosity at CI resolution: implicit (Weiler 2018) against explicit, at rest and slumping.

#![allow(clippy::unwrap_used)]

mod common;

use unisph::{Real, World};

fn run_until(w: &mut World, t: f64, mut each: impl FnMut(&World)) {
    while w.time < t - 1e-9 {
        w.step((t - w.time) as Real)
            .unwrap_or_else(|e| panic!("{e}"));
        each(w);
    }
}

/// A 0.12 m cube of fluid (d = 1.5 cm, 8³ particles) of density 1000 kg/m³ and viscosity
/// `viscosity` in a box 0.12 m deep and `width` m wide along x, under DFSPH.
fn block(viscosity: &str, width: Real) -> World {
    common::scene(&format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.0075, "end_time": 1, "pressure": {{ "method": "dfsph" }} }},
  "materials": {{ "honey": {{ "density": 1000, "viscosity": {viscosity} }} }},
  "objects": [
    {{ "type": "fluid_block", "material": "honey", "min": [0, 0, 0], "max": [0.12, 0.12, 0.12] }},
    {{ "type": "box_container", "min": [0, 0, 0], "max": [{width}, 0.3, 0.12] }}
  ]
}}"#
    ))
    .world
}

/// The block free to slump along x in a 0.4 m box.
fn slump(viscosity: &str) -> World {
    block(viscosity, 0.4)
}

/// Mean height and largest x of the particles (m).
fn shape(w: &World) -> (Real, Real) {
    let x = &w.particles.x;
    let mean = x.iter().map(|p| p.y).sum::<Real>() / x.len() as Real;
    (
        mean,
        x.iter().map(|p| p.x).fold(Real::NEG_INFINITY, Real::max),
    )
}

const WEILER: &str =
    r#"{ "method": "weiler2018", "dynamic_viscosity": 1000, "boundary_viscosity": 1000 }"#;

/// Run an implicit method on the slumping block for 1 s at whatever step the pressure solver
/// takes; every solve converges, nothing moves faster than 0.1 m/s, and the block sags but its
/// mean height stays above `min_height` and its front behind `max_front` (m; water reaches the
/// far wall at 0.4 m). Returns the mean step.
fn implicit_is_stable(viscosity: &str, name: &str, min_height: Real, max_front: Real) -> Real {
    let mut w = slump(viscosity);
    let start = shape(&w);
    let (mut steps, mut fastest, mut iterations) = (0u32, 0.0 as Real, 0u32);
    run_until(&mut w, 1.0, |w| {
        steps += 1;
        fastest = fastest.max(w.last_v_max);
        let r = w
            .stats
            .solve("viscosity")
            .expect("a viscosity solve every step");
        assert!(r.converged, "{name} step {}: {r:?}", w.steps);
        iterations += r.iterations;
    });
    let end = shape(&w);
    let implicit_step = 1.0 / steps as Real;
    println!(
        "{name}: {steps} steps (mean {implicit_step:.2e} s), {:.1} CG iterations a step, fastest {fastest:.4} m/s, mean height {:.4} -> {:.4} m, front {:.4} -> {:.4} m",
        iterations as Real / steps as Real,
        start.0,
        end.0,
        start.1,
        end.1
    );
    // Stable and at rest after the slump (free fall from the start's compression is ~0.1 m/s at
    // most), with the block sagging but not spreading like water.
    assert!(fastest < 0.1, "{name}: fastest {fastest} m/s");
    assert!(
        end.0 > min_height && end.0 <= start.0 + 1e-4,
        "{name}: mean height {} m",
        end.0
    );
    assert!(end.1 < max_front, "{name}: front at {} m", end.1);
    implicit_step
}

const TAKAHASHI: &str = r#"{ "method": "takahashi2015", "dynamic_viscosity": 1000 }"#;
/// Peer 2015 has no viscosity in Pa·s: ξ = 1 removes all the shear it measures each step. It is
/// still far from 10³ Pa·s: in 1 s the block slumps to a mean height of 0.045 m and a front at
/// 0.17 m (0.057 and 0.118 m under Weiler 2018).
const PEER: &str = r#"{ "method": "peer2015", "shear_reduction": 1 }"#;

#[test]
fn takahashi2015_and_peer2015_are_stable_at_the_pressure_step() {
    implicit_is_stable(TAKAHASHI, "takahashi2015", 0.05, 0.16);
    implicit_is_stable(PEER, "peer2015", 0.04, 0.25);
}

#[test]
fn implicit_viscosity_is_stable_at_the_pressure_step_where_explicit_needs_a_hundredth_of_it() {
    // μ = 10³ Pa·s (ν = 1 m²/s). Weiler 2018 for 1 s at whatever step the pressure solver takes.
    let implicit_step = implicit_is_stable(WEILER, "weiler2018", 0.05, 0.16);

    // The explicit standard Laplacian at the same ν: its own limit 0.125 (h/2)²/ν sets the step,
    // and it is stable there (over 0.02 s).
    let standard =
        r#"{ "method": "standard", "dynamic_viscosity": 1000, "boundary_viscosity": 1000 }"#;
    let mut e = slump(standard);
    let mut limit = Real::INFINITY;
    let mut fastest_explicit: Real = 0.0;
    run_until(&mut e, 0.02, |e| {
        if e.last_limit_reason == "explicit viscosity" {
            limit = limit.min(e.last_limit);
        }
        fastest_explicit = fastest_explicit.max(e.last_v_max);
    });
    println!(
        "explicit: limit {limit:.3e} s, {:.0}x below the implicit step; fastest {fastest_explicit:.3} m/s (the start-up), {:.4} m/s at 0.02 s",
        implicit_step / limit,
        e.last_v_max
    );
    assert!(
        implicit_step >= 100.0 * limit,
        "implicit {implicit_step} s, explicit {limit} s"
    );
    assert!(e.last_v_max < 0.05, "explicit at {} m/s", e.last_v_max);
}

#[test]
fn a_viscous_fluid_at_rest_stays_at_rest() {
    // The same block filling the bottom of a box as wide as itself, μ = 10³ Pa·s, left to
    // settle for 0.5 s; over the next 0.5 s no particle moves faster than 1 % of the CFL
    // velocity λ d / Δt_max = 0.4 · 0.015 / 0.005 = 1.2 m/s. Each implicit method.
    for (name, viscosity) in [
        ("weiler2018", WEILER),
        ("takahashi2015", TAKAHASHI),
        ("peer2015", PEER),
    ] {
        let mut w = block(viscosity, 0.12);
        run_until(&mut w, 0.5, |_| {});
        let mut fastest: Real = 0.0;
        run_until(&mut w, 1.0, |w| fastest = fastest.max(w.last_v_max));
        let cfl_speed = 0.4 * 0.015 / 0.005;
        println!(
            "{name} at rest: fastest {fastest:.2e} m/s, {:.3} % of the CFL velocity",
            100.0 * fastest / cfl_speed
        );
        assert!(fastest < 0.01 * cfl_speed, "{name}: fastest {fastest} m/s");
    }
}
