//! Per-particle fields that frames can carry, declared by whoever computes them.
//!
//! The particles declare theirs (velocity, density, pressure, material, id); a method declares
//! what it computes and can show (a surface normal, a rotation angle) and hands out the values.
//! Exports and the Python API ask the world for a field by name, so a new method's fields reach
//! VTU and PLY files with no edit outside its own file.

use crate::{Real, Vec3};

/// The shape of a field's values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldKind {
    Vector,
    Scalar,
    Integer,
}

/// A field as exports name it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FieldSpec {
    /// Its name in `output.attributes` and in the files.
    pub name: &'static str,
    /// SI unit ("m/s", "kg/m³", "1").
    pub unit: &'static str,
    pub doc: &'static str,
    pub kind: FieldKind,
    /// Prefix of a vector's PLY components (`{prefix}x`, `{prefix}y`, `{prefix}z`).
    pub ply_prefix: &'static str,
}

/// One field's values, one per particle in the order of the particle arrays.
#[derive(Clone, Debug, PartialEq)]
pub enum FieldValues {
    Vector(Vec<Vec3>),
    Scalar(Vec<Real>),
    Integer(Vec<i32>),
}

impl FieldValues {
    /// The values reordered by `order` (`out[k] = self[order[k]]`), e.g. into creation order.
    pub fn gathered(&self, order: &[u32]) -> FieldValues {
        fn pick<T: Copy>(v: &[T], order: &[u32]) -> Vec<T> {
            order.iter().map(|&i| v[i as usize]).collect()
        }
        match self {
            FieldValues::Vector(v) => FieldValues::Vector(pick(v, order)),
            FieldValues::Scalar(v) => FieldValues::Scalar(pick(v, order)),
            FieldValues::Integer(v) => FieldValues::Integer(pick(v, order)),
        }
    }

    pub fn len(&self) -> usize {
        match self {
            FieldValues::Vector(v) => v.len(),
            FieldValues::Scalar(v) => v.len(),
            FieldValues::Integer(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The fields every particle has, in the order exports list them by default.
pub const PARTICLE_FIELDS: &[FieldSpec] = &[
    FieldSpec {
        name: "velocity",
        unit: "m/s",
        doc: "Velocity, 3 components.",
        kind: FieldKind::Vector,
        ply_prefix: "v",
    },
    FieldSpec {
        name: "density",
        unit: "kg/m³",
        doc: "Density.",
        kind: FieldKind::Scalar,
        ply_prefix: "",
    },
    FieldSpec {
        name: "pressure",
        unit: "Pa",
        doc: "Pressure that acted over the last step (under DFSPH the density and divergence solves' together).",
        kind: FieldKind::Scalar,
        ply_prefix: "",
    },
    FieldSpec {
        name: "material",
        unit: "1",
        doc: "Material index (the materials' order in the scene, sorted by name).",
        kind: FieldKind::Integer,
        ply_prefix: "",
    },
    FieldSpec {
        name: "id",
        unit: "1",
        doc: "Particle id: its index at creation, stable across frames.",
        kind: FieldKind::Integer,
        ply_prefix: "",
    },
];
