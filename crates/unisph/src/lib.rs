//! unisph: one particle world for SPH in graphics research.
//!
//! The solver library knows nothing of files, terminals or Python: scenes are built by
//! `unisph-scene`, frames written by `unisph-io`, and the `unisph` binary drives both.
//!
//! Units are SI throughout. `Real` is `f32` unless the `f64` feature is on; nothing else names a
//! float type.

pub mod boundary;
pub mod checkpoint;
pub mod contact;
pub mod elasticity;
pub mod error;
pub mod ferro;
pub mod field;
pub mod granular;
pub mod gravity;
pub mod kernel;
pub mod linsolve;
pub mod methods;
pub mod neighbors;
pub mod overlap;
pub mod parallel;
pub mod params;
pub mod particles;
pub mod periodic;
pub mod pressure;
pub mod profile;
pub mod report;
pub mod rigid;
pub mod stage;
pub mod step;
pub mod timestep;
pub mod viscosity;
pub mod world;

#[cfg(not(feature = "f64"))]
mod real {
    /// The solver's floating-point type.
    pub type Real = f32;
    pub type Vec3 = glam::Vec3;
    pub type Mat3 = glam::Mat3;
    pub type Quat = glam::Quat;
    /// 16-byte-aligned vector and matrix for SIMD inner loops (the same types in f64).
    pub type Vec3A = glam::Vec3A;
    pub type Mat3A = glam::Mat3A;
}
#[cfg(feature = "f64")]
mod real {
    /// The solver's floating-point type.
    pub type Real = f64;
    pub type Vec3 = glam::DVec3;
    pub type Mat3 = glam::DMat3;
    pub type Quat = glam::DQuat;
    pub type Vec3A = glam::DVec3;
    pub type Mat3A = glam::DMat3;
}
pub use real::{Mat3, Mat3A, Quat, Real, Vec3, Vec3A};

pub use error::SimError;
pub use world::World;

/// π in the solver's precision.
pub const PI: Real = std::f64::consts::PI as Real;
