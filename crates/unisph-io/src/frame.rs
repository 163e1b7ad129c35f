use unisph::particles::Particles;
use unisph::{Real, Vec3};

/// A per-particle attribute that frames can carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Attribute {
    Velocity,
    Density,
    Pressure,
    Material,
    Id,
}

impl Attribute {
    /// Every attribute, in the order exports list them.
    pub const ALL: [Attribute; 5] = [
        Attribute::Velocity,
        Attribute::Density,
        Attribute::Pressure,
        Attribute::Material,
        Attribute::Id,
    ];

    /// The attribute called `name` (as in scene files and exports).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|a| a.name() == name)
    }

    pub fn name(self) -> &'static str {
        match self {
            Attribute::Velocity => "velocity",
            Attribute::Density => "density",
            Attribute::Pressure => "pressure",
            Attribute::Material => "material",
            Attribute::Id => "id",
        }
    }
}

/// Values of one attribute for every particle.
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    Vector(Vec<Vec3>),
    Scalar(Vec<Real>),
    Int(Vec<i32>),
}

/// One frame: positions and the chosen attributes, particles in creation order (so point `k` is
/// the same particle in every frame).
#[derive(Debug, Clone)]
pub struct Frame {
    pub time: f64,
    pub positions: Vec<Vec3>,
    pub columns: Vec<(Attribute, Column)>,
}

impl Frame {
    pub fn from_particles(p: &Particles, time: f64, attributes: &[Attribute]) -> Self {
        let order = p.index_of_id();
        let gather =
            |f: &dyn Fn(usize) -> Vec3| order.iter().map(|&i| f(i as usize)).collect::<Vec<_>>();
        let scalars = |s: &[Real]| order.iter().map(|&i| s[i as usize]).collect::<Vec<_>>();
        let columns = attributes
            .iter()
            .map(|&a| {
                let c = match a {
                    Attribute::Velocity => Column::Vector(gather(&|i| p.v[i])),
                    Attribute::Density => Column::Scalar(scalars(&p.density)),
                    Attribute::Pressure => Column::Scalar(scalars(&p.pressure)),
                    Attribute::Material => Column::Int(
                        order
                            .iter()
                            .map(|&i| p.material[i as usize] as i32)
                            .collect(),
                    ),
                    Attribute::Id => {
                        Column::Int(order.iter().map(|&i| p.id[i as usize] as i32).collect())
                    }
                };
                (a, c)
            })
            .collect();
        Frame {
            time,
            positions: gather(&|i| p.x[i]),
            columns,
        }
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
