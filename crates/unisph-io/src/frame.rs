use unisph::field::{FieldKind, FieldValues};
use unisph::{Real, Vec3, World};

/// One column of a frame: a field's name, the prefix of its PLY components and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    pub name: &'static str,
    pub ply_prefix: &'static str,
    pub values: FieldValues,
}

/// One frame: positions and the chosen fields, particles in creation order (so point `k` is the
/// same particle in every frame).
#[derive(Debug, Clone)]
pub struct Frame {
    pub time: f64,
    pub positions: Vec<Vec3>,
    pub columns: Vec<Column>,
}

/// A field the world does not have.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown field `{name}`, expected some of {known}")]
pub struct UnknownField {
    pub name: String,
    /// The fields the world has, quoted and comma-separated.
    pub known: String,
}

impl Frame {
    /// The world's particles with the fields `names` (as `World::fields` lists them).
    pub fn from_world(world: &World, names: &[impl AsRef<str>]) -> Result<Self, UnknownField> {
        let order = world.particles.index_of_id();
        let fields = world.fields();
        let columns = names
            .iter()
            .map(|name| {
                let name = name.as_ref();
                let spec = fields.iter().find(|f| f.name == name);
                let values = spec.and_then(|_| world.field(name));
                match (spec, values) {
                    (Some(spec), Some(values)) => Ok(Column {
                        name: spec.name,
                        ply_prefix: match (spec.kind, spec.ply_prefix) {
                            (FieldKind::Vector, "") => spec.name,
                            (_, prefix) => prefix,
                        },
                        values: values.gathered(&order),
                    }),
                    _ => Err(UnknownField {
                        name: name.to_string(),
                        known: fields
                            .iter()
                            .map(|f| format!("`{}`", f.name))
                            .collect::<Vec<_>>()
                            .join(", "),
                    }),
                }
            })
            .collect::<Result<_, _>>()?;
        Ok(Frame {
            time: world.time,
            positions: order
                .iter()
                .map(|&i| world.particles.x[i as usize])
                .collect(),
            columns,
        })
    }

    /// Every field the world has.
    pub fn all_fields(world: &World) -> Self {
        let names: Vec<&str> = world.fields().iter().map(|f| f.name).collect();
        // Every name comes from the world's own list.
        Self::from_world(world, &names).unwrap_or(Frame {
            time: world.time,
            positions: Vec::new(),
            columns: Vec::new(),
        })
    }

    /// The rigid bodies' surface samples (`unisph::rigid`), if the world has bodies: positions,
    /// the `body` each belongs to (its index in the scene's order of rigid objects) and the
    /// sample's `velocity`.
    pub fn bodies(world: &World) -> Option<Self> {
        let rigid = world.stage::<unisph::rigid::RigidBodies>()?;
        let first = rigid.first_sample();
        let n = rigid.sample_count();
        let b = &world.boundary;
        Some(Frame {
            time: world.time,
            positions: b.x[first..first + n].to_vec(),
            columns: vec![
                Column {
                    name: "body",
                    ply_prefix: "body",
                    values: FieldValues::Integer(
                        rigid.sample_bodies().iter().map(|&i| i as i32).collect(),
                    ),
                },
                Column {
                    name: "velocity",
                    ply_prefix: "velocity",
                    values: FieldValues::Vector(
                        (first..first + n).map(|s| b.velocity(s)).collect(),
                    ),
                },
            ],
        })
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
}

/// Little-endian bytes of the solver's reals.
pub(crate) fn push_real(out: &mut Vec<u8>, x: Real) {
    out.extend_from_slice(&x.to_le_bytes());
}

pub(crate) fn real_is_f64() -> bool {
    std::mem::size_of::<Real>() == 8
}
