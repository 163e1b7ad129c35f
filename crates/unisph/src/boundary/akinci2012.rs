//! Akinci et al. 2012, "Versatile rigid-fluid coupling for incompressible SPH": boundary samples
//! with per-sample volumes V_b = 1 / Σ_k W_bk, so that irregular or sparse sampling contributes the
//! right density to nearby fluid (METHODS.md §5.1).

use rayon::prelude::*;

use crate::kernel::Kernel;
use crate::neighbors::CellGrid;
use crate::{Real, Vec3};

/// One set of static boundary samples.
#[derive(Default, Clone)]
pub struct BoundarySet {
    /// Sample positions (m).
    pub x: Vec<Vec3>,
    /// Sample volumes V_b (m³).
    pub volume: Vec<Real>,
    /// Grid over the samples, built once (the samples do not move).
    pub grid: CellGrid,
}

impl BoundarySet {
    /// Samples at `x`; volumes from the samples' own number density under kernel `k`.
    pub fn new<K: Kernel>(x: Vec<Vec3>, k: &K) -> Self {
        let h = k.support();
        let grid = CellGrid::build(&x, h);
        let nbrs = grid.neighbors(&x, h, true);
        let volume = (0..x.len())
            .into_par_iter()
            .map(|b| {
                let sum: Real = k.w_zero()
                    + nbrs
                        .of(b)
                        .iter()
                        .map(|&j| k.value(x[b] - x[j as usize]))
                        .sum::<Real>();
                1.0 / sum
            })
            .collect();
        Self { x, volume, grid }
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

/// The distance between a flat wall's first sample layer and the first layer of a fluid lattice
/// (both of spacing `d`, the wall `layers` thick) at which that fluid layer reads the density of
/// the fluid's interior.
///
/// Akinci's V_b = 1/Σ_k W_bk counts only the wall's own samples, so a wall sample's volume is
/// larger than d³ (its fluid side is empty), and a fluid lattice one spacing from the wall reads
/// too dense: 2.6 % with the cubic spline at h = 2d, 4.7 % in a corner. An implicit solver fixes
/// that in its first step by shooting the wall layer off at ~1 m/s, and a column at rest then
/// bounces for seconds. Containers are therefore sampled with this gap (1.045 d for the cubic
/// spline at h = 2d), where the lattice starts at rest.
pub fn rest_gap<K: Kernel>(k: &K, d: Real, layers: u32) -> Real {
    let h = k.support();
    let reach = (h / d).ceil() as i32 + 1;
    let plane = |y: Real, f: &mut dyn FnMut(Vec3)| {
        for i in -reach..=reach {
            for j in -reach..=reach {
                f(Vec3::new(i as Real * d, y, j as Real * d));
            }
        }
    };
    // Interior number density of the lattice, and of a fluid particle at the origin whose lattice
    // fills y ≥ 0, with the wall's layers at y = −gap − l d.
    let mut bulk = 0.0;
    for l in -reach..=reach {
        plane(l as Real * d, &mut |x| bulk += d * d * d * k.value(x));
    }
    let density = |gap: Real| {
        let mut s = 0.0;
        for l in 0..=reach {
            plane(l as Real * d, &mut |x| s += d * d * d * k.value(x));
        }
        let wall_y = |l: u32| -gap - l as Real * d;
        for l in 0..layers {
            // V_b of a sample of layer l, from the wall's own samples (all layers).
            let centre = Vec3::new(0.0, wall_y(l), 0.0);
            let mut sum = 0.0;
            for m in 0..layers {
                plane(wall_y(m), &mut |x| sum += k.value(centre - x));
            }
            let vb = 1.0 / sum;
            plane(wall_y(l), &mut |x| s += vb * k.value(x));
        }
        s
    };
    // The density falls with the gap; bisect on [d/2, h] (beyond h the wall is out of reach).
    let (mut lo, mut hi) = (0.5 * d, h);
    if density(hi) >= bulk || density(lo) <= bulk {
        return d;
    }
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if density(mid) > bulk {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::CubicSpline;

    // A plane sampled at spacing d: each interior sample's volume is 1/Σ W over the plane, which
    // exceeds d³ because a single layer stands in for the half-space behind it.
    #[test]
    fn plane_volumes_match_the_number_density() {
        let d = 0.02;
        let k = CubicSpline::new(2.0 * d);
        let mut x = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                x.push(Vec3::new(i as Real * d, 0.0, j as Real * d));
            }
        }
        let b = BoundarySet::new(x, &k);
        let centre = 10 * 20 + 10;
        let mut sum = 0.0;
        for i in -3i32..=3 {
            for j in -3i32..=3 {
                sum += k.w(((i * i + j * j) as Real).sqrt() * d);
            }
        }
        assert!((b.volume[centre] - 1.0 / sum).abs() < 1e-4 * b.volume[centre]);
        assert!(b.volume[centre] > d * d * d);
        // Edge samples have fewer neighbours, hence larger volumes.
        assert!(b.volume[0] > b.volume[centre]);
    }

    #[test]
    fn rest_gap_of_the_cubic_spline_wall() {
        // Checked independently (numpy, same lattice sums): with the cubic spline at h = 2d a
        // fluid lattice at gap d reads 1.026 and at 1.05 d reads 0.998 next to a 2-layer wall.
        let d = 0.02;
        let gap = rest_gap(&CubicSpline::new(2.0 * d), d, 2) / d;
        assert!(gap > 1.03 && gap < 1.05, "gap {gap} d");
    }
}
