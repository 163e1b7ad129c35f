//! Channel flows between two plates, periodic along the flow (METHODS.md §7, viscosity
//! validation): Poiseuille flow driven by a body force and Couette flow driven by the top plate,
//! against their analytic steady profiles.

#![allow(clippy::unwrap_used)]

mod common;

use unisph::{Real, World};

/// Plate gap L (m), spacing d (m): 20 particle layers across.
const GAP: f64 = 0.02;
const D: f64 = 0.001;
/// Dynamic viscosity (Pa·s) at ρ₀ = 1000 kg/m³: ν = 0.01 m²/s, so the slowest transient,
/// e^(−π² ν t / L²), decays with τ = 4.1 ms.
const MU: f64 = 10.0;

/// Fluid filling the gap between plates at y = 0 and y = L, three wall layers each, periodic in
/// x (6 d) and z (4 d = twice the support radius). `viscosity` is the material's viscosity block
/// (with `{mu}` for μ), `gravity` drives the flow, the top plate slides at `top` m/s along x.
fn channel(viscosity: &str, gravity: f64, top: f64) -> World {
    let (lx, lz) = (6.0 * D, 4.0 * D);
    let viscosity = viscosity.replace("{mu}", &MU.to_string());
    common::scene(&format!(
        r#"{{
  "simulation": {{
    "particle_radius": {r}, "end_time": 1, "gravity": [{gravity}, 0, 0],
    "pressure": {{ "method": "dfsph" }},
    "periodic": {{ "x": [0, {lx}], "z": [0, {lz}] }}
  }},
  "materials": {{ "oil": {{ "density": 1000, "viscosity": {viscosity} }} }},
  "objects": [
    {{ "type": "fluid_block", "material": "oil", "min": [0, 0, 0], "max": [{lx}, {GAP}, {lz}] }},
    {{ "type": "wall_block", "min": [0, {b0}, 0], "max": [{lx}, 0, {lz}] }},
    {{ "type": "wall_block", "min": [0, {GAP}, 0], "max": [{lx}, {t1}, {lz}], "velocity": [{top}, 0, 0] }}
  ]
}}"#,
        r = D / 2.0,
        b0 = -3.0 * D,
        t1 = GAP + 3.0 * D,
    ))
    .world
}

/// Run to `t` and return the mean x-velocity of each of the 20 layers, bottom first, with the
/// layers' heights.
fn profile_at(w: &mut World, t: f64) -> Vec<(Real, Real)> {
    while w.time < t - 1e-9 {
        w.step((t - w.time) as Real)
            .unwrap_or_else(|e| panic!("{e}"));
    }
    let layers = (GAP / D).round() as usize;
    let mut sum = vec![(0.0f64, 0usize); layers];
    for (x, v) in w.particles.x.iter().zip(&w.particles.v) {
        let k = ((x.y as f64 / D).floor() as usize).min(layers - 1);
        sum[k].0 += v.x as f64;
        sum[k].1 += 1;
    }
    sum.iter()
        .enumerate()
        .map(|(k, &(u, n))| (((k as f64 + 0.5) * D) as Real, (u / n as f64) as Real))
        .collect()
}

/// The profile averaged over 100 snapshots in 0.2–1.2 s, and the largest L2 error of a single
/// snapshot. Layers slide past each other in a shear flow, and the viscous sum between two layers
/// varies by ±5 % with their offset (aligned or half a spacing apart); over 1 s the layers next to
/// the walls, the slowest, slide past each other by about a spacing.
fn steady_profile(w: &mut World, exact: impl Fn(f64) -> f64) -> (Vec<(Real, Real)>, f64) {
    let mut mean = vec![0.0f64; (GAP / D).round() as usize];
    let mut worst = 0.0f64;
    let snapshots = 100;
    for s in 1..=snapshots {
        let p = profile_at(w, 0.2 + s as f64 * 0.01);
        worst = worst.max(l2_error(&p, &exact));
        for (m, &(_, u)) in mean.iter_mut().zip(&p) {
            *m += u as f64 / snapshots as f64;
        }
    }
    let profile = mean
        .iter()
        .enumerate()
        .map(|(k, &u)| (((k as f64 + 0.5) * D) as Real, u as Real))
        .collect();
    (profile, worst)
}

/// ‖u − u_exact‖₂ / ‖u_exact‖₂ over the layers.
fn l2_error(profile: &[(Real, Real)], exact: impl Fn(f64) -> f64) -> f64 {
    let (mut e, mut n) = (0.0, 0.0);
    for &(y, u) in profile {
        let ue = exact(y as f64);
        e += (u as f64 - ue).powi(2);
        n += ue * ue;
    }
    (e / n).sqrt()
}

fn print(name: &str, profile: &[(Real, Real)], exact: impl Fn(f64) -> f64) {
    for (k, &(y, u)) in profile.iter().enumerate() {
        println!(
            "{name} layer {k:2}: y = {:.5} m, u = {:.5e}, exact {:.5e}",
            y,
            u,
            exact(y as f64)
        );
    }
}

/// Poiseuille: u(y) = F y (L − y) / (2ν), u_max = F L²/(8ν) = 0.01 m/s at F = 2 m/s². Returns
/// the L2 error of the time-averaged profile.
fn poiseuille(viscosity: &str, name: &str) -> f64 {
    let f = 2.0;
    let nu = MU / 1000.0;
    let exact = |y: f64| f * y * (GAP - y) / (2.0 * nu);
    let mut w = channel(viscosity, f, 0.0);
    // From 0.2 s (50 τ) the start-up transient is gone.
    let (profile, worst) = steady_profile(&mut w, exact);
    print(name, &profile, exact);
    let e = l2_error(&profile, exact);
    println!(
        "{name} Poiseuille: L2 error {:.3} % (time-averaged), worst snapshot {:.3} %, {} steps",
        100.0 * e,
        100.0 * worst,
        w.steps
    );
    e
}

/// Couette: u(y) = U y / L with the top plate at U = 0.01 m/s.
fn couette(viscosity: &str, name: &str) -> f64 {
    let u_top = 0.01;
    let exact = |y: f64| u_top * y / GAP;
    let mut w = channel(viscosity, 0.0, u_top);
    let (profile, worst) = steady_profile(&mut w, exact);
    print(name, &profile, exact);
    let e = l2_error(&profile, exact);
    println!(
        "{name} Couette: L2 error {:.3} % (time-averaged), worst snapshot {:.3} %, {} steps",
        100.0 * e,
        100.0 * worst,
        w.steps
    );
    e
}

const WEILER: &str = r#"{ "method": "weiler2018", "dynamic_viscosity": {mu}, "boundary_viscosity": {mu}, "tolerance": 1e-6, "max_iterations": 500 }"#;

#[test]
fn weiler2018_poiseuille_profile_is_the_parabola_within_3_percent() {
    let e = poiseuille(WEILER, "weiler2018");
    assert!(e < 0.03, "L2 error {e}");
}

#[test]
fn weiler2018_couette_profile_is_linear_within_3_percent() {
    let e = couette(WEILER, "weiler2018");
    assert!(e < 0.03, "L2 error {e}");
}

const TAKAHASHI: &str = r#"{ "method": "takahashi2015", "dynamic_viscosity": {mu}, "tolerance": 1e-6, "max_iterations": 500 }"#;

#[test]
fn takahashi2015_poiseuille_profile_is_the_parabola_within_5_percent() {
    let e = poiseuille(TAKAHASHI, "takahashi2015");
    assert!(e < 0.05, "L2 error {e}");
}

#[test]
fn takahashi2015_couette_profile_is_linear_within_3_percent() {
    let e = couette(TAKAHASHI, "takahashi2015");
    assert!(e < 0.03, "L2 error {e}");
}

/// Peer 2015 at ξ = 0.1: it has no viscosity coefficient (its parameter is a fraction of shear
/// removed per step), so there is no parabola to compare with. Between moving plates it settles
/// into an S-shaped profile, 12 % (L2) from the linear one, which the closing note of issue 6
/// records rather than a test.
const PEER: &str =
    r#"{ "method": "peer2015", "shear_reduction": 0.1, "tolerance": 1e-6, "max_iterations": 500 }"#;

#[test]
fn peer2015_drives_a_plug_not_a_parabola_in_a_channel() {
    // The continuum analysis in `unisph::viscosity::peer2015`: the filter damps every
    // non-harmonic part of the velocity by the same factor per step, so a body force is held back
    // at the walls only and the interior moves as a plug. A parabola has u_max / u_mean = 1.5.
    let f = 2.0;
    let mut w = channel(PEER, f, 0.0);
    let (profile, _) = steady_profile(&mut w, |_| 1.0);
    print("peer2015", &profile, |y| {
        f * y * (GAP - y) / (2.0 * MU / 1000.0)
    });
    let mean = profile.iter().map(|p| p.1 as f64).sum::<f64>() / profile.len() as f64;
    let max = profile.iter().map(|p| p.1 as f64).fold(0.0, f64::max);
    println!(
        "peer2015 channel: u_max / u_mean = {:.3}, mean {mean:.3e} m/s, {} steps",
        max / mean,
        w.steps
    );
    assert!(
        mean > 0.0 && max / mean < 1.2,
        "u_max / u_mean = {}",
        max / mean
    );
}

#[test]
fn periodic_implicit_runs_do_not_depend_on_the_thread_count() {
    // 40 steps of each implicit method in the sheared, periodic channel (images across both
    // periodic axes, moving wall, CG solves): positions and velocities identical on 1 and 3
    // threads.
    for (name, viscosity) in [
        ("weiler2018", WEILER),
        ("takahashi2015", TAKAHASHI),
        ("peer2015", PEER),
    ] {
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    let mut w = channel(viscosity, 2.0, 0.01);
                    for _ in 0..40 {
                        w.step(0.005).unwrap_or_else(|e| panic!("{e}"));
                    }
                    (w.particles.x.clone(), w.particles.v.clone())
                })
        };
        assert!(
            run(1) == run(3),
            "{name}: results differ between 1 and 3 threads"
        );
    }
}
