//! Plastic solids (METHODS.md §9.2): von Mises plasticity inside the Peer 2018 solve, checked
//! against the closed forms of a bar in tension, at CI resolution.

mod common;

use unisph::elasticity::ElasticSolids;
use unisph::{Mat3, Quat, Real, Vec3, World};

/// Step to time `t` (s), calling `before` ahead of every step and `after` after it.
fn run_until(
    w: &mut World,
    t: f64,
    mut before: impl FnMut(&mut World),
    mut after: impl FnMut(&World),
) {
    while w.time < t - 1e-6 {
        before(w);
        w.step((t - w.time) as Real)
            .unwrap_or_else(|e| panic!("{e}"));
        after(w);
    }
}

/// Least-squares slope and intercept of y over x.
fn fit(points: &[(Real, Real)]) -> (Real, Real) {
    let n = points.len() as f64;
    let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for &(x, y) in points {
        let (x, y) = (x as f64, y as f64);
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
    }
    let slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
    (slope as Real, ((sy - slope * sx) / n) as Real)
}

/// A bar of `across` × `across` particles of spacing d = 1 cm, free over 0 < x < 0.32 m, clamped
/// over three layers at each end, in zero gravity: the left clamp by the scene, the right one
/// moved by the test.
fn bar(e: Real, yield_stress: Real, hardening: Real) -> World {
    let side = 0.01 * 8.0;
    common::scene(&format!(
        r#"{{
  "simulation": {{
    "particle_radius": 0.005, "end_time": 1, "gravity": [0, 0, 0],
    "time_step": {{ "max": 0.001 }}, "pressure": {{ "method": "dfsph" }}
  }},
  "materials": {{
    "metal": {{
      "density": 1000,
      "viscosity": {{ "method": "standard", "dynamic_viscosity": 10 }},
      "elasticity": {{ "method": "peer2018", "youngs_modulus": {e}, "poisson_ratio": 0.3 }},
      "plasticity": {{ "method": "von_mises", "yield_stress": {yield_stress}, "hardening": {hardening} }}
    }}
  }},
  "objects": [
    {{ "type": "elastic_block", "material": "metal", "min": [-0.03, 0, 0], "max": [0.35, {side}, {side}],
       "fixed": {{ "min": [-1, -1, -1], "max": [0, 1, 1] }} }}
  ]
}}"#
    ))
    .world
}

#[test]
fn a_bar_pulled_past_yield_and_let_go_follows_the_hardening_loop() {
    let (e, sy, h, length) = (1e6, 1e4, 1e5, 0.32);
    let mut w = bar(e, sy, h);
    // The right clamp: its solids are held and moved with the end displacement u(t).
    let moving: Vec<usize> = (0..w.solids.len())
        .filter(|&s| w.solids.rest_x[s].x > length)
        .collect();
    for &s in &moving {
        w.solids.fixed[s] = true;
    }
    // Gauge: the material planes at x = L/4 and 3L/4; the stress is the mean over the solids
    // between them.
    let d = w.spacing();
    let plane = |x: Real| -> Vec<usize> {
        (0..w.solids.len())
            .filter(|&s| (w.solids.rest_x[s].x - x).abs() < 0.5 * d)
            .collect()
    };
    let (left, right) = (plane(0.25 * length), plane(0.75 * length));
    let gauge: Vec<usize> = (0..w.solids.len())
        .filter(|&s| (0.25 * length..0.75 * length).contains(&w.solids.rest_x[s].x))
        .collect();
    let mean_x = |w: &World, set: &[usize]| -> Real {
        let inv = w.particles.index_of_id();
        set.iter()
            .map(|&s| w.particles.x[inv[w.solids.id[s] as usize] as usize].x)
            .sum::<Real>()
            / set.len() as Real
    };
    let gauge0 = mean_x(&w, &right) - mean_x(&w, &left);
    // Load to 3 % end strain over 0.6 s (yield strain 1 %), then back by 0.9 % of the length
    // over 0.3 s (σ_max/E ≈ 1.2 %: the stress falls to about a quarter of its peak, still in
    // tension): far slower than the 10 ms the elastic wave takes along the bar.
    let (t_load, t_unload, u_max, u_back) = (0.6, 0.9, 0.03 * length, 0.009 * length);
    let u = |t: f64| -> Real {
        if t <= t_load {
            u_max * (t / t_load) as Real
        } else {
            u_max - u_back * ((t - t_load) / (t_unload - t_load)).min(1.0) as Real
        }
    };
    let rest: Vec<Real> = moving.iter().map(|&s| w.solids.rest_x[s].x).collect();
    let (mut loading, mut unloading) = (Vec::new(), Vec::new());
    let strain = std::cell::Cell::new(0.0);
    run_until(
        &mut w,
        t_unload,
        |w| {
            strain.set((mean_x(w, &right) - mean_x(w, &left) - gauge0) / gauge0);
            let inv = w.particles.index_of_id();
            let shift = u(w.time);
            for (&s, &x0) in moving.iter().zip(&rest) {
                let i = inv[w.solids.id[s] as usize] as usize;
                w.particles.x[i].x = x0 + shift;
            }
        },
        |w| {
            let plastic = &w.stage::<ElasticSolids>().expect("elastic").plastic;
            let stress =
                gauge.iter().map(|&s| plastic[s].stress).sum::<Real>() / gauge.len() as Real;
            if w.time <= t_load + 1e-9 {
                loading.push((strain.get(), stress));
            } else {
                unloading.push((strain.get(), stress));
            }
        },
    );
    let yield_strain = sy / e;
    let e_t = e * h / (e + h);
    let (elastic, _) = fit(&loading
        .iter()
        .copied()
        .filter(|&(_, s)| (0.1 * sy..0.8 * sy).contains(&s))
        .collect::<Vec<_>>());
    let strain_max = loading.last().expect("loaded").0;
    let (hardening, _) = fit(&loading
        .iter()
        .copied()
        .filter(|&(x, _)| x > 1.5 * yield_strain)
        .collect::<Vec<_>>());
    // Unloading: past the first steps of the reversal, while the stress is well above zero.
    let stress_max = loading.last().expect("loaded").1;
    let back: Vec<_> = unloading
        .iter()
        .copied()
        .skip(10)
        .filter(|&(_, s)| s > 0.3 * stress_max)
        .collect();
    let (unload, intercept) = fit(&back);
    let residual = -intercept / unload;
    let expected_residual = strain_max - (sy + e_t * (strain_max - yield_strain)) / e;
    println!(
        "slopes: elastic {elastic:.4e} Pa (E {e:.4e}), hardening {hardening:.4e} Pa (E_t {e_t:.4e}), unloading {unload:.4e} Pa; \
         peak strain {strain_max:.5}, peak stress {stress_max:.1} Pa, residual strain {residual:.5} (expected {expected_residual:.5}); \
         {} loading and {} unloading points fitted",
        loading.len(),
        back.len()
    );
    // Each within 5 % (the issue's bound).
    assert!((elastic - e).abs() < 0.05 * e, "elastic slope {elastic}");
    assert!(
        (hardening - e_t).abs() < 0.05 * e_t,
        "hardening slope {hardening}"
    );
    assert!((unload - e).abs() < 0.05 * e, "unloading slope {unload}");
    assert!(
        (residual - expected_residual).abs() < 0.05 * expected_residual,
        "residual strain {residual} vs {expected_residual}"
    );
}

/// The cantilever of METHODS.md §8.1 (L = 1 m, 0.2 × 0.2 m, ρ = 1000, clamped over x < 0) at
/// particle radius `r`, Young's modulus `e`, perfectly plastic at `yield_stress`. Without
/// zero-energy-mode springs: they are elastic (METHODS.md §9.2, pitfall 5) and hold a plastic
/// hinge up (at the default α = 0.1 the 80 kPa beam at 8 across stalls at 1.9× the elastic sag).
fn plastic_cantilever(yield_stress: Real, r: Real, e: Real) -> World {
    let clamp = 8.0 * r;
    common::scene(&format!(
        r#"{{
  "simulation": {{
    "particle_radius": {r}, "end_time": 10, "time_step": {{ "max": 0.002 }},
    "pressure": {{ "method": "dfsph" }}
  }},
  "materials": {{
    "metal": {{
      "density": 1000,
      "viscosity": {{ "method": "standard", "dynamic_viscosity": 10 }},
      "elasticity": {{ "method": "peer2018", "youngs_modulus": {e}, "poisson_ratio": 0.33, "zero_energy_stiffness": 0 }},
      "plasticity": {{ "method": "von_mises", "yield_stress": {yield_stress} }}
    }}
  }},
  "objects": [
    {{ "type": "elastic_block", "material": "metal", "min": [-{clamp}, 0, 0], "max": [1, 0.2, 0.2],
       "fixed": {{ "min": [-1, -1, -1], "max": [0, 1, 1] }} }}
  ]
}}"#
    ))
    .world
}

/// What a plastic cantilever does under its own weight, brought on over three bending periods
/// (so the beam hardly swings past its equilibrium), held two periods and taken off again; then
/// relaxed to rest for two periods by kinetic damping (Cundall's dynamic relaxation: the velocities
/// are zeroed whenever the kinetic energy has passed a peak).
#[derive(Debug)]
struct Sag {
    /// Mean tip deflection over the last period of the hold, and its growth over that time (m).
    loaded: Real,
    creep: Real,
    /// Tip deflection at rest after the weight is gone: the permanent set (m).
    set: Real,
    /// Largest equivalent plastic strain.
    plastic: Real,
}

fn sag(yield_stress: Real, r: Real) -> Sag {
    let (g, e) = (9.81, 5e7);
    let mut w = plastic_cantilever(yield_stress, r, e);
    // First bending period 0.44 s at E = 5 MPa (METHODS.md §8.1), ∝ 1/√E.
    let period = 0.44 * (5e6 / e).sqrt() as f64;
    let (ramp, hold) = (3.0 * period, 2.0 * period);
    let unloaded = 2.0 * ramp + hold;
    let gravity = |t: f64| -> Real {
        let up = (t / ramp).min(1.0);
        let down = ((t - ramp - hold) / ramp).clamp(0.0, 1.0);
        g * (up - down) as Real
    };
    let mut window = Vec::new();
    let mut kinetic = 0.0;
    run_until(
        &mut w,
        unloaded + 2.0 * period,
        |w| {
            w.settings.gravity.y = -gravity(w.time);
            if w.time > unloaded {
                let p = &mut w.particles;
                let now: Real = p.v.iter().map(|v| v.length_squared()).sum();
                if now < kinetic {
                    p.v.iter_mut().for_each(|v| *v = unisph::Vec3::ZERO);
                    kinetic = 0.0;
                } else {
                    kinetic = now;
                }
            }
        },
        |w| {
            if (ramp + hold - period..=ramp + hold).contains(&w.time) {
                window.push(-common::tip(w, 1.0).0);
            }
        },
    );
    let plastic = w.stage::<ElasticSolids>().expect("elastic").plastic.iter();
    Sag {
        loaded: window.iter().sum::<Real>() / window.len() as Real,
        creep: window.last().expect("held") - window[0],
        set: -common::tip(&w, 1.0).0,
        plastic: plastic.map(|p| p.equivalent).fold(0.0, Real::max),
    }
}

#[test]
fn a_cantilever_stays_elastic_keeps_a_set_or_collapses_as_beam_theory_places_its_yield() {
    // Beam theory (METHODS.md §9.2): first yield at the root below 147 kPa, a plastic hinge
    // below 98 kPa. The discrete beam's outermost particles sit d/2 inside the surface, so its
    // first yield comes at 147 (1 − d/t) kPa: 118 kPa at 5 particles through the thickness,
    // 129 kPa at 8. The set at 120 kPa needs the 8; the other two cases are clear at 5.
    // E = 50 MPa (elastic tip deflection 7.4 mm, period 0.14 s): the stresses of this statically
    // determinate beam do not depend on E, and the run is ten times shorter than at 5 MPa.
    let elastic = sag(200e3, 0.02);
    println!("σ_Y = 200 kPa, 5 across: {elastic:?}");
    let set = sag(120e3, 0.0125);
    println!("σ_Y = 120 kPa, 8 across: {set:?}");
    let hinge = sag(80e3, 0.02);
    println!("σ_Y =  80 kPa, 5 across: {hinge:?}");
    // Above first yield: no plastic strain at all, and back to the rest shape to round-off.
    assert_eq!(elastic.plastic, 0.0);
    assert!(elastic.set.abs() < 1e-4 * elastic.loaded, "{elastic:?}");
    // Between: it yields, holds its load (the sag settles within 1 % over the last period and
    // stays within 20 % of the elastic one) and keeps a permanent set.
    assert!(set.plastic > 0.0, "{set:?}");
    assert!(set.creep.abs() < 0.01 * set.loaded, "{set:?}");
    assert!(set.loaded < 1.2 * elastic.loaded, "{set:?}");
    assert!(set.set > 5e-4 * set.loaded, "{set:?}");
    assert!(set.set > 100.0 * elastic.set.abs(), "{set:?} {elastic:?}");
    // Below the hinge: the beam sags past twice the elastic deflection and is still going, more
    // than 10 % a period at the end of the hold.
    assert!(hinge.loaded > 2.0 * elastic.loaded, "{hinge:?}");
    assert!(hinge.creep > 0.1 * hinge.loaded, "{hinge:?}");
}

/// A cube of edge 0.3 m at 10 particles across in zero gravity, E = 1 MPa, yield stress `sy`.
fn plastic_cube(sy: Real) -> World {
    common::scene(&format!(
        r#"{{
  "simulation": {{ "particle_radius": 0.015, "end_time": 3, "gravity": [0, 0, 0],
                  "pressure": {{ "method": "dfsph" }} }},
  "materials": {{
    "clay": {{ "density": 1000,
      "viscosity": {{ "method": "standard", "dynamic_viscosity": 1 }},
      "elasticity": {{ "method": "peer2018", "youngs_modulus": 1e6, "poisson_ratio": 0.3 }},
      "plasticity": {{ "method": "von_mises", "yield_stress": {sy} }} }}
  }},
  "objects": [
    {{ "type": "elastic_block", "material": "clay", "min": [0, 0, 0], "max": [0.3, 0.3, 0.3] }}
  ]
}}"#
    ))
    .world
}

/// The solids' current positions, in solid order.
fn shape(w: &World) -> Vec<Vec3> {
    let inv = w.particles.index_of_id();
    w.solids
        .id
        .iter()
        .map(|&id| w.particles.x[inv[id as usize] as usize])
        .collect()
}

/// Height of the body sampled at positions `x` with spacing `d`: the spread of its particles'
/// heights plus one spacing.
fn height(x: &[Vec3], d: Real) -> Real {
    let y = x.iter().map(|p| p.y);
    y.clone().fold(Real::MIN, Real::max) - y.fold(Real::MAX, Real::min) + d
}

/// Spin the body rigidly at `omega` (rad/s) about its centre of mass for `t` seconds: the
/// largest deviation from the best-fit rigid motion of its shape at the start, and whether any
/// particle yielded meanwhile.
fn spin(w: &mut World, omega: Vec3, t: f64) -> (Real, bool) {
    let start = shape(w);
    let c = start.iter().copied().sum::<Vec3>() / start.len() as Real;
    let inv = w.particles.index_of_id();
    for (s, &id) in w.solids.id.iter().enumerate() {
        w.particles.v[inv[id as usize] as usize] = omega.cross(start[s] - c);
    }
    let (mut q, mut worst, mut yielded) = (Quat::IDENTITY, 0.0 as Real, false);
    let end = w.time + t;
    run_until(
        w,
        end,
        |_| {},
        |w| {
            let (qn, dev, _) = common::rigid_fit(w, &start, q);
            q = qn;
            worst = worst.max(dev);
            let plastic = &w.stage::<ElasticSolids>().expect("elastic").plastic;
            yielded |= plastic.iter().any(|p| p.yielding);
        },
    );
    (worst, yielded)
}

#[test]
fn a_spinning_plastic_cube_keeps_its_shape_below_yield_and_its_set_after_yielding() {
    let (edge, omega) = (
        0.3,
        Vec3::new(1.0, 2.0, 0.5).normalize() * (2.0 * unisph::PI),
    );
    // Below yield (the spin's stress, about ρ ω² R² = 1 kPa, is a tenth of σ_Y): a rigid spin
    // within 1 % of the edge, as the elastic cube (the elasticity tests), no plastic strain.
    let mut w = plastic_cube(1e4);
    let (dev, yielded) = spin(&mut w, omega, 2.0);
    println!(
        "below yield: largest deviation {:.4} % of the edge",
        100.0 * dev / edge
    );
    assert!(dev < 0.01 * edge, "deviation {dev} m");
    assert!(!yielded);
    // Yielded: stretched by 25 % along x at constant volume in one go, it keeps most of that as
    // plastic strain (past the reset strain: its rest state is rebuilt on the way); settled,
    // then spun a turn about z, it must keep its new shape. Plastic
    // strain kept in world axes would turn the stretch with the spin, and the body would creep
    // back towards a stretch along world x.
    let mut w = plastic_cube(1e4);
    let c = Vec3::splat(0.15);
    let f = unisph::Mat3::from_diagonal(Vec3::new(
        1.25,
        1.0 / (1.25 as Real).sqrt(),
        1.0 / (1.25 as Real).sqrt(),
    ));
    let inv = w.particles.index_of_id();
    for (s, &id) in w.solids.id.iter().enumerate() {
        w.particles.x[inv[id as usize] as usize] = c + f * (w.solids.rest_x[s] - c);
    }
    let mut kinetic = 0.0;
    run_until(
        &mut w,
        0.3,
        |w| {
            let now: Real = w.particles.v.iter().map(|v| v.length_squared()).sum();
            if now < kinetic {
                w.particles.v.iter_mut().for_each(|v| *v = Vec3::ZERO);
                kinetic = 0.0;
            } else {
                kinetic = now;
            }
        },
        |_| {},
    );
    let settled = shape(&w);
    let extent = |axis: usize| {
        let v = settled.iter().map(|x| x[axis]);
        v.clone().fold(Real::MIN, Real::max) - v.fold(Real::MAX, Real::min)
    };
    let aspect = extent(0) / extent(1);
    let plastic = &w.stage::<ElasticSolids>().expect("elastic").plastic;
    let strain = plastic.iter().map(|p| p.equivalent).sum::<Real>() / plastic.len() as Real;
    let (dev, _) = spin(&mut w, Vec3::new(0.0, 0.0, 2.0 * unisph::PI), 1.0);
    println!(
        "yielded: settled aspect ratio {aspect:.3} (stretched: 1.25^1.5 = 1.40), mean plastic strain {strain:.3}; \
         spun a turn: largest deviation {:.4} % of the edge",
        100.0 * dev / edge
    );
    // The elastic part springs back (σ_Y/E = 1 %) and the pressure solve, which reads the
    // stretched lattice as 1.4 % denser, pushes some of the rest back: 1.32 is kept.
    assert!(aspect > 1.28, "aspect {aspect}: the stretch did not stay");
    assert!(dev < 0.01 * edge, "deviation {dev} m");
}

/// The dough ball of radius 0.1 m (d = 2 cm) the volume tests squash, not yet stepped.
fn dough_ball() -> World {
    common::scene_with_meshes(
        r#"{
  "simulation": { "particle_radius": 0.01, "end_time": 1.2, "time_step": { "max": 0.002 },
                  "pressure": { "method": "dfsph" } },
  "materials": {
    "dough": { "density": 1000,
      "viscosity": { "method": "standard", "dynamic_viscosity": 1 },
      "elasticity": { "method": "peer2018", "youngs_modulus": 1e5, "poisson_ratio": 0.3, "zero_energy_stiffness": 0.02 },
      "plasticity": { "method": "von_mises", "yield_stress": 1e3 } }
  },
  "objects": [
    { "type": "elastic_mesh", "material": "dough", "path": "meshes/sphere.obj", "scale": 0.1,
      "translation": [0.4, 0.105, 0.4] },
    { "type": "rigid_box", "min": [0.1, 0.215, 0.1], "max": [0.7, 0.255, 0.7], "density": 1000,
      "kinematic": true, "velocity": [0, -0.1, 0] },
    { "type": "box_container", "min": [0, 0, 0], "max": [0.8, 0.8, 0.8] }
  ]
}"#,
    )
    .world
}

#[test]
fn the_occupied_volume_reads_a_deformed_ball_to_within_a_percent() {
    // The measure of the squash test, on the start ball deformed by known maps: N d³ is its
    // volume (the sampled lattice), det F the change.
    let w = dough_ball();
    let (d, x0) = (w.spacing(), shape(&w));
    let v0 = x0.len() as f64 * (d as f64).powi(3);
    let c = x0.iter().copied().sum::<Vec3>() / x0.len() as Real;
    let flat = (2.0 as Real).sqrt();
    for (name, f, tolerance) in [
        ("as sampled", Mat3::IDENTITY, 0.005),
        (
            "grown by 9.27 %",
            Mat3::from_diagonal(Vec3::splat(1.03)),
            0.01,
        ),
        (
            "squashed to half its height",
            Mat3::from_diagonal(Vec3::new(flat, 0.5, flat)),
            0.015,
        ),
        (
            "sheared by 0.5",
            Mat3::from_cols(Vec3::X, Vec3::new(0.5, 1.0, 0.0), Vec3::Z),
            0.01,
        ),
    ] {
        let x: Vec<Vec3> = x0.iter().map(|p| c + f * (*p - c)).collect();
        let error = common::occupied_volume(&x, d) / (v0 * f.determinant() as f64) - 1.0;
        println!(
            "occupied volume of the ball {name}: {:+.2} %",
            100.0 * error
        );
        assert!(error.abs() < tolerance, "{name}: {error}");
    }
}

#[test]
fn a_dough_ball_squashed_to_half_its_height_keeps_its_volume_within_2_percent() {
    // The ball on the floor, squashed by a lid that comes down at 0.1 m/s (a hundredth of the
    // elastic wave speed) to 0.095 m above the floor.
    let mut w = dough_ball();
    let d = w.spacing();
    let original = shape(&w);
    let height = |x: &[Vec3]| height(x, d);
    let h0 = height(&original);
    let v0 = common::occupied_volume(&original, d);
    let mut rebuilt = 0;
    let mut pairs = w.solids.neighbors.indices.len();
    run_until(
        &mut w,
        1.2,
        |_| {},
        |w| {
            let now = w.solids.neighbors.indices.len();
            rebuilt += (now != pairs) as u32;
            pairs = now;
        },
    );
    let end = shape(&w);
    let (h, v) = (height(&end), common::occupied_volume(&end, d));
    let plastic = &w.stage::<ElasticSolids>().expect("elastic").plastic;
    let strain = plastic.iter().map(|p| p.equivalent).fold(0.0, Real::max);
    println!(
        "dough ball: height {h0:.3} → {h:.3} m ({:.1} %), volume {:+.2} % (occupied volume), largest plastic strain {strain:.2}, rest state rebuilt {rebuilt} times",
        100.0 * h / h0,
        100.0 * (v / v0 - 1.0)
    );
    assert!(h < 0.55 * h0, "height {h} of {h0}");
    assert!((v / v0 - 1.0).abs() < 0.02, "volume {v} of {v0}");
    assert!(rebuilt > 0, "the rest state was never rebuilt");
}

#[test]
fn a_dough_ball_dropped_on_the_floor_splats_and_stays_splatted() {
    // A soft dough ball (σ_Y = 400 Pa) of radius 0.1 m (d = 2 cm) dropped from 0.3 m: it lands at
    // 2.4 m/s (½ ρ v² = 2.9 kPa) and splats. Its shape must then stay: the pressure solve reads a
    // lattice squashed at constant volume as denser (4.7 % at 0.59 of its height), and without
    // the plastic stage's correction it pushed the splat back up by a third of its height while
    // the dough kept yielding.
    let mut w = common::scene_with_meshes(
        r#"{
  "simulation": { "particle_radius": 0.01, "end_time": 1.5, "time_step": { "max": 0.002 },
                  "pressure": { "method": "dfsph" } },
  "materials": {
    "dough": { "density": 1100,
      "viscosity": { "method": "standard", "dynamic_viscosity": 2 },
      "elasticity": { "method": "peer2018", "youngs_modulus": 1e5, "poisson_ratio": 0.3, "zero_energy_stiffness": 0.02 },
      "plasticity": { "method": "von_mises", "yield_stress": 400, "hardening": 1e3 } }
  },
  "objects": [
    { "type": "elastic_mesh", "material": "dough", "path": "meshes/sphere.obj", "scale": 0.1,
      "translation": [0.4, 0.4, 0.4] },
    { "type": "box_container", "min": [0, 0, 0], "max": [0.8, 0.8, 0.8] }
  ]
}"#,
    )
    .world;
    let d = w.spacing();
    let height = |w: &World| height(&shape(w), d);
    let h0 = height(&w);
    let (mut landed, mut end) = (0.0, 0.0);
    run_until(
        &mut w,
        1.5,
        |_| {},
        |w| {
            if (w.time - 0.5).abs() < 1e-3 || landed == 0.0 && w.time > 0.5 {
                landed = height(w);
            }
            end = height(w);
        },
    );
    let plastic = &w.stage::<ElasticSolids>().expect("elastic").plastic;
    let strain = plastic.iter().map(|p| p.equivalent).sum::<Real>() / plastic.len() as Real;
    println!(
        "dough drop: height {h0:.3} m, {landed:.3} m at 0.5 s, {end:.3} m at 1.5 s; mean plastic strain {strain:.2}"
    );
    assert!(landed < 0.6 * h0, "it did not splat: {landed} of {h0}");
    assert!(end < 1.05 * landed, "it rose back from {landed} to {end}");
}
