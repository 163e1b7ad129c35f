//! Particle sampling: lattice fills of boxes, box containers and triangle meshes.

use std::collections::HashMap;

use crate::obj::TriMesh;

pub type P3 = [f64; 3];

/// Lattice points of spacing `d` filling [min, max], centred in the box: n_a = ⌊(max−min)/d⌋ per
/// axis (a tolerance of 1e-6 d keeps exact multiples).
pub fn fill_box(min: P3, max: P3, d: f64) -> Vec<P3> {
    let n: Vec<usize> = (0..3)
        .map(|a| ((max[a] - min[a]) / d + 1e-6).floor().max(0.0) as usize)
        .collect();
    let off: Vec<f64> = (0..3)
        .map(|a| min[a] + 0.5 * (max[a] - min[a] - n[a] as f64 * d) + 0.5 * d)
        .collect();
    let mut out = Vec::with_capacity(n[0] * n[1] * n[2]);
    for i in 0..n[0] {
        for j in 0..n[1] {
            for k in 0..n[2] {
                out.push([
                    off[0] + i as f64 * d,
                    off[1] + j as f64 * d,
                    off[2] + k as f64 * d,
                ]);
            }
        }
    }
    out
}

/// Walls of a box container with inner faces `min`, `max`: `layers` lattice layers of spacing
/// `d` behind every face, the first `gap − d/2` behind it, so a fluid lattice filling the box sits
/// `gap` from the first layer (`build.rs` uses gap = d: the walls continue the lattice). With `open_top`,
/// nothing is placed above the inner face of axis `up` (the walls stop there).
pub fn box_container(
    min: P3,
    max: P3,
    d: f64,
    gap: f64,
    layers: u32,
    open_top: Option<usize>,
) -> Vec<P3> {
    let t = layers as f64 * d;
    let mut n = [0usize; 3];
    let mut start = [0f64; 3];
    for a in 0..3 {
        // Inner extent rounded to whole spacings so that opposite walls sit on the same lattice.
        let inner = ((max[a] - min[a]) / d).round().max(1.0);
        let pad = 0.5 * (inner * d - (max[a] - min[a]));
        start[a] = min[a] - pad - t + 0.5 * d;
        n[a] = inner as usize + 2 * layers as usize;
    }
    let inside = |p: &P3, a: usize| p[a] > min[a] && p[a] < max[a];
    let mut out = Vec::new();
    for i in 0..n[0] {
        for j in 0..n[1] {
            for k in 0..n[2] {
                let mut p = [
                    start[0] + i as f64 * d,
                    start[1] + j as f64 * d,
                    start[2] + k as f64 * d,
                ];
                if (0..3).all(|a| inside(&p, a)) {
                    continue;
                }
                // Push each wall outward so its first layer is `gap` from the fluid lattice.
                for a in 0..3 {
                    if p[a] < min[a] {
                        p[a] -= gap - d;
                    } else if p[a] > max[a] {
                        p[a] += gap - d;
                    }
                }
                if let Some(up) = open_top {
                    let sign_up = max[up];
                    if p[up] > sign_up {
                        continue;
                    }
                }
                out.push(p);
            }
        }
    }
    out
}

/// Samples on every triangle of `mesh` at spacing ≈ `d` (a barycentric lattice whose spacing along
/// the two edges opposite the longest one is at most d), then thinned so that no two samples are closer than d/2 (shared edges).
pub fn mesh_surface(mesh: &TriMesh, d: f64) -> Vec<P3> {
    let mut raw = Vec::new();
    for t in &mesh.triangles {
        let [p, q, r] = t.map(|i| mesh.vertices[i as usize]);
        let len = |u: P3, v: P3| {
            ((u[0] - v[0]).powi(2) + (u[1] - v[1]).powi(2) + (u[2] - v[2]).powi(2)).sqrt()
        };
        // Lattice along the two edges that meet opposite the longest one, spacing ≤ d on both.
        let (a, b, c) = if len(q, r) >= len(p, q).max(len(r, p)) {
            (p, q, r)
        } else if len(r, p) >= len(p, q) {
            (q, r, p)
        } else {
            (r, p, q)
        };
        let n = (len(a, b).max(len(a, c)) / d).ceil().max(1.0) as usize;
        for i in 0..=n {
            for j in 0..=(n - i) {
                let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                let w = 1.0 - u - v;
                raw.push([0, 1, 2].map(|k| w * a[k] + u * b[k] + v * c[k]));
            }
        }
    }
    thin(&raw, 0.5 * d)
}

/// As [`mesh_surface`], with each sample's unit normal (its triangle's, by the winding: outward
/// for a mesh oriented counter-clockwise seen from outside).
pub fn mesh_surface_with_normals(mesh: &TriMesh, d: f64) -> Vec<(P3, P3)> {
    let mut raw = Vec::new();
    let mut normals = Vec::new();
    for t in &mesh.triangles {
        let [p, q, r] = t.map(|i| mesh.vertices[i as usize]);
        let (u, v) = (
            [0, 1, 2].map(|k| q[k] - p[k]),
            [0, 1, 2].map(|k| r[k] - p[k]),
        );
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len == 0.0 {
            continue;
        }
        let n = n.map(|c| c / len);
        let one = TriMesh {
            vertices: vec![p, q, r],
            triangles: vec![[0, 1, 2]],
        };
        for x in mesh_surface(&one, d) {
            raw.push(x);
            normals.push(n);
        }
    }
    let kept = thin_indices(&raw, 0.5 * d);
    kept.into_iter().map(|i| (raw[i], normals[i])).collect()
}

/// Why `mesh` does not bound a volume, if it does not: every edge must be shared by exactly two
/// triangles.
pub fn check_closed(mesh: &TriMesh) -> Result<(), String> {
    let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *edges.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let mut open: Vec<_> = edges.iter().filter(|(_, &n)| n != 2).collect();
    if open.is_empty() {
        return Ok(());
    }
    open.sort();
    let ((a, b), n) = open[0];
    Err(format!(
        "the mesh is not closed: {} of its {} edges are not shared by exactly two triangles (the edge between vertices {} and {} borders {n}); a body needs a closed surface",
        open.len(),
        edges.len(),
        a + 1,
        b + 1
    ))
}

/// Generalised winding number of the closed `mesh` about `p` (Jacobson et al. 2013): the
/// solid angle its triangles subtend over 4π, by the formula of Van Oosterom & Strackee 1983.
/// ±1 inside (by orientation), 0 outside.
pub(crate) fn winding_number(mesh: &TriMesh, p: P3) -> f64 {
    let sub = |u: P3| [u[0] - p[0], u[1] - p[1], u[2] - p[2]];
    let dot = |u: P3, v: P3| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let norm = |u: P3| dot(u, u).sqrt();
    let mut total = 0.0;
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| sub(mesh.vertices[i as usize]));
        let (la, lb, lc) = (norm(a), norm(b), norm(c));
        let cross = [
            b[1] * c[2] - b[2] * c[1],
            b[2] * c[0] - b[0] * c[2],
            b[0] * c[1] - b[1] * c[0],
        ];
        let det = dot(a, cross);
        let den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb;
        total += 2.0 * det.atan2(den);
    }
    total / (4.0 * std::f64::consts::PI)
}

/// Lattice points of spacing `d` inside the closed `mesh` (the lattice of `fill_box` over its
/// bounding box), or why the mesh bounds no volume.
pub fn fill_mesh(mesh: &TriMesh, d: f64) -> Result<Vec<P3>, String> {
    check_closed(mesh)?;
    let (lo, hi) = mesh.bounds();
    Ok(fill_box(lo, hi, d)
        .into_iter()
        .filter(|&p| winding_number(mesh, p).abs() > 0.5)
        .collect())
}

/// Keep points in order, dropping any closer than `min_dist` to one already kept.
pub fn thin(points: &[P3], min_dist: f64) -> Vec<P3> {
    thin_indices(points, min_dist)
        .into_iter()
        .map(|i| points[i])
        .collect()
}

/// The indices [`thin`] keeps.
fn thin_indices(points: &[P3], min_dist: f64) -> Vec<usize> {
    let cell = |p: &P3| p.map(|x| (x / min_dist).floor() as i64);
    let mut grid: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    let mut kept: Vec<P3> = Vec::new();
    let mut index = Vec::new();
    let r2 = min_dist * min_dist;
    'points: for (i, p) in points.iter().enumerate() {
        let c = cell(p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(list) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) {
                        for &k in list {
                            let q = kept[k];
                            let d2 = (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>();
                            if d2 < r2 {
                                continue 'points;
                            }
                        }
                    }
                }
            }
        }
        grid.entry(c).or_default().push(kept.len());
        kept.push(*p);
        index.push(i);
    }
    index
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The unit cube [0, 1]³ as 12 triangles, outward-facing.
    fn cube() -> TriMesh {
        let v = (0..8)
            .map(|i| [(i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64])
            .collect();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let triangles = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        TriMesh {
            vertices: v,
            triangles,
        }
    }

    #[test]
    fn a_closed_cube_fills_like_a_box_and_an_open_one_is_refused() {
        let d = 0.1;
        let inside = fill_mesh(&cube(), d).expect("closed");
        assert_eq!(inside.len(), fill_box([0.0; 3], [1.0; 3], d).len());
        let mut open = cube();
        open.triangles.pop();
        let e = fill_mesh(&open, d).unwrap_err();
        assert!(
            e.contains("not closed") && e.contains("3 of its 18 edges"),
            "{e}"
        );
    }

    #[test]
    fn fill_box_counts_and_centres() {
        let p = fill_box([0.0; 3], [1.0, 0.5, 0.25], 0.05);
        assert_eq!(p.len(), 20 * 10 * 5);
        assert!((p[0][0] - 0.025).abs() < 1e-12);
        assert!(fill_box([0.0; 3], [0.01, 1.0, 1.0], 0.05).is_empty());
    }

    #[test]
    fn container_walls_are_layers_deep_and_a_spacing_from_the_fluid() {
        let d = 0.1;
        let walls = box_container([0.0; 3], [1.0; 3], d, d, 2, None);
        // Outer cube of 14³ lattice points minus the inner 10³.
        assert_eq!(walls.len(), 14 * 14 * 14 - 10 * 10 * 10);
        let fluid = fill_box([0.0; 3], [1.0; 3], d);
        let closest = fluid
            .iter()
            .flat_map(|f| {
                walls
                    .iter()
                    .map(move |w| (0..3).map(|a| (f[a] - w[a]).powi(2)).sum::<f64>().sqrt())
            })
            .fold(f64::MAX, f64::min);
        assert!((closest - d).abs() < 1e-9);
        let open = box_container([0.0; 3], [1.0; 3], d, d, 2, Some(1));
        assert!(open.iter().all(|p| p[1] < 1.0));
        assert_eq!(open.len(), 14 * 12 * 14 - 10 * 10 * 10);
    }

    #[test]
    fn mesh_samples_cover_a_square_at_spacing() {
        let mesh = TriMesh {
            vertices: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 0.0, 1.0],
                [0.0, 0.0, 1.0],
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        let d = 0.1;
        let s = mesh_surface(&mesh, d);
        // About one sample per d² (the lattice holds 11×11 = 121 points on the square).
        assert!((100..=170).contains(&s.len()), "{}", s.len());
        for p in &s {
            assert!(p[1].abs() < 1e-12);
        }
        for (i, p) in s.iter().enumerate() {
            for q in &s[i + 1..] {
                assert!(
                    (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>().sqrt() >= 0.5 * d - 1e-12
                );
            }
        }
    }
}
