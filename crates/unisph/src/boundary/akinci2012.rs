//! Akinci et al. 2012, "Versatile rigid-fluid coupling for incompressible SPH": boundary samples
//! with per-sample volumes V_b = 1 / Σ_k W_bk, so that irregular or sparse sampling contributes the
//! right density to nearby fluid (METHODS.md §5.1).

use rayon::prelude::*;

use crate::kernel::Kernel;
use crate::neighbors::CellGrid;
use crate::periodic::Periodic;
use crate::{Real, Vec3};

/// One set of static boundary samples.
///
/// Two kinds of sample share it. *Surface* samples (walls sampled from meshes, one layer) carry
/// Akinci's V_b = 1/Σ_k W_bk. *Lattice* samples (the walls of box containers under the implicit
/// solvers) continue the fluid's lattice through the wall, at a spacing d from the fluid and
/// several layers deep, and carry the fluid's own particle volume d³: Akinci's 1/Σ_k W_bk of a
/// sample whose neighbourhood is the full lattice, fluid side included. Next to them a fluid
/// lattice at rest reads exactly its interior density, and the implicit solvers give each of
/// them a density constraint of its own (`pressure::ppe`), so that a wall pushes back like the
/// fluid it replaces.
#[derive(Default, Clone)]
pub struct BoundarySet {
    /// Sample positions (m).
    pub x: Vec<Vec3>,
    /// Sample volumes V_b (m³).
    pub volume: Vec<Real>,
    /// Grid over the samples, built once (the samples do not move).
    pub grid: CellGrid,
    /// Lattice samples: density constraints in the implicit solvers.
    pub lattice: Vec<bool>,
    /// ρ̃ of each sample from the boundary alone, V_b W(0) + Σ_k V_k W_bk.
    pub self_density: Vec<Real>,
    /// Where each sample's wall surface is and how it moves (empty: samples on the surface, at
    /// rest). Read by the viscous wall terms only.
    surfaces: Vec<WallSurface>,
    /// Samples from this index on belong to moving bodies (rigid bodies, `crate::rigid`): the
    /// grid above holds only the samples before it, and the moving ones get a grid of their own
    /// each step. Equal to `len()` when nothing moves.
    moving_start: usize,
    /// Velocity of each moving sample (m/s).
    moving_velocity: Vec<Vec3>,
    /// Grid over the moving samples, rebuilt every step.
    pub(crate) moving_grid: CellGrid,
    /// The fluid's moving samples within h, kept between steps for the search's sizes.
    pub(crate) moving_neighbors: crate::neighbors::NeighborList,
}

/// The wall surface a boundary sample stands for, for the no-slip condition of the viscous terms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WallSurface {
    /// Unit normal of the surface, out of the wall towards the fluid (zero if the sample lies on
    /// the surface).
    pub normal: Vec3,
    /// Distance δ_b of the sample behind the surface (m): (k + ½) d for the k-th lattice layer.
    pub depth: Real,
    /// Velocity of the surface (m/s). The samples stay where they are, so it should lie along the
    /// surface (a plate sliding in its own plane).
    pub velocity: Vec3,
}

crate::record_value!(WallSurface, "wall surface", normal: Vec3, depth: Real, velocity: Vec3);

impl WallSurface {
    /// A sample at `offset` from the nearest point of its wall's surface (the vector from the
    /// sample to that point), the surface moving at `velocity`.
    pub fn behind(offset: Vec3, velocity: Vec3) -> Self {
        let depth = offset.length();
        Self {
            normal: if depth > 0.0 {
                offset / depth
            } else {
                Vec3::ZERO
            },
            depth,
            velocity,
        }
    }
}

/// Largest Morris factor β = 1 + δ_b/d_i: the mirror image of a fluid particle as far from the
/// surface as the sample is behind it (β = 2) is the closest pair the correction trusts.
const MAX_NO_SLIP_FACTOR: Real = 2.0;

impl BoundarySet {
    /// Surface samples at `x`; volumes from the samples' own number density under kernel `k`.
    pub fn new<K: Kernel>(x: Vec<Vec3>, k: &K) -> Self {
        Self::with_lattice(x, Vec::new(), 0.0, k, Periodic::none())
    }

    /// Surface samples `surface` (Akinci volumes, counting every sample) and lattice samples
    /// `lattice` of volume `lattice_volume`.
    pub fn with_lattice<K: Kernel>(
        surface: Vec<Vec3>,
        lattice: Vec<Vec3>,
        lattice_volume: Real,
        k: &K,
        per: Periodic,
    ) -> Self {
        let n_surface = surface.len();
        let mut x = surface;
        x.extend(lattice);
        x.iter_mut().for_each(|x| *x = per.wrap(*x));
        let h = k.support();
        let grid = CellGrid::build_periodic(&x, h, per);
        let nbrs = grid.neighbors(&x, h, true);
        let is_lattice: Vec<bool> = (0..x.len()).map(|b| b >= n_surface).collect();
        let volume: Vec<Real> = (0..x.len())
            .into_par_iter()
            .map(|b| {
                if is_lattice[b] {
                    return lattice_volume;
                }
                let sum: Real = k.w_zero()
                    + nbrs
                        .of(b)
                        .iter()
                        .map(|&j| k.value(per.delta(x[b], x[j as usize])))
                        .sum::<Real>();
                1.0 / sum
            })
            .collect();
        let self_density = (0..x.len())
            .into_par_iter()
            .map(|b| {
                volume[b] * k.w_zero()
                    + nbrs
                        .of(b)
                        .iter()
                        .map(|&j| volume[j as usize] * k.value(per.delta(x[b], x[j as usize])))
                        .sum::<Real>()
            })
            .collect();
        Self {
            moving_start: x.len(),
            x,
            volume,
            grid,
            lattice: is_lattice,
            self_density,
            surfaces: Vec::new(),
            moving_velocity: Vec::new(),
            moving_grid: CellGrid::default(),
            moving_neighbors: Default::default(),
        }
    }

    /// Append the samples of moving bodies at `x`, of volumes `volume` (computed by their owner:
    /// a rigid body's Akinci volumes count its own samples only, so they do not change as it
    /// moves). Returns the index of the first. The static samples' volumes are not touched.
    pub fn add_moving(&mut self, x: &[Vec3], volume: &[Real]) -> usize {
        assert_eq!(x.len(), volume.len(), "one volume per moving sample");
        let first = self.x.len();
        self.x.extend_from_slice(x);
        self.volume.extend_from_slice(volume);
        self.lattice.resize(self.x.len(), false);
        // A moving sample's ρ̃ from the boundary alone is not kept: only lattice rows read it.
        self.self_density.resize(self.x.len(), 1.0);
        self.moving_velocity
            .resize(self.x.len() - self.moving_start, Vec3::ZERO);
        first
    }

    /// The samples' positions and the moving ones' velocities, and the wall surfaces (which
    /// Python may set), for checkpoints; volumes and grids follow from the scene.
    pub fn state(
        &mut self,
        s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        let n = self.x.len();
        s.sized("boundary/x", &mut self.x, n)?;
        let moving = self.moving_velocity.len();
        s.sized(
            "boundary/moving_velocity",
            &mut self.moving_velocity,
            moving,
        )?;
        let surfaces = self.surfaces.len();
        s.sized("boundary/surfaces", &mut self.surfaces, surfaces)
    }

    /// Index of the first moving sample (`len()` when nothing moves).
    pub fn moving_start(&self) -> usize {
        self.moving_start
    }

    /// Whether any sample moves.
    pub fn has_moving(&self) -> bool {
        self.moving_start < self.x.len()
    }

    /// Place moving sample `b` (a global index) at `x` with velocity `v`.
    #[inline]
    pub fn set_moving(&mut self, b: usize, x: Vec3, v: Vec3) {
        self.x[b] = x;
        self.moving_velocity[b - self.moving_start] = v;
    }

    /// Set each sample's wall surface (one per sample, surface samples first). Walls whose samples
    /// all lie on their surface, at rest, keep the fast path.
    pub fn set_surfaces(&mut self, surfaces: Vec<WallSurface>) {
        assert_eq!(
            surfaces.len(),
            self.moving_start,
            "one wall surface per static sample"
        );
        self.surfaces = if surfaces.iter().all(|s| *s == WallSurface::default()) {
            Vec::new()
        } else {
            surfaces
        };
    }

    /// Surface velocity of sample `b` (m/s).
    #[inline(always)]
    pub fn velocity(&self, b: usize) -> Vec3 {
        if b >= self.moving_start {
            return self.moving_velocity[b - self.moving_start];
        }
        self.surfaces.get(b).map_or(Vec3::ZERO, |s| s.velocity)
    }

    /// Morris et al. 1997's no-slip factor β of the pair of fluid particle i and sample `b`, at
    /// x_ib = x_i − x_b: the viscous terms take the pair's relative velocity as β (v_i − v_b),
    /// i.e. the sample moves as the mirror image of i through the surface, so that the velocity is
    /// v_b at the surface rather than at the first sample layer, d/2 behind it.
    /// β = 1 + δ_b/d_i with d_i = x_ib·n_b − δ_b the particle's distance from the surface, at most
    /// `MAX_NO_SLIP_FACTOR`; 1 for samples on the surface.
    #[inline(always)]
    pub fn no_slip_factor(&self, b: usize, xib: Vec3) -> Real {
        match self.surfaces.get(b) {
            Some(s) if s.depth > 0.0 => {
                let di = xib.dot(s.normal) - s.depth;
                if di * (MAX_NO_SLIP_FACTOR - 1.0) <= s.depth {
                    MAX_NO_SLIP_FACTOR
                } else {
                    1.0 + s.depth / di
                }
            }
            _ => 1.0,
        }
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Whether any sample carries a density constraint.
    pub fn has_lattice(&self) -> bool {
        self.lattice.iter().any(|&l| l)
    }
}

/// Akinci's volume of a sample inside an infinite lattice of spacing `d`, 1/Σ_k W_bk over the
/// lattice (d³/1.0000 for the cubic spline at h = 2d, d³/1.034 for Wendland C2 at h = 2d): with
/// it a wall sample surrounded by wall reads ρ̃ = 1 under any kernel and support, and no wall row
/// is compressed by the wall alone.
pub fn lattice_volume<K: Kernel>(k: &K, d: Real) -> Real {
    let reach = (k.support() / d).ceil() as i32;
    let mut sum = 0.0;
    for i in -reach..=reach {
        for j in -reach..=reach {
            for l in -reach..=reach {
                sum += k.value(Vec3::new(i as Real, j as Real, l as Real) * d);
            }
        }
    }
    1.0 / sum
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
    fn the_no_slip_factor_mirrors_a_particle_through_the_surface() {
        // One sample d/2 below a floor at y = 0 (normal +y), fluid particles above.
        let d = 0.02;
        let k = CubicSpline::new(2.0 * d);
        let mut b = BoundarySet::new(vec![Vec3::new(0.0, -0.5 * d, 0.0)], &k);
        assert_eq!(
            b.no_slip_factor(0, Vec3::new(0.0, d, 0.0)),
            1.0,
            "no surface set"
        );
        b.set_surfaces(vec![WallSurface::behind(
            Vec3::new(0.0, 0.5 * d, 0.0),
            Vec3::X,
        )]);
        assert_eq!(b.velocity(0), Vec3::X);
        // A particle d/2 above the surface: its mirror image is the sample, β = 1 + 1 = 2.
        let beta = b.no_slip_factor(0, Vec3::new(0.3 * d, d, 0.0));
        assert!((beta - 2.0).abs() < 1e-5, "{beta}");
        // 1.5 d above: β = 1 + 0.5/1.5.
        let beta = b.no_slip_factor(0, Vec3::new(0.0, 2.0 * d, 0.0));
        assert!((beta - 4.0 / 3.0).abs() < 1e-5, "{beta}");
        // Closer than d/2 (or inside the wall): capped.
        assert_eq!(
            b.no_slip_factor(0, Vec3::new(0.0, 0.6 * d, 0.0)),
            MAX_NO_SLIP_FACTOR
        );
        assert_eq!(
            b.no_slip_factor(0, Vec3::new(0.0, -d, 0.0)),
            MAX_NO_SLIP_FACTOR
        );
    }
}
