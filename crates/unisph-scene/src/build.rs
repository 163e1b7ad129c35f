//! Validate a parsed scene and build its world.

use std::path::Path;

use unisph::boundary::WallSurface;
use unisph::elasticity::{Elastic, ElasticBody, ElasticityMethod, Peer2018, Solenthaler2007};
use unisph::kernel::KernelKind;
use unisph::particles::Particles;
use unisph::periodic::Periodic;
use unisph::pressure::{Dfsph, Iisph, PressureMethod, Wcsph};
use unisph::timestep::TimeStepSettings;
use unisph::viscosity::ViscosityMethod;
use unisph::world::{Material, Settings};
use unisph::{Real, Vec3, World};

use crate::error::{join, SceneError};
use crate::sample;
use crate::schema::{
    Attribute, BodyMotion, Elasticity, Format, KernelName, Object, PeriodicAxes, Pressure, Scene,
    Viscosity,
};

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
    /// Elastic bodies, and how many of their particles are clamped.
    pub elastic_bodies: usize,
    pub fixed_particles: usize,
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

/// The material's viscosity model. Scenes give dynamic viscosities μ (Pa·s); the explicit
/// models work with ν = μ/ρ₀ of the material (`density`, already checked positive), which is
/// the ν a scene in kinematic units would have given when it writes μ = ν ρ₀.
fn viscosity(
    v: &Option<serde_json::Value>,
    path: &str,
    density: f64,
) -> Result<ViscosityMethod, SceneError> {
    let Some(v) = v else {
        return Ok(ViscosityMethod::None);
    };
    if v.get("kinematic_viscosity").is_some() {
        return Err(SceneError::at(
            join(path, "kinematic_viscosity"),
            format!(
                "viscosities are dynamic: give `dynamic_viscosity` μ in Pa·s (μ = ν ρ₀; ν = 0.001 m²/s at this density is {} Pa·s)",
                density / 1000.0
            ),
        ));
    }
    let kinematic = |key: &str, mu: f64| -> Result<Real, SceneError> {
        Ok((non_negative(&join(path, key), mu)? / density) as Real)
    };
    Ok(match Viscosity::parse(v, path)? {
        Viscosity::None(_) => ViscosityMethod::None,
        Viscosity::Standard(s) => ViscosityMethod::Standard {
            nu: kinematic("dynamic_viscosity", s.dynamic_viscosity)?,
            boundary_nu: kinematic("boundary_viscosity", s.boundary_viscosity)?,
        },
        Viscosity::Muller2003(s) => ViscosityMethod::Muller2003 {
            nu: kinematic("dynamic_viscosity", s.dynamic_viscosity)?,
        },
        Viscosity::Weiler2018(s) => {
            let tolerance = cg_stop(path, s.tolerance, s.max_iterations)?;
            ViscosityMethod::Weiler2018(unisph::viscosity::Weiler2018 {
                mu: non_negative(&join(path, "dynamic_viscosity"), s.dynamic_viscosity)? as Real,
                boundary_mu: non_negative(&join(path, "boundary_viscosity"), s.boundary_viscosity)?
                    as Real,
                tolerance,
                max_iterations: s.max_iterations,
            })
        }
        Viscosity::Peer2015(s) => {
            let tolerance = cg_stop(path, s.tolerance, s.max_iterations)?;
            let xi = s.shear_reduction;
            if !(xi.is_finite() && (0.0..=1.0).contains(&xi)) {
                return Err(SceneError::at(
                    join(path, "shear_reduction"),
                    format!("expected a fraction in [0, 1], found {xi}"),
                ));
            }
            ViscosityMethod::Peer2015(unisph::viscosity::Peer2015 {
                shear_reduction: xi as Real,
                tolerance,
                max_iterations: s.max_iterations,
            })
        }
        Viscosity::Takahashi2015(s) => {
            let tolerance = cg_stop(path, s.tolerance, s.max_iterations)?;
            ViscosityMethod::Takahashi2015(unisph::viscosity::Takahashi2015 {
                mu: non_negative(&join(path, "dynamic_viscosity"), s.dynamic_viscosity)? as Real,
                no_slip: s.no_slip,
                tolerance,
                max_iterations: s.max_iterations,
            })
        }
    })
}

/// The CG stopping rule of an implicit viscosity block: tolerance in (0, 1), at least one
/// iteration.
fn cg_stop(path: &str, tolerance: f64, max_iterations: u32) -> Result<Real, SceneError> {
    if !(tolerance.is_finite() && tolerance > 0.0 && tolerance < 1.0) {
        return Err(SceneError::at(
            join(path, "tolerance"),
            format!("expected a number in (0, 1), found {tolerance}"),
        ));
    }
    if max_iterations == 0 {
        return Err(SceneError::at(
            join(path, "max_iterations"),
            "expected at least 1 iteration, found 0",
        ));
    }
    Ok(tolerance as Real)
}

fn elasticity(
    v: &Option<serde_json::Value>,
    path: &str,
) -> Result<Option<ElasticityMethod>, SceneError> {
    let Some(v) = v else {
        return Ok(None);
    };
    let elastic = |e: f64, nu: f64, alpha: f64| -> Result<Elastic, SceneError> {
        if !(e.is_finite() && e > 0.0) {
            return Err(SceneError::at(
                join(path, "youngs_modulus"),
                format!("expected a Young's modulus > 0 Pa, found {e}"),
            ));
        }
        if !(nu > -1.0 && nu < 0.5) {
            return Err(SceneError::at(
                join(path, "poisson_ratio"),
                format!("expected a Poisson ratio in (−1, 0.5), found {nu}"),
            ));
        }
        let alpha = non_negative(&join(path, "zero_energy_stiffness"), alpha)?;
        Ok(Elastic {
            youngs_modulus: e as Real,
            poisson_ratio: nu as Real,
            zero_energy_stiffness: alpha as Real,
        })
    };
    Ok(Some(match Elasticity::parse(v, path)? {
        Elasticity::Peer2018(s) => {
            let tol = s.tolerance;
            if !(tol > 0.0 && tol < 1.0) {
                return Err(SceneError::at(
                    join(path, "tolerance"),
                    format!("expected a number in (0, 1), found {tol}"),
                ));
            }
            if s.max_iterations == 0 {
                return Err(SceneError::at(
                    join(path, "max_iterations"),
                    "expected at least 1, found 0",
                ));
            }
            ElasticityMethod::Peer2018(Peer2018 {
                elastic: elastic(s.youngs_modulus, s.poisson_ratio, s.zero_energy_stiffness)?,
                tolerance: tol as Real,
                max_iterations: s.max_iterations,
                preconditioner: s.preconditioner,
                rotation_extraction: s.rotation_extraction,
            })
        }
        Elasticity::Solenthaler2007(s) => ElasticityMethod::Solenthaler2007(Solenthaler2007 {
            elastic: elastic(s.youngs_modulus, s.poisson_ratio, s.zero_energy_stiffness)?,
        }),
    }))
}

/// The index of material `name`, which must (`elastic`) or must not be elastic.
fn material_index(
    materials: &[Material],
    name: &str,
    path: &str,
    elastic: bool,
) -> Result<usize, SceneError> {
    let Some(mat) = materials.iter().position(|m| m.name == name) else {
        let names: Vec<_> = materials.iter().map(|m| format!("`{}`", m.name)).collect();
        return Err(SceneError::at(
            join(path, "material"),
            format!(
                "unknown material `{name}`, expected one of {}",
                names.join(", ")
            ),
        ));
    };
    match (elastic, materials[mat].elasticity.is_some()) {
        (true, false) => Err(SceneError::at(
            join(path, "material"),
            format!("material `{name}` has no `elasticity` block: an elastic body needs one"),
        )),
        (false, true) => Err(SceneError::at(
            join(path, "material"),
            format!(
                "material `{name}` is elastic: use an `elastic_block` or `elastic_mesh` for it"
            ),
        )),
        _ => Ok(mat),
    }
}

/// Read and parse the OBJ file of `path`.path, scaled and translated.
fn load_mesh(
    dir: &Path,
    file: &str,
    scale: f64,
    translation: [f64; 3],
    path: &str,
) -> Result<crate::obj::TriMesh, SceneError> {
    let scale = positive(&join(path, "scale"), scale)?;
    let t = finite3(&join(path, "translation"), translation)?;
    let mesh_path = dir.join(file);
    let bytes = std::fs::read(&mesh_path).map_err(|e| {
        SceneError::at(
            join(path, "path"),
            format!("cannot read mesh file {}: {e}", mesh_path.display()),
        )
    })?;
    let text = String::from_utf8(bytes).map_err(|_| {
        SceneError::at(
            join(path, "path"),
            format!(
                "{} is not a Wavefront OBJ file: it is not text",
                mesh_path.display()
            ),
        )
    })?;
    let mut mesh = crate::obj::parse(&text).map_err(|e| {
        SceneError::at(
            join(path, "path"),
            format!(
                "{} is not a valid Wavefront OBJ file: {e}",
                mesh_path.display()
            ),
        )
    })?;
    for v in &mut mesh.vertices {
        *v = [0, 1, 2].map(|a| v[a] * scale + t[a]);
    }
    Ok(mesh)
}

/// Velocities v + ω × (x − c) about the centroid c of `pts`, and the fixed flags of a body.
fn body_motion(
    pts: &[[f64; 3]],
    motion: &BodyMotion,
    path: &str,
) -> Result<(Vec<Vec3>, Vec<bool>), SceneError> {
    let v = finite3(&join(path, "velocity"), motion.velocity)?;
    let w = finite3(&join(path, "angular_velocity"), motion.angular_velocity)?;
    let n = pts.len() as f64;
    let c: [f64; 3] = [0, 1, 2].map(|a| pts.iter().map(|p| p[a]).sum::<f64>() / n);
    let vel = pts
        .iter()
        .map(|p| {
            let r = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
            vec3([
                v[0] + w[1] * r[2] - w[2] * r[1],
                v[1] + w[2] * r[0] - w[0] * r[2],
                v[2] + w[0] * r[1] - w[1] * r[0],
            ])
        })
        .collect();
    let fixed = match &motion.fixed {
        None => vec![false; pts.len()],
        Some(b) => {
            let fpath = join(path, "fixed");
            ordered_box(&fpath, b.min, b.max)?;
            pts.iter()
                .map(|p| (0..3).all(|a| p[a] > b.min[a] && p[a] < b.max[a]))
                .collect()
        }
    };
    if fixed.iter().all(|&f| f) {
        return Err(SceneError::at(
            join(path, "fixed"),
            "the fixed box holds every particle of the body: nothing would move",
        ));
    }
    Ok((vel, fixed))
}

/// Add one elastic body's particles (lattice volume d³) and return it, ids as created.
fn push_body(
    particles: &mut Particles,
    pts: &[[f64; 3]],
    vel: &[Vec3],
    fixed: Vec<bool>,
    d: f64,
    rho0: Real,
    mat: usize,
) -> ElasticBody {
    let mass = rho0 * (d * d * d) as Real;
    let first = particles.len() as u32;
    for (p, v) in pts.iter().zip(vel) {
        particles.push(vec3(*p), *v, mass, rho0, mat as u16);
    }
    ElasticBody {
        ids: (first..particles.len() as u32).collect(),
        fixed,
    }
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
    let contact_distance = sim.contact_distance;
    if !(contact_distance.is_finite() && (0.0..1.0).contains(&contact_distance)) {
        return Err(SceneError::at(
            "simulation.contact_distance",
            format!("expected a number of particle spacings in [0, 1), found {contact_distance}"),
        ));
    }
    let pressure = Pressure::parse(&sim.pressure, "simulation.pressure")?;
    let periodic = periodic_axes(&sim.periodic, d, h)?;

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
            viscosity: viscosity(&m.viscosity, &join(&path, "viscosity"), m.density)?,
            elasticity: elasticity(&m.elasticity, &join(&path, "elasticity"))?,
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
    // Per sample of `boundary` and of `lattice_walls`: where the wall's surface is (see
    // `WallSurface`) and its surface velocity.
    let (mut boundary_surface, mut lattice_surface) = (Vec::new(), Vec::new());
    let implicit = !matches!(pressure, Pressure::Wcsph(_));
    let mut counts = vec![0usize; materials.len()];
    let mut bodies: Vec<ElasticBody> = Vec::new();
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
                let mat = material_index(&materials, &b.material, &path, false)?;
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
                let (dst, surf) = if implicit {
                    (&mut lattice_walls, &mut lattice_surface)
                } else {
                    (&mut boundary, &mut boundary_surface)
                };
                dst.extend(pts.iter().map(|p| vec3(*p)));
                // The fluid side of a container wall is its inner box: the nearest point of it.
                surf.extend(pts.iter().map(|p| {
                    let q = vec3(*p);
                    let inner = q.clamp(vec3(b.min), vec3(b.max));
                    WallSurface::behind(inner - q, Vec3::ZERO)
                }));
            }
            Object::WallBlock(w) => {
                ordered_box(&path, w.min, w.max)?;
                let velocity = vec3(finite3(&join(&path, "velocity"), w.velocity)?);
                let pts = sample::fill_box(w.min, w.max, d);
                if pts.is_empty() {
                    return Err(SceneError::at(
                        &path,
                        format!("the wall block holds no sample: each side must be at least the spacing d = 2r = {d} m"),
                    ));
                }
                let (dst, surf) = if implicit {
                    (&mut lattice_walls, &mut lattice_surface)
                } else {
                    (&mut boundary, &mut boundary_surface)
                };
                dst.extend(pts.iter().map(|p| vec3(*p)));
                // The fluid is outside the block: the nearest face, leaving out the faces of
                // periodic axes (a plate spanning the period has none there).
                surf.extend(pts.iter().map(|p| {
                    let mut best = (f64::INFINITY, Vec3::ZERO);
                    for a in (0..3).filter(|&a| !periodic.is_periodic(a)) {
                        for (dist, sign) in [(p[a] - w.min[a], -1.0), (w.max[a] - p[a], 1.0)] {
                            if dist < best.0 {
                                let mut n = Vec3::ZERO;
                                n[a] = sign;
                                best = (dist, n * dist as Real);
                            }
                        }
                    }
                    WallSurface::behind(best.1, velocity)
                }));
            }
            Object::MeshWall(m) => {
                let mesh = load_mesh(dir, &m.path, m.scale, m.translation, &path)?;
                let pts = sample::mesh_surface(&mesh, d);
                boundary.extend(pts.iter().map(|p| vec3(*p)));
                // Mesh samples lie on the surface itself.
                boundary_surface.extend(pts.iter().map(|_| WallSurface::default()));
            }
            Object::ElasticBlock(b) => {
                ordered_box(&path, b.min, b.max)?;
                let mat = material_index(&materials, &b.material, &path, true)?;
                let pts = sample::fill_box(b.min, b.max, d);
                if pts.is_empty() {
                    return Err(SceneError::at(
                        &path,
                        format!("the elastic block holds no particle: each side must be at least the spacing d = 2r = {d} m"),
                    ));
                }
                let (vel, fixed) = body_motion(&pts, &b.motion, &path)?;
                let rho0 = materials[mat].density;
                bodies.push(push_body(&mut particles, &pts, &vel, fixed, d, rho0, mat));
                counts[mat] += pts.len();
            }
            Object::ElasticMesh(m) => {
                let mat = material_index(&materials, &m.material, &path, true)?;
                let mesh = load_mesh(dir, &m.path, m.scale, m.translation, &path)?;
                let pts = sample::fill_mesh(&mesh, d)
                    .map_err(|e| SceneError::at(join(&path, "path"), format!("{}: {e}", m.path)))?;
                if pts.is_empty() {
                    return Err(SceneError::at(
                        join(&path, "path"),
                        format!("the mesh encloses no lattice point at spacing d = 2r = {d} m"),
                    ));
                }
                let (vel, fixed) = body_motion(&pts, &m.motion, &path)?;
                let rho0 = materials[mat].density;
                bodies.push(push_body(&mut particles, &pts, &vel, fixed, d, rho0, mat));
                counts[mat] += pts.len();
            }
        }
    }
    if particles.is_empty() {
        return Err(SceneError::at(
            "objects",
            "expected at least one fluid_block, elastic_block or elastic_mesh: the scene has no dynamic particles",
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
        contact: unisph::contact::ContactGuard {
            distance: contact_distance as Real,
            ..Default::default()
        },
        periodic,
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
    // Surface samples come first in the boundary set, then the lattice samples.
    boundary_surface.extend(lattice_surface);
    world.boundary.set_surfaces(boundary_surface);
    if periodic.any() && !bodies.is_empty() {
        return Err(SceneError::at(
            "simulation.periodic",
            "elastic bodies cannot live in a periodic domain yet: remove the periodic axes or the elastic objects",
        ));
    }
    let mut left_out = 0;
    if implicit {
        let mut out = world.start_overlaps(START_OVERLAP);
        // Elastic bodies are kept whole: a hole would be a defect in the solid.
        let elastic: Vec<bool> = materials.iter().map(|m| m.elasticity.is_some()).collect();
        for (o, &m) in out.iter_mut().zip(&world.particles.material) {
            *o &= !elastic[m as usize];
        }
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
            for b in &mut bodies {
                b.ids.iter_mut().for_each(|id| *id = new_id[*id as usize]);
            }
            world.leave_out(&out);
        }
    }
    world
        .add_elastic_bodies(&bodies)
        .map_err(|e| SceneError::at("objects", e.to_string()))?;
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
        elastic_bodies: bodies.len(),
        fixed_particles: bodies
            .iter()
            .map(|b| b.fixed.iter().filter(|&&f| f).count())
            .sum(),
        regularised_corrections: world.solids.regularised,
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
