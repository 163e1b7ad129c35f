//! Validate a parsed scene and build its world.

use std::path::Path;

use unisph::kernel::KernelKind;
use unisph::particles::Particles;
use unisph::pressure::{Dfsph, Iisph, PressureMethod, Wcsph};
use unisph::timestep::TimeStepSettings;
use unisph::viscosity::ViscosityMethod;
use unisph::world::{Material, Settings};
use unisph::{Real, Vec3, World};

use crate::error::{join, SceneError};
use crate::sample;
use crate::schema::{Attribute, Format, KernelName, Object, Pressure, Scene, Viscosity};

/// What a run needs beside the world.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The scene's name (its file stem), used for output files.
    pub name: String,
    pub end_time: f64,
    pub frame_rate: f64,
    pub formats: Vec<Format>,
    pub attributes: Vec<Attribute>,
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

fn positive(path: &str, v: f64) -> Result<f64, SceneError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(SceneError::at(
            path,
            format!("expected a positive number, found {v}"),
        ))
    }
}

fn non_negative(path: &str, v: f64) -> Result<f64, SceneError> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(SceneError::at(
            path,
            format!("expected a number ≥ 0, found {v}"),
        ))
    }
}

fn finite3(path: &str, v: [f64; 3]) -> Result<[f64; 3], SceneError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(v),
        Some(i) => Err(SceneError::at(
            format!("{path}[{i}]"),
            format!("expected a finite number, found {}", v[i]),
        )),
    }
}

fn ordered_box(path: &str, min: [f64; 3], max: [f64; 3]) -> Result<(), SceneError> {
    finite3(&join(path, "min"), min)?;
    finite3(&join(path, "max"), max)?;
    for a in 0..3 {
        if max[a] <= min[a] {
            return Err(SceneError::at(
                format!("{}[{a}]", join(path, "max")),
                format!(
                    "expected a value greater than min[{a}] = {}, found {}",
                    min[a], max[a]
                ),
            ));
        }
    }
    Ok(())
}

fn vec3(p: [f64; 3]) -> Vec3 {
    Vec3::new(p[0] as Real, p[1] as Real, p[2] as Real)
}

/// The axis most opposed to gravity ("up"); y when there is none.
fn up_axis(g: [f64; 3]) -> usize {
    if g.iter().all(|&x| x == 0.0) {
        return 1;
    }
    (0..3)
        .max_by(|&a, &b| g[a].abs().total_cmp(&g[b].abs()))
        .unwrap_or(1)
}

fn viscosity(v: &Option<serde_json::Value>, path: &str) -> Result<ViscosityMethod, SceneError> {
    let Some(v) = v else {
        return Ok(ViscosityMethod::None);
    };
    Ok(match Viscosity::parse(v, path)? {
        Viscosity::None(_) => ViscosityMethod::None,
        Viscosity::Standard(s) => ViscosityMethod::Standard {
            nu: non_negative(&join(path, "kinematic_viscosity"), s.kinematic_viscosity)? as Real,
            boundary_nu: non_negative(&join(path, "boundary_viscosity"), s.boundary_viscosity)?
                as Real,
        },
        Viscosity::Muller2003(s) => ViscosityMethod::Muller2003 {
            nu: non_negative(&join(path, "kinematic_viscosity"), s.kinematic_viscosity)? as Real,
        },
    })
}

/// Validate `scene` and build its world; mesh paths are relative to `dir`.
pub fn build(scene: &Scene, dir: &Path, name: &str) -> Result<Built, SceneError> {
    let sim = &scene.simulation;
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
    let max_speed = positive("simulation.max_speed", sim.max_speed)?;
    let pressure = Pressure::parse(&sim.pressure, "simulation.pressure")?;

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
    for (mname, m) in &scene.materials {
        let path = format!("materials.{mname}");
        materials.push(Material {
            name: mname.clone(),
            density: positive(&join(&path, "density"), m.density)? as Real,
            viscosity: viscosity(&m.viscosity, &join(&path, "viscosity"))?,
            xsph: {
                let c = non_negative(&join(&path, "xsph"), m.xsph)?;
                if c > 1.0 {
                    return Err(SceneError::at(
                        join(&path, "xsph"),
                        format!("expected a number in [0, 1], found {c}"),
                    ));
                }
                c as Real
            },
        });
    }

    let up = up_axis(gravity);
    let mut particles = Particles::default();
    let mut boundary: Vec<Vec3> = Vec::new();
    let mut lattice_walls: Vec<Vec3> = Vec::new();
    let implicit = !matches!(pressure, Pressure::Wcsph(_));
    let mut counts = vec![0usize; materials.len()];
    let (mut lo_up, mut hi_up, mut v0_max) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
    if scene.objects.is_empty() {
        return Err(SceneError::at("objects", "expected at least one object"));
    }
    for (i, value) in scene.objects.iter().enumerate() {
        let path = format!("objects[{i}]");
        match Object::parse(value, &path)? {
            Object::FluidBlock(b) => {
                ordered_box(&path, b.min, b.max)?;
                finite3(&join(&path, "velocity"), b.velocity)?;
                let Some(mat) = materials.iter().position(|m| m.name == b.material) else {
                    let names: Vec<_> = materials.iter().map(|m| format!("`{}`", m.name)).collect();
                    return Err(SceneError::at(
                        join(&path, "material"),
                        format!(
                            "unknown material `{}`, expected one of {}",
                            b.material,
                            names.join(", ")
                        ),
                    ));
                };
                let pts = sample::fill_box(b.min, b.max, d);
                if pts.is_empty() {
                    return Err(SceneError::at(
                        &path,
                        format!("the fluid block holds no particle: each side must be at least the spacing d = 2r = {d} m"),
                    ));
                }
                let rho0 = materials[mat].density;
                let mass = rho0 * (d * d * d) as Real;
                for p in &pts {
                    lo_up = lo_up.min(p[up]);
                    hi_up = hi_up.max(p[up]);
                    particles.push(vec3(*p), vec3(b.velocity), mass, rho0, mat as u16);
                }
                v0_max = v0_max.max(b.velocity.iter().map(|x| x * x).sum::<f64>().sqrt());
                counts[mat] += pts.len();
            }
            Object::BoxContainer(b) => {
                ordered_box(&path, b.min, b.max)?;
                if !(1..=4).contains(&b.layers) {
                    return Err(SceneError::at(
                        join(&path, "layers"),
                        format!("expected 1 to 4, found {}", b.layers),
                    ));
                }
                // The walls continue the fluid lattice at a spacing d. Under the implicit solvers
                // they are lattice samples (volume d³ and density rows of their own, see
                // unisph::boundary::BoundarySet); WCSPH keeps Akinci volumes, and its resting
                // column measured closer to ρ₀ g (H − y) with them (worst layer 4.4 % against
                // 6.2 % with lattice volumes, tests/wcsph.rs).
                let pts =
                    sample::box_container(b.min, b.max, d, d, b.layers, b.open_top.then_some(up));
                let dst = if implicit {
                    &mut lattice_walls
                } else {
                    &mut boundary
                };
                dst.extend(pts.iter().map(|p| vec3(*p)));
            }
            Object::MeshWall(m) => {
                let scale = positive(&join(&path, "scale"), m.scale)?;
                let t = finite3(&join(&path, "translation"), m.translation)?;
                let mesh_path = dir.join(&m.path);
                let bytes = std::fs::read(&mesh_path).map_err(|e| {
                    SceneError::at(
                        join(&path, "path"),
                        format!("cannot read mesh file {}: {e}", mesh_path.display()),
                    )
                })?;
                let text = String::from_utf8(bytes).map_err(|_| {
                    SceneError::at(
                        join(&path, "path"),
                        format!(
                            "{} is not a Wavefront OBJ file: it is not text",
                            mesh_path.display()
                        ),
                    )
                })?;
                let mut mesh = crate::obj::parse(&text).map_err(|e| {
                    SceneError::at(
                        join(&path, "path"),
                        format!(
                            "{} is not a valid Wavefront OBJ file: {e}",
                            mesh_path.display()
                        ),
                    )
                })?;
                for v in &mut mesh.vertices {
                    *v = [0, 1, 2].map(|a| v[a] * scale + t[a]);
                }
                boundary.extend(sample::mesh_surface(&mesh, d).iter().map(|p| vec3(*p)));
            }
        }
    }
    if particles.is_empty() {
        return Err(SceneError::at(
            "objects",
            "expected at least one fluid_block: the scene has no dynamic particles",
        ));
    }

    let g = gravity.iter().map(|x| x * x).sum::<f64>().sqrt();
    let pressure = match pressure {
        Pressure::Wcsph(w) => {
            let path = "simulation.pressure";
            let c = match w.speed_of_sound {
                Some(c) => positive(&join(path, "speed_of_sound"), c)?,
                None => (10.0 * ((2.0 * g * (hi_up - lo_up + d)).sqrt() + v0_max)).max(1.0),
            };
            let gamma = positive(&join(path, "exponent"), w.exponent)?;
            if gamma > 10.0 {
                return Err(SceneError::at(
                    join(path, "exponent"),
                    format!("expected a number in (0, 10], found {gamma}"),
                ));
            }
            PressureMethod::Wcsph(Wcsph {
                speed_of_sound: c as Real,
                exponent: gamma as Real,
            })
        }
        Pressure::Dfsph(s) => {
            let path = "simulation.pressure";
            let (min, max) = iterations(path, "", s.min_iterations, s.max_iterations)?;
            if !(s.omega > 0.0 && s.omega <= 1.5) {
                return Err(SceneError::at(
                    join(path, "omega"),
                    format!("expected a number in (0, 1.5], found {}", s.omega),
                ));
            }
            let (dmin, dmax) = iterations(
                path,
                "divergence_",
                s.divergence_min_iterations,
                s.divergence_max_iterations,
            )?;
            PressureMethod::Dfsph(Dfsph {
                max_density_error: percent(&join(path, "max_density_error"), s.max_density_error)?,
                max_divergence_error: 0.01
                    * positive(&join(path, "max_divergence_error"), s.max_divergence_error)?
                        as Real,
                min_iterations: min,
                max_iterations: max,
                divergence_min_iterations: dmin,
                divergence_max_iterations: dmax,
                divergence_solve: s.divergence_solve,
                warm_start: s.warm_start,
                omega: s.omega as Real,
            })
        }
        Pressure::Iisph(s) => {
            let path = "simulation.pressure";
            let (min, max) = iterations(path, "", s.min_iterations, s.max_iterations)?;
            if !(s.omega > 0.0 && s.omega <= 1.0) {
                return Err(SceneError::at(
                    join(path, "omega"),
                    format!("expected a number in (0, 1], found {}", s.omega),
                ));
            }
            PressureMethod::Iisph(Iisph {
                max_density_error: percent(&join(path, "max_density_error"), s.max_density_error)?,
                min_iterations: min,
                max_iterations: max,
                omega: s.omega as Real,
                warm_start: s.warm_start,
            })
        }
    };
    let pressure_desc = match &pressure {
        PressureMethod::Wcsph(w) => format!(
            "wcsph (speed of sound {:.3} m/s, exponent {})",
            w.speed_of_sound, w.exponent
        ),
        PressureMethod::Dfsph(s) => format!(
            "dfsph (density error ≤ {} %, divergence error ≤ {} %/s, {}–{} iterations)",
            100.0 * s.max_density_error,
            100.0 * s.max_divergence_error,
            s.min_iterations,
            s.max_iterations
        ),
        PressureMethod::Iisph(s) => format!(
            "iisph (density error ≤ {} %, ω = {}, {}–{} iterations)",
            100.0 * s.max_density_error,
            s.omega,
            s.min_iterations,
            s.max_iterations
        ),
    };

    let settings = Settings {
        particle_radius: r as Real,
        support_radius: h as Real,
        kernel: match sim.kernel {
            KernelName::CubicSpline => KernelKind::CubicSpline,
            KernelName::WendlandC2 => KernelKind::WendlandC2,
        },
        gravity: vec3(gravity),
        time_step: TimeStepSettings {
            cfl: cfl as Real,
            min: dt_min as Real,
            max: dt_max as Real,
            initial: dt_initial as Real,
            growth: growth as Real,
        },
        pressure,
        reorder_interval: sim.reorder_interval,
        max_speed: max_speed as Real,
    };
    let boundary_particles = boundary.len() + lattice_walls.len();
    let mut world = World::new(
        settings,
        materials.clone(),
        particles,
        boundary,
        lattice_walls,
    )
    .map_err(|e| SceneError::at("", e.to_string()))?;
    let mut left_out = 0;
    if implicit {
        let out = world.start_overlaps(START_OVERLAP);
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
            world.leave_out(&out);
        }
    }
    let summary = Summary {
        materials: materials
            .iter()
            .zip(&counts)
            .map(|(m, &n)| (m.name.clone(), n, m.density as f64 * d * d * d))
            .collect(),
        fluid_particles: world.particles.len(),
        boundary_particles,
        support_radius: h,
        spacing: d,
        pressure: pressure_desc,
        left_out,
    };
    let config = RunConfig {
        name: name.to_string(),
        end_time,
        frame_rate,
        formats: dedup(&scene.output.formats),
        attributes: dedup(&scene.output.attributes),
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

fn dedup<T: PartialEq + Copy>(v: &[T]) -> Vec<T> {
    let mut out: Vec<T> = Vec::new();
    for x in v {
        if !out.contains(x) {
            out.push(*x);
        }
    }
    out
}

/// A tolerance in percent, in (0, 100], as a fraction.
fn percent(path: &str, v: f64) -> Result<Real, SceneError> {
    if !(v > 0.0 && v <= 100.0) {
        return Err(SceneError::at(
            path,
            format!("expected a percentage in (0, 100], found {v}"),
        ));
    }
    Ok((0.01 * v) as Real)
}

/// `{prefix}min_iterations` ≤ `{prefix}max_iterations`, the maximum at least 1.
fn iterations(path: &str, prefix: &str, min: u32, max: u32) -> Result<(u32, u32), SceneError> {
    if max == 0 || min > max {
        return Err(SceneError::at(
            join(path, &format!("{prefix}max_iterations")),
            format!("expected at least 1 and at least {prefix}min_iterations ({min}), found {max}"),
        ));
    }
    Ok((min, max))
}
