//! Validate a parsed scene and build its world: the simulation settings here, the objects in
//! `objects.rs`, the method blocks through the methods' own declarations (`blocks.rs`).

mod budget;
pub use budget::available_memory;
use budget::MAX_COORDINATE_SPACINGS;
mod checks;
mod objects;
mod rigid;

use std::path::Path;

use unisph::kernel::KernelKind;
use unisph::methods;
use unisph::periodic::Periodic;
use unisph::pressure::{PressureKind, SceneInfo};
use unisph::stage::MaterialInfo;
use unisph::timestep::TimeStepSettings;
use unisph::world::{Material, Methods, Settings};
use unisph::{Real, World};

use crate::blocks;
use crate::error::{join, SceneError};
use crate::schema::{Format, KernelName, PeriodicAxes, Scene, Simulation};
use checks::{dedup, finite3, number, positive, up_axis, vec3};

/// What a run needs beside the world.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The scene's name (its file stem), used for output files.
    pub name: String,
    pub end_time: f64,
    pub frame_rate: f64,
    pub formats: Vec<Format>,
    /// Field names, as `World::field` knows them.
    pub attributes: Vec<String>,
    /// The images' camera, if the scene sets one: position, target (m), vertical field of view
    /// (degrees).
    pub camera: Option<([f32; 3], [f32; 3], f32)>,
    /// Surface reconstruction: smoothing length and cube size (× r), iso-surface threshold.
    pub surface: [f32; 3],
}

/// Counts and derived quantities, for `unisph check`.
#[derive(Debug, Clone)]
pub struct Summary {
    /// (material name, particle count, particle mass in kg)
    pub materials: Vec<(String, usize, f64)>,
    pub fluid_particles: usize,
    pub boundary_particles: usize,
    pub support_radius: f64,
    pub spacing: f64,
    pub pressure: String,
    /// Fluid particles left out because they would start compressed (see `START_OVERLAP`).
    pub left_out: usize,
    /// Elastic bodies, and how many of their particles are clamped.
    pub elastic_bodies: usize,
    pub fixed_particles: usize,
    /// Rigid bodies and their surface samples.
    pub rigid_bodies: usize,
    pub rigid_samples: usize,
    /// Elastic particles whose kernel-gradient correction was regularised (flat or thin
    /// neighbourhoods, see `unisph::elasticity::CORRECTION_CONDITION`).
    pub regularised_corrections: usize,
}

/// Under the implicit solvers, fluid particles that would start more than this much above the
/// density of a full lattice neighbourhood (fluid placed against a mesh wall, or overlapping
/// fluid blocks) are left out: the solver pushes such a particle out within the first step, and
/// the flow that makes room stays in the fluid (a block filling an OBJ box at a gap d from its
/// one-layer walls started 6.4 % compressed along them and moved at 450 m/s by step 4). Box
/// containers' lattice walls and lattice-aligned blocks start at exactly the lattice density.
/// WCSPH is left as it is: its own box walls start the fluid beside them 4.7 % compressed, which
/// its equation of state absorbs over its small steps.
pub const START_OVERLAP: Real = 0.01;

/// A scene made ready to run.
pub struct Built {
    pub world: World,
    pub config: RunConfig,
    pub summary: Summary,
}

/// The simulation block, checked.
struct Sim {
    r: f64,
    d: f64,
    h: f64,
    end_time: f64,
    frame_rate: f64,
    gravity: [f64; 3],
    time_step: TimeStepSettings,
    max_speed: f64,
    contact_distance: f64,
    periodic: Periodic,
}

/// Check `simulation` (all but the pressure block).
fn simulation(sim: &Simulation) -> Result<Sim, SceneError> {
    let r = positive("simulation.particle_radius", sim.particle_radius)?;
    let d = 2.0 * r;
    let h = match sim.support_radius {
        Some(h) => positive("simulation.support_radius", h)?,
        None => 4.0 * r,
    };
    if h < 2.0 * r || h > 12.0 * r {
        return Err(SceneError::at(
            "simulation.support_radius",
            format!(
                "expected between 2r = {} and 12r = {} m, found {h}",
                2.0 * r,
                12.0 * r
            ),
        ));
    }
    let end_time = positive("simulation.end_time", sim.end_time)?;
    let frame_rate = positive("simulation.frame_rate", sim.frame_rate)?;
    let gravity = finite3("simulation.gravity", sim.gravity)?;
    let time_step = time_step(sim)?;
    // A run that cannot take a step of at least time_step.min between frames, or before its end,
    // stepped by Δt far below it (frame_rate 9e15: 1e-16 s) or not at all (1e308: Δt = 0 for
    // ever).
    let dt_min = sim.time_step.min;
    if 1.0 / frame_rate < dt_min {
        return Err(SceneError::at(
            "simulation.frame_rate",
            format!(
                "expected at most 1/time_step.min = {} frames per second (a frame every {} s or longer), found {}",
                number(1.0 / dt_min),
                number(dt_min),
                number(frame_rate)
            ),
        ));
    }
    if end_time < dt_min {
        return Err(SceneError::at(
            "simulation.end_time",
            format!(
                "expected at least one step of time_step.min = {} s, found {}",
                number(dt_min),
                number(end_time)
            ),
        ));
    }
    let max_speed = positive("simulation.max_speed", sim.max_speed)?;
    let contact_distance = sim.contact_distance;
    if !(contact_distance.is_finite() && (0.0..1.0).contains(&contact_distance)) {
        return Err(SceneError::at(
            "simulation.contact_distance",
            format!("expected a number of particle spacings in [0, 1), found {contact_distance}"),
        ));
    }
    Ok(Sim {
        r,
        d,
        h,
        end_time,
        frame_rate,
        gravity,
        time_step,
        max_speed,
        contact_distance,
        periodic: periodic_axes(&sim.periodic, d, h)?,
    })
}

fn time_step(sim: &Simulation) -> Result<TimeStepSettings, SceneError> {
    let cfl = positive("simulation.time_step.cfl", sim.time_step.cfl)?;
    if cfl > 1.0 {
        return Err(SceneError::at(
            "simulation.time_step.cfl",
            format!("expected a number in (0, 1], found {cfl}"),
        ));
    }
    let dt_min = positive("simulation.time_step.min", sim.time_step.min)?;
    let dt_initial = positive("simulation.time_step.initial", sim.time_step.initial)?;
    let growth = sim.time_step.growth;
    if !(growth.is_finite() && growth >= 1.0) {
        return Err(SceneError::at(
            "simulation.time_step.growth",
            format!("expected a number ≥ 1, found {growth}"),
        ));
    }
    let dt_max = positive("simulation.time_step.max", sim.time_step.max)?;
    if dt_max < dt_min {
        return Err(SceneError::at(
            "simulation.time_step.max",
            format!("expected a value ≥ time_step.min = {dt_min}, found {dt_max}"),
        ));
    }
    Ok(TimeStepSettings {
        cfl: cfl as Real,
        min: dt_min as Real,
        max: dt_max as Real,
        initial: dt_initial as Real,
        growth: growth as Real,
    })
}

/// The largest rest density accepted (kg/m³).
const MAX_DENSITY: f64 = 1e5;

/// What puts a material's methods in place: (material, rank, install).
type Installs = Vec<(u16, u32, unisph::stage::Install)>;

/// The materials, sorted by name, and what puts each one's methods in place.
fn materials(scene: &Scene) -> Result<(Vec<Material>, Installs), SceneError> {
    if scene.materials.is_empty() {
        return Err(SceneError::at(
            "materials",
            "expected at least one material",
        ));
    }
    if scene.materials.len() > u16::MAX as usize {
        return Err(SceneError::at("materials", "too many materials"));
    }
    let mut materials = Vec::new();
    let mut installs = Vec::new();
    for (index, (name, value)) in scene.materials.iter().enumerate() {
        let path = format!("materials.{name}");
        let block = crate::schema::material(value, &path)?;
        let density = positive(&join(&path, "density"), block.density)?;
        // The densest solids are near 2.3e4 kg/m³; a density of 1e308 gave particle masses of
        // ∞ in f32 and blew up at the first step.
        if density > MAX_DENSITY {
            return Err(SceneError::at(
                join(&path, "density"),
                format!("expected at most {MAX_DENSITY:e} kg/m³, found {density:e}"),
            ));
        }
        let xsph = block.xsph;
        if !(xsph.is_finite() && (0.0..=1.0).contains(&xsph)) {
            return Err(SceneError::at(
                join(&path, "xsph"),
                format!("expected a number in [0, 1], found {xsph}"),
            ));
        }
        let named: Vec<(&str, &str)> = block
            .methods
            .iter()
            .map(|(m, _)| (m.slot.key, m.spec.name))
            .collect();
        let info = MaterialInfo {
            name,
            density,
            methods: &named,
        };
        let mut solid = false;
        for (method, args) in &block.methods {
            let slot_path = join(&path, method.slot.key);
            let install = (method.configure)(args, &info).map_err(|e| blocks::at(&slot_path, e))?;
            solid |= method.slot.solid;
            installs.push((index as u16, methods::rank(method), install));
        }
        materials.push(Material {
            name: name.clone(),
            density: density as Real,
            xsph: xsph as Real,
            solid,
        });
    }
    Ok((materials, installs))
}

/// Validate `scene` and build its world; mesh paths are relative to `dir`.
pub fn build(scene: &Scene, dir: &Path, name: &str) -> Result<Built, SceneError> {
    build_within(scene, dir, name, None)
}

/// [`build`], refusing a scene whose objects would need more than `max_memory` bytes (`None`:
/// the memory available now), counted before any is sampled.
pub fn build_within(
    scene: &Scene,
    dir: &Path,
    name: &str,
    max_memory: Option<u64>,
) -> Result<Built, SceneError> {
    let sim = simulation(&scene.simulation)?;
    let (pressure, pressure_args) =
        blocks::pressure(&scene.simulation.pressure, "simulation.pressure")?;
    let (materials, installs) = materials(scene)?;
    let implicit = pressure.kind == PressureKind::Implicit;
    let up = up_axis(sim.gravity);
    let how = objects::Sampling {
        dir,
        materials: &materials,
        spacing: sim.d,
        up,
        lattice_walls: implicit,
        periodic: &sim.periodic,
        max_memory,
    };
    let sampled = objects::sample_objects(&scene.objects, &how)?;
    let g = sim.gravity.iter().map(|x| x * x).sum::<f64>().sqrt();
    let info = SceneInfo {
        gravity: g,
        fluid_height: sampled.high - sampled.low + sim.d,
        max_initial_speed: sampled.fastest,
    };
    // The pressure solver is built once the objects are known (its defaults may depend on them).
    let methods = Methods {
        pressure: (pressure.build)(&pressure_args, &info)
            .map_err(|e| blocks::at("simulation.pressure", e))?,
        materials: installs,
    };
    let pressure_desc = methods.pressure.describe();
    let settings = Settings {
        particle_radius: sim.r as Real,
        support_radius: sim.h as Real,
        kernel: match scene.simulation.kernel {
            KernelName::CubicSpline => KernelKind::CubicSpline,
            KernelName::WendlandC2 => KernelKind::WendlandC2,
        },
        gravity: vec3(sim.gravity),
        time_step: sim.time_step,
        reorder_interval: scene.simulation.reorder_interval,
        max_speed: sim.max_speed as Real,
        contact: unisph::contact::ContactGuard {
            distance: sim.contact_distance as Real,
            ..Default::default()
        },
        periodic: sim.periodic,
    };
    let objects::Sampled {
        particles,
        walls,
        surface_of_surface,
        surface_of_lattice,
        mut bodies,
        mut counts,
        rigid,
        rigid_shapes,
        ..
    } = sampled;
    let rigid_view = objects::Sampled {
        rigid_shapes,
        ..Default::default()
    };
    let inside = rigid::inside_bodies(&rigid_view, &particles.x, sim.d);
    let rigid_count = rigid.len();
    let rigid_samples: usize = rigid.iter().map(|b| b.samples.len()).sum();
    let boundary_particles = walls.surface.len() + walls.lattice.len();
    let mut world = World::new(settings, materials.clone(), particles, walls, methods)
        .map_err(|e| SceneError::at("", e.to_string()))?;
    // Surface samples come first in the boundary set, then the lattice samples.
    let mut surfaces = surface_of_surface;
    surfaces.extend(surface_of_lattice);
    world.boundary.set_surfaces(surfaces);
    if sim.periodic.any() && !bodies.is_empty() {
        return Err(SceneError::at(
            "simulation.periodic",
            "elastic bodies cannot live in a periodic domain yet: remove the periodic axes or the elastic objects",
        ));
    }
    if sim.periodic.any() && rigid_count > 0 {
        return Err(SceneError::at(
            "simulation.periodic",
            "rigid bodies cannot live in a periodic domain yet: remove the periodic axes or the rigid objects",
        ));
    }
    world
        .add_rigid_bodies(rigid)
        .map_err(|e| SceneError::at("objects", e.to_string()))?;
    let left_out = leave_out_overlaps(
        &mut world,
        &materials,
        &mut bodies,
        &mut counts,
        implicit,
        &inside,
    )?;
    world
        .add_elastic_bodies(&bodies)
        .map_err(|e| SceneError::at("objects", e.to_string()))?;
    world.check_stages().map_err(|r| {
        let name = &materials[r.material as usize].name;
        blocks::at(&format!("materials.{name}.{}", r.slot), r.error)
    })?;
    let attributes = attributes(&world, &scene.output.attributes)?;
    let camera = camera(scene.output.camera)?;
    let surface = surface(&scene.output.surface)?;
    let summary = Summary {
        materials: materials
            .iter()
            .zip(&counts)
            .map(|(m, &n)| (m.name.clone(), n, m.density as f64 * sim.d * sim.d * sim.d))
            .collect(),
        fluid_particles: world.particles.len(),
        boundary_particles,
        support_radius: sim.h,
        spacing: sim.d,
        pressure: pressure_desc,
        left_out,
        elastic_bodies: bodies.len(),
        rigid_bodies: rigid_count,
        rigid_samples,
        fixed_particles: bodies
            .iter()
            .map(|b| b.fixed.iter().filter(|&&f| f).count())
            .sum(),
        regularised_corrections: world.solids.regularised,
    };
    let config = RunConfig {
        name: name.to_string(),
        end_time: sim.end_time,
        frame_rate: sim.frame_rate,
        formats: dedup(&scene.output.formats),
        attributes,
        camera,
        surface,
    };
    if config.formats.is_empty() {
        return Err(SceneError::at(
            "output.formats",
            "expected at least one format (`vtu`, `ply`)",
        ));
    }
    Ok(Built {
        world,
        config,
        summary,
    })
}

/// Under the implicit solvers, leave out the fluid particles that would start compressed (see
/// `START_OVERLAP`); elastic bodies are kept whole (a hole would be a defect in the solid).
/// Returns how many were left out.
fn leave_out_overlaps(
    world: &mut World,
    materials: &[Material],
    bodies: &mut [unisph::elasticity::ElasticBody],
    counts: &mut [usize],
    implicit: bool,
    inside_rigid: &[bool],
) -> Result<usize, SceneError> {
    let mut out = if implicit {
        world.start_overlaps(START_OVERLAP, inside_rigid)
    } else {
        vec![false; world.particles.len()]
    };
    for (o, &r) in out.iter_mut().zip(inside_rigid) {
        *o |= r;
    }
    let solid: Vec<bool> = materials.iter().map(|m| m.solid).collect();
    for (o, &m) in out.iter_mut().zip(&world.particles.material) {
        *o &= !solid[m as usize];
    }
    let mut left_out = 0;
    for (i, _) in out.iter().enumerate().filter(|(_, &o)| o) {
        counts[world.particles.material[i] as usize] -= 1;
        left_out += 1;
    }
    if left_out > 0 && left_out == world.particles.len() {
        return Err(SceneError::at(
            "objects",
            "every fluid particle would start compressed against a wall or other fluid: none is left",
        ));
    }
    if left_out > 0 {
        // Creation ids are renumbered in order over the kept particles.
        let mut new_id = vec![0u32; out.len()];
        let mut next = 0;
        let by_id = world.particles.index_of_id();
        for (id, &i) in by_id.iter().enumerate() {
            new_id[id] = next;
            next += (!out[i as usize]) as u32;
        }
        for b in bodies.iter_mut() {
            b.ids.iter_mut().for_each(|id| *id = new_id[*id as usize]);
        }
        world.leave_out(&out);
    }
    Ok(left_out)
}

/// The surface reconstruction's parameters, checked.
fn surface(s: &crate::schema::SurfaceSpec) -> Result<[f32; 3], SceneError> {
    let check = |key: &str, v: f64, lo: f64, hi: f64| {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(v as f32)
        } else {
            Err(SceneError::at(
                format!("output.surface.{key}"),
                format!("expected {lo} to {hi}, found {}", number(v)),
            ))
        }
    };
    Ok([
        check("smoothing_length", s.smoothing_length, 1.0, 10.0)?,
        check("cube_size", s.cube_size, 0.1, 4.0)?,
        check("iso_surface_threshold", s.iso_surface_threshold, 0.05, 1.5)?,
    ])
}

/// The images' camera, checked.
#[allow(clippy::type_complexity)]
fn camera(
    c: Option<crate::schema::CameraSpec>,
) -> Result<Option<([f32; 3], [f32; 3], f32)>, SceneError> {
    let Some(c) = c else {
        return Ok(None);
    };
    let position = finite3("output.camera.position", c.position)?;
    let target = finite3("output.camera.target", c.target)?;
    if position == target {
        return Err(SceneError::at(
            "output.camera.target",
            "expected a point other than the camera's position",
        ));
    }
    if !(c.fov > 1.0 && c.fov < 170.0) {
        return Err(SceneError::at(
            "output.camera.fov",
            format!(
                "expected a field of view between 1 and 170 degrees, found {}",
                number(c.fov)
            ),
        ));
    }
    Ok(Some(c.as_f32()))
}

/// The output attributes, each a field of this world.
fn attributes(world: &World, names: &[String]) -> Result<Vec<String>, SceneError> {
    let here: Vec<&str> = world.fields().iter().map(|f| f.name).collect();
    for (i, name) in names.iter().enumerate() {
        if here.contains(&name.as_str()) {
            continue;
        }
        let path = format!("output.attributes[{i}]");
        if let Some((what, method)) = methods::field_owner(name) {
            return Err(SceneError::at(
                path,
                format!(
                    "`{name}` is written by the {what} `{method}`, which this scene does not use"
                ),
            ));
        }
        let all: Vec<&str> = methods::fields().iter().map(|f| f.name).collect();
        return Err(SceneError::at(
            path,
            format!(
                "unknown variant `{name}`, expected one of {}",
                blocks::quoted(&all)
            ),
        ));
    }
    Ok(dedup(names))
}

/// The periodic axes: each period a whole number of spacings `d` and at least 2`h`.
fn periodic_axes(axes: &PeriodicAxes, d: f64, h: f64) -> Result<Periodic, SceneError> {
    let mut out = [None; 3];
    for (a, (name, axis)) in [("x", axes.x), ("y", axes.y), ("z", axes.z)]
        .into_iter()
        .enumerate()
    {
        let Some([lo, hi]) = axis else { continue };
        let path = format!("simulation.periodic.{name}");
        if !(lo.is_finite() && hi.is_finite() && hi > lo) {
            return Err(SceneError::at(
                &path,
                format!("expected [min, max] with min < max, found [{lo}, {hi}]"),
            ));
        }
        // [-1e308, 1e308] had a period of ∞ and became [-inf, NaN]; [0, 1e300] became [0, inf].
        let reach = MAX_COORDINATE_SPACINGS * d;
        if lo.abs().max(hi.abs()) > reach {
            return Err(SceneError::at(
                &path,
                format!(
                    "expected bounds within ±{} m (10⁵ particle spacings of the origin, beyond which positions lose their precision), found [{}, {}]",
                    number(reach),
                    number(lo),
                    number(hi)
                ),
            ));
        }
        let cells = (hi - lo) / d;
        if (cells - cells.round()).abs() > 1e-6 * cells.max(1.0) {
            let n = cells.round().max(1.0);
            return Err(SceneError::at(
                &path,
                format!(
                    "the period {} m must be a whole number of particle spacings d = 2r = {d} m, e.g. max = {}",
                    hi - lo,
                    lo + n * d
                ),
            ));
        }
        if hi - lo < 2.0 * h {
            return Err(SceneError::at(
                &path,
                format!(
                    "the period {} m must be at least twice the support radius, {} m",
                    hi - lo,
                    2.0 * h
                ),
            ));
        }
        out[a] = Some((lo as Real, hi as Real));
    }
    Ok(Periodic::new(out))
}
