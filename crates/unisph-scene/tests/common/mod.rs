//! Helpers shared by the physics tests.

#![allow(dead_code)]

use std::path::Path;

use unisph::elasticity::extract_rotation;
use unisph::particles::Particles;
use unisph::{Mat3, Quat, Real, Vec3, World};
use unisph_scene::{build, schema, Built};

/// Parse and build a scene given as JSON text, panicking with the scene error.
pub fn scene(text: &str) -> Built {
    let s = schema::parse(text).unwrap_or_else(|e| panic!("{e}"));
    build(&s, Path::new("."), "test").unwrap_or_else(|e| panic!("{e}"))
}

/// Like `scene`, with mesh paths relative to the repository's `scenes/` folder.
pub fn scene_with_meshes(text: &str) -> Built {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes");
    let s = schema::parse(text).unwrap_or_else(|e| panic!("{e}"));
    build(&s, &dir, "test").unwrap_or_else(|e| panic!("{e}"))
}

/// One snapshot of the resting-column measure: particles ranked by height (top first) form
/// layers of `per_layer`; for those away from the side walls of the square column of cross-section
/// `area` with a corner at the origin (more than 0.04 m, two layers of d = 2 cm, in from each
/// wall: METHODS.md §6) add `pressure[i]` over the integral-form hydrostatic pressure g m_i (r_i + ½)/A,
/// r_i the number of particles above, to `ratio[layer]`, and count them in `count[layer]`.
pub fn add_layer_ratios(
    p: &Particles,
    pressure: &[Real],
    g: Real,
    area: Real,
    per_layer: usize,
    ratio: &mut [Real],
    count: &mut [usize],
) {
    let half = 0.5 * area.sqrt();
    let mut by_height: Vec<usize> = (0..p.len()).collect();
    by_height.sort_by(|&a, &b| p.x[b].y.total_cmp(&p.x[a].y));
    for (rank, &i) in by_height.iter().enumerate() {
        let x = p.x[i];
        if (x.x - half).abs() < half - 0.04 && (x.z - half).abs() < half - 0.04 {
            let expected = g * p.mass[i] * (rank as Real + 0.5) / area;
            ratio[rank / per_layer] += pressure[i] / expected;
            count[rank / per_layer] += 1;
        }
    }
}

/// Mean y-displacement of the particles within one spacing of the free end, and their mean x.
pub fn tip(w: &World, length: Real) -> (Real, Real) {
    let d = w.spacing();
    let p = &w.particles;
    let s = &w.solids;
    let inv = p.index_of_id();
    let (mut dy, mut x, mut n) = (0.0, 0.0, 0.0);
    for (k, &id) in s.id.iter().enumerate() {
        if s.rest_x[k].x > length - d {
            let i = inv[id as usize] as usize;
            dy += p.x[i].y - s.rest_x[k].y;
            x += s.rest_x[k].x;
            n += 1.0;
        }
    }
    (dy / n, x / n)
}

/// Best-fit rotation of the `shape` of the solids (a position per solid: their rest positions, or
/// a snapshot) onto their current positions (warm-started with `q`), the largest distance of a
/// solid from that rigid motion, and the angular momentum about the centre of mass.
pub fn rigid_fit(w: &World, shape: &[Vec3], q: Quat) -> (Quat, Real, Vec3) {
    let p = &w.particles;
    let s = &w.solids;
    let inv = p.index_of_id();
    let idx: Vec<usize> = s.id.iter().map(|&id| inv[id as usize] as usize).collect();
    let n = idx.len() as Real;
    let c = idx.iter().map(|&i| p.x[i]).sum::<Vec3>() / n;
    let c0 = shape.iter().copied().sum::<Vec3>() / n;
    let mut a = Mat3::ZERO;
    for (k, &i) in idx.iter().enumerate() {
        let (u, v) = (p.x[i] - c, shape[k] - c0);
        a += Mat3::from_cols(u * v.x, u * v.y, u * v.z);
    }
    let q = extract_rotation(&a, q, 100);
    let r = Mat3::from_quat(q);
    let mut worst: Real = 0.0;
    let mut l = Vec3::ZERO;
    for (k, &i) in idx.iter().enumerate() {
        worst = worst.max((p.x[i] - (c + r * (shape[k] - c0))).length());
        l += (p.x[i] - c).cross(p.v[i]) * p.mass[i];
    }
    (q, worst, l)
}

/// Volume (m³) of the region filled by particles of spacing `d`, however their lattice is
/// deformed. The region is where Σ_j d³ W(y − x_j) ≥ ½ (cubic spline, h = 2d), counted on a
/// grid of d/4. That threshold alone misreads a deformed lattice: it reads a ball grown by
/// 9.3 % as 6 %, since the sum thins at the surface with the spacing. So the count is divided by
/// its own bias, what it reads per particle on the same region filled with a cubic lattice of the
/// particles' mean spacing (V/N)^⅓, V iterated three times and the bias averaged over four
/// offsets of that lattice.
///
/// On the d = 2 cm ball of the plasticity tests (checked there): identity +0.4 %, grown by
/// 9.27 % → +9.2 %, squashed to half its height at constant volume −0.9 %, sheared by 0.5
/// +0.6 %. The convex hull grown by d/2, the measure used before, read that squashed ball +6.3 %:
/// the d/2 assumes layers d apart.
pub fn occupied_volume(x: &[Vec3], d: Real) -> f64 {
    let (mut lo, mut hi) = (Vec3::splat(Real::MAX), Vec3::splat(Real::MIN));
    for p in x {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let (lo, hi) = (lo - Vec3::splat(2.5 * d), hi + Vec3::splat(2.5 * d));
    let raw = threshold_volume(x, d);
    let mut volume = raw;
    let offsets = [
        Vec3::ZERO,
        Vec3::new(0.5, 0.25, 0.75),
        Vec3::new(0.25, 0.75, 0.5),
        Vec3::new(0.75, 0.5, 0.25),
    ];
    for _ in 0..3 {
        let spacing = (volume / x.len() as f64).cbrt() as Real;
        let mut sum = 0.0;
        for offset in offsets {
            let base = lo + offset * spacing;
            let (field, n) = splat(x, d, base - Vec3::splat(0.5 * spacing), hi, spacing);
            let lattice: Vec<Vec3> = cells(n)
                .filter(|&(c, _)| field[c] >= 0.5)
                .map(|(_, ijk)| base + ijk * spacing)
                .collect();
            let bias =
                threshold_volume(&lattice, d) / (lattice.len() as f64 * (spacing as f64).powi(3));
            sum += raw / bias;
        }
        volume = sum / offsets.len() as f64;
    }
    volume
}

/// The grid cells of `n`, as (flat index, cell coordinates).
fn cells(n: [usize; 3]) -> impl Iterator<Item = (usize, Vec3)> {
    (0..n[0] * n[1] * n[2]).map(move |c| {
        let (i, j, l) = (c / (n[1] * n[2]), c / n[2] % n[1], c % n[2]);
        (c, Vec3::new(i as Real, j as Real, l as Real))
    })
}

/// Volume of {Σ_j d³ W(y − x_j) ≥ ½} on a grid of d/4 (`occupied_volume`'s uncorrected count).
fn threshold_volume(x: &[Vec3], d: Real) -> f64 {
    let (mut lo, mut hi) = (Vec3::splat(Real::MAX), Vec3::splat(Real::MIN));
    for p in x {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let s = 0.25 * d;
    let (field, _) = splat(
        x,
        d,
        lo - Vec3::splat(2.5 * d),
        hi + Vec3::splat(2.5 * d),
        s,
    );
    field.iter().filter(|&&f| f >= 0.5).count() as f64 * (s as f64).powi(3)
}

/// Σ_j d³ W(y − x_j) (cubic spline, h = 2d) at the cell centres lo + (i + ½) s of a grid that
/// covers [lo, hi], and the grid's size.
fn splat(x: &[Vec3], d: Real, lo: Vec3, hi: Vec3, s: Real) -> (Vec<Real>, [usize; 3]) {
    use unisph::kernel::Kernel;
    let k = unisph::kernel::CubicSpline::new(2.0 * d);
    let m = ((hi - lo) / s).ceil();
    let n = [m.x as usize, m.y as usize, m.z as usize];
    let mut field = vec![0.0; n[0] * n[1] * n[2]];
    let r = (2.0 * d / s).ceil() as i64 + 1;
    for p in x {
        let g = ((*p - lo) / s).floor();
        let range = |a: usize, g: Real| (g as i64 - r).max(0)..=(g as i64 + r).min(n[a] as i64 - 1);
        for i in range(0, g.x) {
            for j in range(1, g.y) {
                for l in range(2, g.z) {
                    let y = lo + (Vec3::new(i as Real, j as Real, l as Real) + 0.5) * s;
                    field[(i as usize * n[1] + j as usize) * n[2] + l as usize] +=
                        d * d * d * k.value(y - *p);
                }
            }
        }
    }
    (field, n)
}
