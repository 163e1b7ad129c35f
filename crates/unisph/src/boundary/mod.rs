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
    /// Akinci samples do not move: one search against their grid, built once.
    fn update(&mut self, x: &[Vec3], support: Real, _: &Periodic, neighbors: &mut NeighborList) {
        self.grid.neighbors_into(x, support, false, neighbors);
    }

    fn samples(&self) -> &BoundarySet {
        self
    }
}
