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
        let moving = self.moving_grid.neighbors(x, support, false);
        merge_lists(neighbors, &moving, start as u32);
    }

    fn samples(&self) -> &BoundarySet {
        self
    }
}

/// Append to each row of `into` the row of `extra`, its indices shifted by `shift` (sequential:
/// the order is fixed).
pub(crate) fn merge_lists(into: &mut NeighborList, extra: &NeighborList, shift: u32) {
    if extra.indices.is_empty() {
        return;
    }
    let n = into.len();
    let mut offsets = Vec::with_capacity(n + 1);
    let mut indices = Vec::with_capacity(into.indices.len() + extra.indices.len());
    offsets.push(0u32);
    for i in 0..n {
        indices.extend_from_slice(into.of(i));
        indices.extend(extra.of(i).iter().map(|&j| j + shift));
        offsets.push(indices.len() as u32);
    }
    into.offsets = offsets;
    into.indices = indices;
}
