//! Rigid bodies of a scene (Gissler et al. 2019, `unisph::rigid`): one layer of surface samples
//! at spacing ≈ d, half a spacing inside the body's surface (as the first layer of a lattice wall
//! lies half a spacing behind its surface: the fluid then rests against the surface itself), and
//! mass, centre and inertia from the solid shape.

use unisph::rigid::RigidBody;
use unisph::{Mat3, Quat, Real, Vec3};

use super::checks::{finite3, ordered_box, positive, vec3};
use super::objects::{Sampled, Sampling};
use crate::error::{join, SceneError};
use crate::obj::TriMesh;
use crate::schema::{RigidBoxSpec, RigidMeshSpec, RigidProps, RigidSphereSpec};

/// The solid a rigid body occupies, to test overlaps.
#[derive(Clone, Debug)]
pub(crate) enum Shape {
    /// A box, turned by `rotation` about its centre.
    Box {
        min: Vec3,
        max: Vec3,
        rotation: Quat,
    },
    Sphere {
        center: Vec3,
        radius: Real,
    },
    /// A closed mesh, its bounding box, and its samples, `inset` (d/2) inside its surface.
    Mesh {
        mesh: TriMesh,
        lo: Vec3,
        hi: Vec3,
        samples: Vec<Vec3>,
        inset: Real,
    },
}

impl Shape {
    /// Signed distance of `p` from the surface (negative inside). Exact for spheres and outside
    /// boxes; inside a box, minus the distance to the nearest face.
    pub fn distance(&self, p: Vec3) -> Real {
        match self {
            &Shape::Sphere { center, radius } => (p - center).length() - radius,
            Shape::Mesh {
                mesh,
                lo,
                hi,
                samples,
                inset,
            } => {
                // Outside its bounding box: outside, at least that far. Else inside or outside by
                // the winding number, at about the distance to the nearest sample less the inset.
                let outside = (*lo - p).max(p - *hi).max_element();
                if outside > *inset {
                    return outside;
                }
                let d = samples
                    .iter()
                    .map(|s| (*s - p).length())
                    .fold(Real::MAX, Real::min);
                let q = [p.x as f64, p.y as f64, p.z as f64];
                if crate::sample::winding_number(mesh, q).abs() > 0.5 {
                    -(d + inset)
                } else {
                    d - inset
                }
            }
            &Shape::Box { min, max, rotation } => {
                let c = 0.5 * (min + max);
                let half = 0.5 * (max - min);
                let q = (rotation.inverse() * (p - c)).abs() - half;
                q.max(Vec3::ZERO).length() + q.max_element().min(0.0)
            }
        }
    }
}

/// The initial rotation: Euler angles (degrees) about x, then y, then z.
fn rotation_of(b: &RigidProps, path: &str) -> Result<Quat, SceneError> {
    let [x, y, z] = finite3(&join(path, "rotation"), b.rotation)?.map(|a| a.to_radians() as Real);
    Ok(Quat::from_rotation_z(z) * Quat::from_rotation_y(y) * Quat::from_rotation_x(x))
}

/// A body's mass from `density` or `mass` (one of them) and its volume.
fn mass_of(b: &RigidProps, volume: f64, path: &str) -> Result<f64, SceneError> {
    match (b.density, b.mass) {
        (Some(_), Some(_)) => Err(SceneError::at(
            path,
            "give either `density` (kg/m³) or `mass` (kg), not both",
        )),
        (Some(rho), None) => Ok(positive(&join(path, "density"), rho)? * volume),
        (None, Some(m)) => positive(&join(path, "mass"), m),
        (None, None) => Err(SceneError::at(
            path,
            "missing field `density` (kg/m³) or `mass` (kg)",
        )),
    }
}

/// The body of `samples` (in its own frame, about `center`), turned by the scene's rotation;
/// `orientation` is what it reports as its starting orientation.
#[allow(clippy::too_many_arguments)]
fn body(
    b: &RigidProps,
    path: &str,
    samples: Vec<(Vec3, Vec3)>,
    mass: f64,
    center: Vec3,
    inertia: Mat3,
    orientation: Quat,
) -> Result<RigidBody, SceneError> {
    let velocity = vec3(finite3(&join(path, "velocity"), b.velocity)?);
    let angular_velocity = vec3(finite3(
        &join(path, "angular_velocity"),
        b.angular_velocity,
    )?);
    if !(b.friction.is_finite() && b.friction >= 0.0) {
        return Err(SceneError::at(
            join(path, "friction"),
            format!("expected a friction coefficient ≥ 0, found {}", b.friction),
        ));
    }
    let r = rotation_of(b, path)?;
    let m = Mat3::from_quat(r);
    Ok(RigidBody {
        name: path.to_string(),
        samples: samples
            .iter()
            .map(|s| center + r * (s.0 - center))
            .collect(),
        normals: samples.iter().map(|s| r * s.1).collect(),
        mass: mass as Real,
        center,
        inertia: m * inertia * m.transpose(),
        orientation,
        velocity,
        angular_velocity,
        friction: b.friction as Real,
        kinematic: b.kinematic,
    })
}

/// Samples on the surface of the box [lo, hi], on a grid of n_a intervals per axis (spacing ≤ d),
/// with outward normals (edges and corners: the normalised sum of their faces').
fn box_surface(lo: Vec3, hi: Vec3, d: f64) -> Vec<(Vec3, Vec3)> {
    let size = hi - lo;
    let n: [usize; 3] = std::array::from_fn(|a| ((size[a] as f64 / d).round() as usize).max(1));
    let mut out = Vec::new();
    for i in 0..=n[0] {
        for j in 0..=n[1] {
            for k in 0..=n[2] {
                let idx = [i, j, k];
                let mut normal = Vec3::ZERO;
                for a in 0..3 {
                    if idx[a] == 0 {
                        normal[a] = -1.0;
                    } else if idx[a] == n[a] {
                        normal[a] = 1.0;
                    }
                }
                if normal == Vec3::ZERO {
                    continue;
                }
                let t = Vec3::new(
                    i as Real / n[0] as Real,
                    j as Real / n[1] as Real,
                    k as Real / n[2] as Real,
                );
                out.push((lo + size * t, normal.normalize()));
            }
        }
    }
    out
}

/// Fibonacci-sphere samples of radius `r` about `c`, about one per d².
fn sphere_surface(c: Vec3, r: f64, d: f64) -> Vec<(Vec3, Vec3)> {
    let n = ((4.0 * std::f64::consts::PI * r * r / (d * d)).round() as usize).max(6);
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let ring = (1.0 - y * y).sqrt();
            let phi = golden * i as f64;
            let dir = Vec3::new(
                (ring * phi.cos()) as Real,
                y as Real,
                (ring * phi.sin()) as Real,
            );
            (c + dir * r as Real, dir)
        })
        .collect()
}

pub(crate) fn rigid_box(
    b: &RigidBoxSpec,
    path: &str,
    how: &Sampling,
    out: &mut Sampled,
) -> Result<(), SceneError> {
    ordered_box(path, b.min, b.max)?;
    let d = how.spacing;
    let size: [f64; 3] = std::array::from_fn(|a| b.max[a] - b.min[a]);
    if let Some(a) = (0..3).find(|&a| size[a] < 2.0 * d) {
        return Err(SceneError::at(
            path,
            format!(
                "the box is {} m along axis {a}: a rigid body must be at least two spacings d = 2r = {d} m thick",
                size[a]
            ),
        ));
    }
    let volume = size[0] * size[1] * size[2];
    let mass = mass_of(&b.body, volume, path)?;
    let (lo, hi) = (vec3(b.min), vec3(b.max));
    let half = Vec3::splat(0.5 * d as Real);
    let area = 2.0 * (size[0] * size[1] + size[1] * size[2] + size[2] * size[0]);
    out.budget.take(
        path,
        (b.min, b.max),
        0.0,
        super::budget::surface_points(area, d),
    )?;
    let samples = box_surface(lo + half, hi - half, d);
    let [x, y, z] = size;
    let m12 = mass / 12.0;
    let inertia = Mat3::from_diagonal(Vec3::new(
        (m12 * (y * y + z * z)) as Real,
        (m12 * (x * x + z * z)) as Real,
        (m12 * (x * x + y * y)) as Real,
    ));
    let center = 0.5 * (lo + hi);
    let rotation = rotation_of(&b.body, path)?;
    out.rigid.push(body(
        &b.body, path, samples, mass, center, inertia, rotation,
    )?);
    out.rigid_shapes.push((
        Shape::Box {
            min: lo,
            max: hi,
            rotation,
        },
        path.to_string(),
    ));
    Ok(())
}

pub(crate) fn rigid_sphere(
    b: &RigidSphereSpec,
    path: &str,
    how: &Sampling,
    out: &mut Sampled,
) -> Result<(), SceneError> {
    let c = vec3(finite3(&join(path, "center"), b.center)?);
    let r = positive(&join(path, "radius"), b.radius)?;
    let d = how.spacing;
    if r < d {
        return Err(SceneError::at(
            join(path, "radius"),
            format!("expected a radius of at least the spacing d = 2r = {d} m, found {r}"),
        ));
    }
    let volume = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    let mass = mass_of(&b.body, volume, path)?;
    let area = 4.0 * std::f64::consts::PI * r * r;
    let reach = (b.center.map(|x| x - r), b.center.map(|x| x + r));
    out.budget
        .take(path, reach, 0.0, super::budget::surface_points(area, d))?;
    let samples = sphere_surface(c, r - 0.5 * d, d);
    let inertia = Mat3::from_diagonal(Vec3::splat((0.4 * mass * r * r) as Real));
    let rotation = rotation_of(&b.body, path)?;
    out.rigid
        .push(body(&b.body, path, samples, mass, c, inertia, rotation)?);
    out.rigid_shapes.push((
        Shape::Sphere {
            center: c,
            radius: r as Real,
        },
        path.to_string(),
    ));
    Ok(())
}

pub(crate) fn rigid_mesh(
    m: &RigidMeshSpec,
    path: &str,
    how: &Sampling,
    out: &mut Sampled,
) -> Result<(), SceneError> {
    let mut mesh = super::objects::load_mesh(how.dir, &m.path, m.scale, m.translation, path)?;
    crate::sample::check_closed(&mesh).map_err(|e| SceneError::at(join(path, "path"), e))?;
    // The rotation turns the mesh itself about its centre of mass, so that its solid, samples and
    // overlap tests agree.
    let rotation = rotation_of(&m.body, path)?;
    let (_, c0, _) = mesh_moments(&mesh);
    let pivot = Vec3::new(c0[0] as Real, c0[1] as Real, c0[2] as Real);
    for v in mesh.vertices.iter_mut() {
        let p = pivot + rotation * (vec3(*v) - pivot);
        *v = [p.x as f64, p.y as f64, p.z as f64];
    }
    let (volume, center, second) = mesh_moments(&mesh);
    if volume.is_nan() || volume <= 0.0 {
        return Err(SceneError::at(
            join(path, "path"),
            format!(
                "the mesh encloses a volume of {volume} m³: it must be closed and wound counter-clockwise seen from outside (normals outward)"
            ),
        ));
    }
    let mass = mass_of(&m.body, volume, path)?;
    let d = how.spacing;
    out.budget.take(
        path,
        mesh.bounds(),
        0.0,
        super::budget::mesh_points(&mesh, d),
    )?;
    let samples: Vec<(Vec3, Vec3)> = crate::sample::mesh_surface_with_normals(&mesh, d)
        .into_iter()
        .map(|(x, n)| {
            let n = vec3(n);
            (vec3(x) - n * (0.5 * d) as Real, n)
        })
        .collect();
    // Inertia about the centre from the second moments of the solid: ρ (tr(C) I − C).
    let rho = mass / volume;
    let c = second;
    let tr = c[0][0] + c[1][1] + c[2][2];
    let col = |j: usize| {
        Vec3::new(
            (rho * ((if j == 0 { tr } else { 0.0 }) - c[0][j])) as Real,
            (rho * ((if j == 1 { tr } else { 0.0 }) - c[1][j])) as Real,
            (rho * ((if j == 2 { tr } else { 0.0 }) - c[2][j])) as Real,
        )
    };
    let inertia = Mat3::from_cols(col(0), col(1), col(2));
    let center = Vec3::new(center[0] as Real, center[1] as Real, center[2] as Real);
    let (mut lo, mut hi) = (Vec3::splat(Real::MAX), Vec3::splat(Real::MIN));
    for v in &mesh.vertices {
        lo = lo.min(vec3(*v));
        hi = hi.max(vec3(*v));
    }
    let positions: Vec<Vec3> = samples.iter().map(|s| s.0).collect();
    // The mesh is already turned; its own frame is the file's.
    let (m_turn, turn_inv) = (Mat3::from_quat(rotation), rotation.inverse());
    let own: Vec<(Vec3, Vec3)> = samples
        .iter()
        .map(|&(x, n)| (center + turn_inv * (x - center), turn_inv * n))
        .collect();
    let own_inertia = m_turn.transpose() * inertia * m_turn;
    out.rigid.push(body(
        &m.body,
        path,
        own,
        mass,
        center,
        own_inertia,
        rotation,
    )?);
    out.rigid_shapes.push((
        Shape::Mesh {
            mesh,
            lo,
            hi,
            samples: positions,
            inset: (0.5 * d) as Real,
        },
        path.to_string(),
    ));
    Ok(())
}

/// Volume, centre of mass and second moments about the centre (C = ∫ (x − c)(x − c)ᵀ dV) of the
/// solid a closed, outward-wound mesh bounds: sums over the tetrahedra from the origin to each
/// triangle (∫ x xᵀ over one is det/120 · (Σ v vᵀ + (Σ v)(Σ v)ᵀ)).
fn mesh_moments(mesh: &TriMesh) -> (f64, [f64; 3], [[f64; 3]; 3]) {
    let (mut vol, mut first, mut second) = (0.0, [0.0; 3], [[0.0; 3]; 3]);
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
        let det = a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
            + a[2] * (b[0] * c[1] - b[1] * c[0]);
        vol += det / 6.0;
        let sum = [0, 1, 2].map(|k| a[k] + b[k] + c[k]);
        for i in 0..3 {
            first[i] += det / 24.0 * sum[i];
            for j in 0..3 {
                second[i][j] +=
                    det / 120.0 * (a[i] * a[j] + b[i] * b[j] + c[i] * c[j] + sum[i] * sum[j]);
            }
        }
    }
    let center = first.map(|f| f / vol);
    for i in 0..3 {
        for j in 0..3 {
            second[i][j] -= vol * center[i] * center[j];
        }
    }
    (vol, center, second)
}

/// Refuse bodies that start inside each other or inside a wall: a body's samples lie d/2 inside
/// its surface, so two surfaces overlap when samples of different bodies, or a body sample and a
/// lattice wall sample (d/2 behind its wall's surface), are closer than d (a surface wall sample:
/// d/2).
pub(crate) fn check_overlaps(out: &Sampled, d: f64) -> Result<(), SceneError> {
    use unisph::neighbors::CellGrid;
    let limit = (0.99 * d) as Real;
    // Lattice wall samples lie d/2 behind their wall's surface, surface samples (mesh walls, and
    // box walls under WCSPH) on it: a body sample d/2 inside its own surface touches them at d
    // and d/2.
    let walls: Vec<Vec3> = out
        .walls
        .surface
        .iter()
        .chain(&out.walls.lattice)
        .copied()
        .collect();
    let n_surface = out.walls.surface.len();
    let wall_limit = |w: usize| if w < n_surface { 0.5 * limit } else { limit };
    let mut samples = Vec::new();
    let mut owner = Vec::new();
    for (a, b) in out.rigid.iter().enumerate() {
        samples.extend_from_slice(&b.samples);
        owner.extend(std::iter::repeat_n(a, b.samples.len()));
    }
    // The deepest overlap of each body with the walls and with each other body.
    let mut worst: Vec<(Real, Option<usize>)> = vec![(0.0, None); out.rigid.len()];
    if !walls.is_empty() {
        let grid = CellGrid::build(&walls, limit);
        let near = grid.neighbors(&samples, limit, false);
        for (s, &a) in owner.iter().enumerate() {
            for &w in near.of(s) {
                let o = wall_limit(w as usize) - (samples[s] - walls[w as usize]).length();
                if o > worst[a].0 && worst[a].1.is_none() {
                    worst[a].0 = o;
                }
            }
        }
        if let Some((a, &(o, _))) = worst.iter().enumerate().find(|(_, w)| w.0 > 0.0) {
            return Err(SceneError::at(
                &out.rigid_shapes[a].1,
                format!(
                    "the rigid body starts inside a wall, overlapping it by {o:.4} m: move it at least that far away"
                ),
            ));
        }
    }
    let grid = CellGrid::build(&samples, limit);
    let near = grid.neighbors(&samples, limit, true);
    for (s, &a) in owner.iter().enumerate() {
        for &t in near.of(s) {
            let b = owner[t as usize];
            if b > a {
                let o = limit - (samples[s] - samples[t as usize]).length();
                if o > worst[a].0 {
                    worst[a] = (o, Some(b));
                }
            }
        }
    }
    if let Some((a, &(o, Some(b)))) = worst.iter().enumerate().find(|(_, w)| w.1.is_some()) {
        return Err(SceneError::at(
            &out.rigid_shapes[a].1,
            format!(
                "the rigid body starts overlapping {} by {o:.4} m: move them at least that far apart",
                out.rigid_shapes[b].1
            ),
        ));
    }
    Ok(())
}

/// Which particles lie inside a rigid body or closer than d/2 to its surface (fluid placed where
/// a body is): they are left out.
pub(crate) fn inside_bodies(out: &Sampled, x: &[Vec3], d: f64) -> Vec<bool> {
    let margin = (0.5 * d * (1.0 - 1e-3)) as Real;
    x.iter()
        .map(|&p| out.rigid_shapes.iter().any(|(s, _)| s.distance(p) < margin))
        .collect()
}
