//! Boundary handling. Static walls are Akinci et al. 2012 particles.

pub mod akinci2012;
pub use akinci2012::{BoundarySet, WallSurface};
