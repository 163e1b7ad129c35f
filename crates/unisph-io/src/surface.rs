//! Surface meshes of fluid particles by splashsurf_lib (marching cubes over the SPH density of
//! the particles), written as OBJ.

use std::fmt::Write as _;
use std::path::Path;

use splashsurf_lib::nalgebra::Vector3;

/// Reconstruction parameters, in multiples of the particle radius r where they are lengths.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceParams {
    /// Smoothing length of the reconstruction's kernel (× r); its support is twice this, so 2
    /// is the solver's support radius 4r.
    pub smoothing_length: f32,
    /// Edge of the marching-cubes cells (× r).
    pub cube_size: f32,
    /// The iso-surface, as a fraction of the rest density.
    pub iso_surface_threshold: f32,
}

impl Default for SurfaceParams {
    fn default() -> Self {
        Self {
            smoothing_length: 2.0,
            cube_size: 0.5,
            iso_surface_threshold: 0.6,
        }
    }
}

/// A triangle mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub vertices: Vec<[f32; 3]>,
    /// Counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// The surface of the fluid the particles at `points` (radius `radius`, m) sample.
pub fn reconstruct(points: &[[f32; 3]], radius: f32, p: &SurfaceParams) -> Result<Mesh, String> {
    if points.is_empty() {
        return Ok(Mesh::default());
    }
    let positions: Vec<Vector3<f32>> = points.iter().map(|&x| Vector3::from(x)).collect();
    let mut params =
        splashsurf_lib::Parameters::new_relative(radius, 2.0 * p.smoothing_length, p.cube_size);
    params.iso_surface_threshold = p.iso_surface_threshold;
    let surface = splashsurf_lib::reconstruct_surface::<i64, f32>(&positions, &params)
        .map_err(|e| format!("surface reconstruction: {e}"))?;
    let mesh = &surface.mesh;
    let triangles = mesh.triangles.iter().map(|t| t.map(|i| i as u32)).collect();
    Ok(Mesh {
        vertices: mesh.vertices.iter().map(|v| [v.x, v.y, v.z]).collect(),
        triangles,
    })
}

impl Mesh {
    /// The enclosed volume (m³), by the divergence theorem (exact for a closed mesh).
    pub fn volume(&self) -> f64 {
        let v = |i: u32| self.vertices[i as usize].map(f64::from);
        self.triangles
            .iter()
            .map(|t| {
                let (a, b, c) = (v(t[0]), v(t[1]), v(t[2]));
                a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                    + a[2] * (b[0] * c[1] - b[1] * c[0])
            })
            .sum::<f64>()
            / 6.0
    }

    /// Edges with one face (holes) and edges with more than two or with two faces that run along
    /// them in the same direction (not a consistently oriented 2-manifold).
    pub fn defects(&self) -> (usize, usize) {
        let mut edges: std::collections::HashMap<(u32, u32), (u32, i32)> = Default::default();
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let (key, dir) = if a < b { ((a, b), 1) } else { ((b, a), -1) };
                let e = edges.entry(key).or_default();
                e.0 += 1;
                e.1 += dir;
            }
        }
        let open = edges.values().filter(|e| e.0 == 1).count();
        let bad = edges
            .values()
            .filter(|e| e.0 > 2 || (e.0 == 2 && e.1 != 0))
            .count();
        (open, bad)
    }

    /// Wavefront OBJ text.
    pub fn obj(&self) -> String {
        let mut s = String::with_capacity(40 * (self.vertices.len() + self.triangles.len()));
        s += "# unisph surface mesh\n";
        for v in &self.vertices {
            let _ = writeln!(s, "v {} {} {}", v[0], v[1], v[2]);
        }
        for t in &self.triangles {
            let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
        }
        s
    }
}

/// Read an OBJ file of triangles (`v` and `f` lines, as [`write_obj`] writes them; `f` entries
/// may carry `/texture/normal` indices, which are ignored).
pub fn read_obj(path: &Path) -> std::io::Result<Mesh> {
    let bad = |line: usize, what: &str| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{}: line {line}: {what}", path.display()),
        )
    };
    let text = std::fs::read_to_string(path)?;
    let mut mesh = Mesh::default();
    for (k, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f32> = it.filter_map(|x| x.parse().ok()).collect();
                if c.len() < 3 {
                    return Err(bad(k + 1, "a vertex without three numbers"));
                }
                mesh.vertices.push([c[0], c[1], c[2]]);
            }
            Some("f") => {
                let idx: Vec<u32> = it
                    .filter_map(|x| x.split('/').next()?.parse::<u32>().ok())
                    .collect();
                let n = mesh.vertices.len() as u32;
                if idx.len() != 3 || idx.iter().any(|&i| i == 0 || i > n) {
                    return Err(bad(
                        k + 1,
                        "a face that is not a triangle of earlier vertices",
                    ));
                }
                mesh.triangles.push([idx[0] - 1, idx[1] - 1, idx[2] - 1]);
            }
            _ => {}
        }
    }
    Ok(mesh)
}

/// Write the surface of one frame in an output folder `dir`: `surface/<stem>.obj` and
/// `surface/<stem>.vtu` (triangle cells, for ParaView), the VTU listed at `time` in `pvd` (the
/// series `<name>_surface.pvd`).
pub fn write_frame(
    dir: &Path,
    stem: &str,
    mesh: &Mesh,
    time: f64,
    pvd: &mut crate::PvdSeries,
) -> std::io::Result<()> {
    write_obj(&dir.join(format!("surface/{stem}.obj")), mesh)?;
    let rel = format!("surface/{stem}.vtu");
    crate::write_atomic(&dir.join(&rel), &crate::encode_mesh_vtu(mesh, time))?;
    pvd.push(time, &rel)
}

/// Write `mesh` as an OBJ file, atomically.
pub fn write_obj(path: &Path, mesh: &Mesh) -> std::io::Result<()> {
    crate::write_atomic(path, mesh.obj().as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Particles of radius r on the lattice of spacing 2r whose centres lie in a ball of radius
    /// `big` about the origin: the sampled sphere has the volume of their cells.
    fn ball(big: f32, r: f32) -> Vec<[f32; 3]> {
        let d = 2.0 * r;
        let n = (big / d).ceil() as i32 + 1;
        let mut out = Vec::new();
        for i in -n..=n {
            for j in -n..=n {
                for k in -n..=n {
                    let p = [
                        (i as f32 + 0.5) * d,
                        (j as f32 + 0.5) * d,
                        (k as f32 + 0.5) * d,
                    ];
                    if p.iter().map(|x| x * x).sum::<f32>() < big * big {
                        out.push(p);
                    }
                }
            }
        }
        out
    }

    /// A sphere of radius `shells` × 2r: concentric shells of particles at radii (k + ½) 2r,
    /// each with about one particle per (2r)² of its area (golden-angle spiral), so the sampled
    /// surface is smooth.
    fn shells(shells: usize, r: f32) -> Vec<[f32; 3]> {
        let d = 2.0 * r;
        let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
        let mut out = Vec::new();
        for k in 0..shells {
            let rho = (k as f32 + 0.5) * d;
            let m = (4.0 * std::f32::consts::PI * rho * rho / (d * d))
                .round()
                .max(1.0) as usize;
            for i in 0..m {
                let y = 1.0 - 2.0 * (i as f32 + 0.5) / m as f32;
                let (s, phi) = ((1.0 - y * y).sqrt(), golden * i as f32);
                out.push([rho * s * phi.cos(), rho * y, rho * s * phi.sin()]);
            }
        }
        out
    }

    /// Signed distances of the vertices from the sphere of `radius` about the origin.
    fn off(mesh: &Mesh, radius: f64) -> Vec<f64> {
        mesh.vertices
            .iter()
            .map(|p| p.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt() - radius)
            .collect()
    }

    #[test]
    fn a_sphere_of_particles_meshes_closed_and_manifold_at_its_volume_and_radius() {
        let r = 0.01f32;
        // A smooth sphere of particles, R = 0.2 m = 20 r: closed, consistently oriented, the
        // volume within 5 % (1.1 % here) and every vertex within 0.5 r of R (0.25 r here).
        let radius = 0.2;
        let mesh = reconstruct(&shells(10, r), r, &SurfaceParams::default()).expect("a mesh");
        assert!(
            mesh.triangles.len() > 1000,
            "{} triangles",
            mesh.triangles.len()
        );
        assert_eq!(
            mesh.defects(),
            (0, 0),
            "holes, non-manifold or flipped edges"
        );
        let sphere = 4.0 / 3.0 * std::f64::consts::PI * radius * radius * radius;
        let v = mesh.volume();
        assert!((v / sphere - 1.0).abs() < 0.05, "volume {v} vs {sphere}");
        let worst = off(&mesh, radius)
            .iter()
            .map(|x| x.abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 0.5 * r as f64,
            "a vertex {worst} m off the radius {radius} m"
        );

        // A ball cut from the lattice, as scenes sample one: closed and manifold, the volume of
        // its particles' cells within 5 % (0.9 %); its surface is the lattice's staircase, which
        // the mesh follows to within 0.75 r (0.71 r).
        let points = ball(0.2, r);
        let mesh = reconstruct(&points, r, &SurfaceParams::default()).expect("a mesh");
        assert_eq!(mesh.defects(), (0, 0));
        let cells = points.len() as f64 * (2.0 * r as f64).powi(3);
        assert!((mesh.volume() / cells - 1.0).abs() < 0.05);
        let radius = (3.0 * cells / (4.0 * std::f64::consts::PI)).cbrt();
        let worst = off(&mesh, radius)
            .iter()
            .map(|x| x.abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.75 * r as f64, "{worst}");
    }
}
