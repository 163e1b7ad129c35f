//! Boundary handling. Static walls are Akinci et al. 2012 particles; walls sampled on the fluid
//! lattice also take part in the pressure solve with rows of their own (`lattice_walls.rs`).
//!
//! What the methods see of the walls is one shape, whatever the boundary model: samples with a
//! position, a volume and a surface ([`BoundarySet`]), and for each dynamic particle the list of
//! samples within h (refreshed every step by [`BoundaryModel::update`]). Particle walls are one
//! model; volume maps (Bender et al. 2019) will be another that fills the same shape with one
//! virtual sample per particle and body each step, so that no method branches on the model.

pub mod akinci2012;
pub mod lattice_walls;
pub use akinci2012::{BoundarySet, WallSurface};
pub use lattice_walls::LatticeWalls;

use crate::neighbors::NeighborList;
use crate::periodic::Periodic;
use crate::{Real, Vec3};

/// A boundary model: what the dynamic particles at `x` see of the walls this step.
pub trait BoundaryModel {
    /// Refresh `neighbors` (each particle's samples within `support`) for positions `x`.
    fn update(
        &mut self,
        x: &[Vec3],
        support: Real,
        periodic: &Periodic,
        neighbors: &mut NeighborList,
    );

    /// The samples the lists point into.
    fn samples(&self) -> &BoundarySet;
}

impl BoundaryModel for BoundarySet {
    /// Static samples: one search against their grid, built once. Moving samples (rigid bodies)
    /// get a grid of their own, rebuilt here, and each particle's list is its static samples
    /// followed by its moving ones.
    fn update(&mut self, x: &[Vec3], support: Real, _: &Periodic, neighbors: &mut NeighborList) {
        self.grid.neighbors_into(x, support, false, neighbors);
        let start = self.moving_start();
        if !self.has_moving() {
            return;
        }
        self.moving_grid.rebuild(&self.x[start..], support);
        // Only the particles within h of the moving samples' bounding box can have any.
        let (mut lo, mut hi) = (Vec3::splat(Real::MAX), Vec3::splat(Real::MIN));
        for &p in &self.x[start..] {
            lo = lo.min(p);
            hi = hi.max(p);
        }
        let (lo, hi) = (lo - Vec3::splat(support), hi + Vec3::splat(support));
        let near: Vec<u32> = (0..x.len() as u32)
            .filter(|&i| {
                let p = x[i as usize];
                p.cmpge(lo).all() && p.cmple(hi).all()
            })
            .collect();
        if near.is_empty() {
            return;
        }
        let queries: Vec<Vec3> = near.iter().map(|&i| x[i as usize]).collect();
        let mut moving = std::mem::take(&mut self.moving_neighbors);
        self.moving_grid
            .neighbors_into(&queries, support, false, &mut moving);
        merge_lists(neighbors, &near, &moving, start as u32);
        self.moving_neighbors = moving;
    }

    fn samples(&self) -> &BoundarySet {
        self
    }
}

/// Append to row `rows[k]` of `into` row k of `extra`, its indices shifted by `shift`
/// (`rows` ascending; sequential: the order is fixed).
pub(crate) fn merge_lists(into: &mut NeighborList, rows: &[u32], extra: &NeighborList, shift: u32) {
    if extra.indices.is_empty() {
        return;
    }
    let n = into.len();
    let mut offsets = Vec::with_capacity(n + 1);
    let mut indices = Vec::with_capacity(into.indices.len() + extra.indices.len());
    offsets.push(0u32);
    let mut k = 0;
    for i in 0..n {
        indices.extend_from_slice(into.of(i));
        if rows.get(k) == Some(&(i as u32)) {
            indices.extend(extra.of(k).iter().map(|&j| j + shift));
            k += 1;
        }
        offsets.push(indices.len() as u32);
    }
    into.offsets = offsets;
    into.indices = indices;
}
