//! Scene objects sampled into particles and wall samples.

use std::path::Path;

use unisph::boundary::WallSurface;
use unisph::elasticity::ElasticBody;
use unisph::particles::Particles;
use unisph::periodic::Periodic;
use unisph::world::{Material, Walls};
use unisph::{Real, Vec3};

use super::budget::{self, Budget};
use super::checks::{finite3, ordered_box, positive, vec3};
use crate::error::{join, SceneError};
use crate::sample;
use crate::schema::{
    BodyMotion, BoxContainerSpec, ElasticBlockSpec, ElasticMeshSpec, FluidBlockSpec,
    FluidSphereSpec, MeshWallSpec, Object, WallBlockSpec,
};

/// What the objects of a scene become.
#[derive(Default)]
pub(crate) struct Sampled {
    pub particles: Particles,
    /// Surface samples (Akinci volumes) and lattice samples, and where each one's wall surface
    /// is (see `WallSurface`).
    pub walls: Walls,
    pub surface_of_surface: Vec<WallSurface>,
    pub surface_of_lattice: Vec<WallSurface>,
    pub bodies: Vec<ElasticBody>,
    /// Rigid bodies and the solid each occupies (with its JSON path).
    pub rigid: Vec<unisph::rigid::RigidBody>,
    pub rigid_shapes: Vec<(super::rigid::Shape, String)>,
    /// Particles per material.
    pub counts: Vec<usize>,
    /// Lowest and highest fluid particle along `up`, and the fastest initial fluid speed.
    pub low: f64,
    pub high: f64,
    pub fastest: f64,
    /// What the objects will cost, counted before each is sampled.
    pub budget: Budget,
}

/// How the objects are sampled.
pub(crate) struct Sampling<'a> {
    pub dir: &'a Path,
    pub materials: &'a [Material],
    /// Particle spacing d (m).
    pub spacing: f64,
    /// The axis against gravity.
    pub up: usize,
    /// Box walls continue the fluid lattice (the implicit solvers).
    pub lattice_walls: bool,
    pub periodic: &'a Periodic,
    /// Bytes the scene may take (`None`: the memory available now).
    pub max_memory: Option<u64>,
}

/// Sample every object of the scene.
pub(crate) fn sample_objects(
    objects: &[serde_json::Value],
    how: &Sampling,
) -> Result<Sampled, SceneError> {
    if objects.is_empty() {
        return Err(SceneError::at("objects", "expected at least one object"));
    }
    let mut out = Sampled {
        counts: vec![0; how.materials.len()],
        low: f64::INFINITY,
        high: f64::NEG_INFINITY,
        budget: Budget::new(how.max_memory, how.spacing),
        ..Sampled::default()
    };
    for (i, value) in objects.iter().enumerate() {
        let path = format!("objects[{i}]");
        match Object::parse(value, &path)? {
            Object::FluidBlock(b) => fluid_block(&b, &path, how, &mut out)?,
            Object::FluidSphere(s) => fluid_sphere(&s, &path, how, &mut out)?,
            Object::BoxContainer(b) => box_container(&b, &path, how, &mut out)?,
            Object::WallBlock(w) => wall_block(&w, &path, how, &mut out)?,
            Object::MeshWall(m) => mesh_wall(&m, &path, how, &mut out)?,
            Object::ElasticBlock(b) => elastic_block(&b, &path, how, &mut out)?,
            Object::ElasticMesh(m) => elastic_mesh(&m, &path, how, &mut out)?,
            Object::RigidBox(b) => super::rigid::rigid_box(&b, &path, how, &mut out)?,
            Object::RigidSphere(b) => super::rigid::rigid_sphere(&b, &path, how, &mut out)?,
            Object::RigidMesh(m) => super::rigid::rigid_mesh(&m, &path, how, &mut out)?,
        }
    }
    super::rigid::check_overlaps(&out, how.spacing)?;
    if out.particles.is_empty() && out.rigid.is_empty() {
        return Err(SceneError::at(
            "objects",
            "expected at least one fluid_block, fluid_sphere, elastic_block, elastic_mesh or rigid body: the scene has nothing that moves",
        ));
    }
    Ok(out)
}

fn fluid_block(
    b: &FluidBlockSpec,
    path: &str,
    how: &Sampling,
    out: &mut Sampled,
) -> Result<(), SceneError> {
    ordered_box(path, b.min, b.max)?;
    finite3(&join(path, "velocity"), b.velocity)?;
    let mat = material_index(how.materials, &b.material, path, false)?;
    let pts = fill_block(path, b.min, b.max, "fluid block", true, how, out)?;
    add_fluid(&pts, mat, b.velocity, how, out);
    Ok(())
}

/// The lattice points of the block's box inside the ellipsoid |(x − c)/(r s)| ≤ 1.
fn fluid_sphere(
    s: &FluidSphereSpec,
    path: &str,
    how: &Sampling,
    out: &mut Sampled,
) -> Result<(), SceneError> {
    finite3(&join(path, "center"), s.center)?;
    positive(&join(path, "radius"), s.radius)?;
    for (a, &k) in s.scale.iter().enumerate() {
        positive(&format!("{}[{a}]", join(path, "scale")), k)?;
    }
    finite3(&join(path, "velocity"), s.velocity)?;
    let mat = material_index(how.materials, &s.material, path, false)?;
    let semi: [f64; 3] = std::array::from_fn(|a| s.radius * s.scale[a]);
    let min = std::array::from_fn(|a| s.center[a] - semi[a]);
    let max = std::array::from_fn(|a| s.center[a] + semi[a]);
    let no_particle = || {
        SceneError::at(
            join(path, "radius"),
            format!(
                "the fluid sphere holds no particle: each of its diameters must be at least the spacing d = 2r = {} m",
                how.spacing
            ),
        )
    };
    if semi.iter().any(|&a| 2.0 * a < how.spacing) {
        return Err(no_particle());
    }
    let inside = |p: &[f64; 3]| {
        (0..3)
            .map(|a| ((p[a] - s.center[a]) / semi[a]).powi(2))
            .sum::<f64>()
            <= 1.0
    };
    let pts: Vec<[f64; 3]> = fill_block(path, min, max, "fluid sphere", true, how, out)?
        .into_iter()
        .filter(inside)
        .collect();
    if pts.is_empty() {
        return Err(no_particle());
    }
    add_fluid(&pts, mat, s.velocity, how, out);
    Ok(())
}

/// Fluid particles of material `mat` at `pts`, moving at `velocity`.
fn add_fluid(pts: &[[f64; 3]], mat: usize, velocity: [f64; 3], how: &Sampling, out: &mut Sampled) {
    let d = how.spacing;
    let rho0 = how.materials[mat].density;
    let mass = rho0 * (d * d * d) as Real;
    for p in pts {
        out.low = out.low.min(p[how.up]);
        out.high = out.high.max(p[how.up]);
        out.particles
            .push(vec3(*p), vec3(velocity), mass, rho0, mat as u16);
    }
    out.fastest = out
        .fastest
        .max(velocity.iter().map(|x| x * x).sum::<f64>().sqrt());
    out.counts[mat] += pts.len();
}

/// The lattice points of the block [min, max] of the object at `path` (a `what`), counted first
/// as particles (`dynamic`) or wall samples; a block thinner than the spacing is refused.
fn fill_block(
    path: &str,
    min: [f64; 3],
    max: [f64; 3],
    what: &str,
    dynamic: bool,
    how: &Sampling,
    out: &mut Sampled,
) -> Result<Vec<[f64; 3]>, SceneError> {
    let d = how.spacing;
    let n = budget::box_points(min, max, d);
    let (particles, samples) = if dynamic { (n, 0.0) } else { (0.0, n) };
    out.budget.take(path, (min, max), particles, samples)?;
    let pts = sample::fill_box(min, max, d);
    if pts.is_empty() {
        let holds = if dynamic { "particle" } else { "sample" };
        return Err(SceneError::at(
            path,
            format!("the {what} holds no {holds}: each side must be at least the spacing d = 2r = {d} m"),
        ));
    }
    Ok(pts)
}

fn box_container(
    b: &BoxContainerSpec,
    path: &str,
    how: &Sampling,
    out: &mut Sampled,
) -> Result<(), SceneError> {
    ordered_box(path, b.min, b.max)?;
    if !(1..=4).contains(&b.layers) {
        return Err(SceneError::at(
            join(path, "layers"),
            format!("expected 1 to 4, found {}", b.layers),
        ));
    }
    // The walls continue the fluid lattice at a spacing d. Under the implicit solvers they are
    // lattice samples (volume d³ and density rows of their own, see
    // unisph::boundary::BoundarySet); WCSPH keeps Akinci volumes, and its resting column
    // measured closer to ρ₀ g (H − y) with them (worst layer 4.4 % against 6.2 % with lattice
    // volumes, tests/wcsph.rs).
    let d = how.spacing;
    let t = (b.layers as f64 + 1.0) * d;
    let outer = (b.min.map(|x| x - t), b.max.map(|x| x + t));
    out.budget.take(
        path,
        outer,
        0.0,
        budget::container_points(b.min, b.max, d, b.layers),
    )?;
    let pts = sample::box_container(b.min, b.max, d, d, b.layers, b.open_top.then_some(how.up));
    // The fluid side of a container wall is its inner box: the nearest point of it.
    let surfaces = pts.iter().map(|p| {
        let q = vec3(*p);
        let inner = q.clamp(vec3(b.min), vec3(b.max));
        WallSurface::behind(inner - q, Vec3::ZERO)
    });
    push_walls(out, how.lattice_walls, &pts, surfaces);
    Ok(())
}

/// Add wall samples `pts` with their surfaces, to the lattice samples or the surface samples.
fn push_walls(
    out: &mut Sampled,
    lattice: bool,
    pts: &[[f64; 3]],
    surfaces: impl Iterator<Item = WallSurface>,
) {
    let (dst, surf) = if lattice {
        (&mut out.walls.lattice, &mut out.surface_of_lattice)
    } else {
        (&mut out.walls.surface, &mut out.surface_of_surface)
    };
    dst.extend(pts.iter().map(|p| vec3(*p)));
    surf.extend(surfaces);
}

fn wall_block(
    w: &WallBlockSpec,
    path: &str,
    how: &Sampling,
    out: &mut Sampled,
) -> Result<(), SceneError> {
    ordered_box(path, w.min, w.max)?;
    let velocity = vec3(finite3(&join(path, "velocity"), w.velocity)?);
    let pts = fill_block(path, w.min, w.max, "wall block", false, how, out)?;
    // The fluid is outside the block: the nearest face, leaving out the faces of periodic axes
    // (a plate spanning the period has none there).
    let periodic = how.periodic;
    let surfaces = pts.iter().map(|p| {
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
    });
    push_walls(out, how.lattice_walls, &pts, surfaces);
    Ok(())
}

fn mesh_wall(
    m: &MeshWallSpec,
    path: &str,
    how: &Sampling,
    out: &mut Sampled,
) -> Result<(), SceneError> {
    let mesh = load_mesh(how.dir, &m.path, m.scale, m.translation, path)?;
    out.budget.take(
        path,
        mesh.bounds(),
        0.0,
        budget::mesh_points(&mesh, how.spacing),
    )?;
    let pts = sample::mesh_surface(&mesh, how.spacing);
    // Mesh samples lie on the surface itself.
    push_walls(out, false, &pts, pts.iter().map(|_| WallSurface::default()));
    Ok(())
}

fn elastic_block(
    b: &ElasticBlockSpec,
    path: &str,
    how: &Sampling,
    out: &mut Sampled,
) -> Result<(), SceneError> {
    ordered_box(path, b.min, b.max)?;
    let mat = material_index(how.materials, &b.material, path, true)?;
    let pts = fill_block(path, b.min, b.max, "elastic block", true, how, out)?;
    add_body(&pts, &b.motion, mat, path, how, out)
}

fn elastic_mesh(
    m: &ElasticMeshSpec,
    path: &str,
    how: &Sampling,
    out: &mut Sampled,
) -> Result<(), SceneError> {
    let mat = material_index(how.materials, &m.material, path, true)?;
    let mesh = load_mesh(how.dir, &m.path, m.scale, m.translation, path)?;
    let d = how.spacing;
    out.budget
        .take(path, mesh.bounds(), budget::mesh_box_points(&mesh, d), 0.0)?;
    let pts = sample::fill_mesh(&mesh, d)
        .map_err(|e| SceneError::at(join(path, "path"), format!("{}: {e}", m.path)))?;
    if pts.is_empty() {
        return Err(SceneError::at(
            join(path, "path"),
            format!("the mesh encloses no lattice point at spacing d = 2r = {d} m"),
        ));
    }
    add_body(&pts, &m.motion, mat, path, how, out)
}

/// One solid body of material `mat` at `pts`, moving as `motion` says.
fn add_body(
    pts: &[[f64; 3]],
    motion: &BodyMotion,
    mat: usize,
    path: &str,
    how: &Sampling,
    out: &mut Sampled,
) -> Result<(), SceneError> {
    let (vel, fixed) = body_motion(pts, motion, path)?;
    let rho0 = how.materials[mat].density;
    let body = push_body(&mut out.particles, pts, &vel, fixed, how.spacing, rho0, mat);
    out.bodies.push(body);
    out.counts[mat] += pts.len();
    Ok(())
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
    match (elastic, materials[mat].solid) {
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

/// The largest OBJ file read (bytes): 30 M triangles.
const MAX_MESH_BYTES: u64 = 1 << 30;

/// Read and parse the OBJ file of `path`.path, scaled and translated.
pub(crate) fn load_mesh(
    dir: &Path,
    file: &str,
    scale: f64,
    translation: [f64; 3],
    path: &str,
) -> Result<crate::obj::TriMesh, SceneError> {
    let scale = positive(&join(path, "scale"), scale)?;
    let t = finite3(&join(path, "translation"), translation)?;
    let mesh_path = dir.join(file);
    // A device or a pipe is read until it ends, if ever (/dev/urandom: 1.9 GB before it was
    // killed; a FIFO blocked for ever).
    let meta = std::fs::metadata(&mesh_path).map_err(|e| {
        SceneError::at(
            join(path, "path"),
            format!("cannot read mesh file {}: {e}", mesh_path.display()),
        )
    })?;
    if !meta.is_file() {
        return Err(SceneError::at(
            join(path, "path"),
            format!(
                "{} is not a regular file (a mesh must be an OBJ file)",
                mesh_path.display()
            ),
        ));
    }
    if meta.len() > MAX_MESH_BYTES {
        return Err(SceneError::at(
            join(path, "path"),
            format!(
                "{} is {} MiB, more than the {} MiB an OBJ mesh may be",
                mesh_path.display(),
                meta.len() >> 20,
                MAX_MESH_BYTES >> 20
            ),
        ));
    }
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
