//! The seams of the time step: one narrow trait per kind of stage, the context every stage reads,
//! and the pipeline the world runs (`step.rs`).
//!
//! A method is one type that implements [`Stage`] (what every stage has: its name, its state,
//! how that follows the particles and what a checkpoint keeps of it, its memory, its fields, its
//! reports, its Δt limit) and the
//! trait of the slot it fills:
//! - [`Force`]: an explicit acceleration added before Δt is chosen (gravity, explicit viscosity,
//!   surface tension);
//! - [`VelocitySolve`]: a velocity update over the chosen Δt before the pressure solve (implicit
//!   viscosity; elasticity with its zero-energy-mode correction);
//! - [`crate::pressure::PressureSolver`]: the pressure solve that turns the predicted velocities
//!   into the step's, with the phases that bring rows of their own
//!   ([`crate::pressure::PressureCoupling`]);
//! - [`Filter`]: a velocity correction after the pressure solve (clamped solids, the contact
//!   guard, XSPH).
//!
//! Methods of a material are picked in the scene and put in place by their registration
//! (`methods.rs`) through a [`PipelineBuilder`].

use std::any::{Any, TypeId};

use crate::boundary::BoundarySet;
use crate::checkpoint::{CheckpointError, State};
use crate::elasticity::Solids;
use crate::field::{FieldSpec, FieldValues};
use crate::kernel::KernelKind;
use crate::neighbors::NeighborList;
use crate::particles::Particles;
use crate::periodic::Periodic;
use crate::profile::Profile;
use crate::report::{CountSpec, ReportSpec, StepStats};
use crate::timestep::Limit;
use crate::{Real, Vec3};

/// A material: what its particles are made of. Its methods live in the pipeline's stages.
#[derive(Clone, Debug)]
pub struct Material {
    pub name: String,
    /// Rest density ρ₀ (kg/m³).
    pub density: Real,
    /// XSPH coefficient (dimensionless, 0 = off).
    pub xsph: Real,
    /// Whether its particles are solid bodies (an elasticity method), not a fluid.
    pub solid: bool,
}

/// What a stage reads of the world during a step.
#[derive(Clone, Copy)]
pub struct StepContext<'a> {
    pub kernel: KernelKind,
    /// Support radius h (m).
    pub support: Real,
    /// Particle spacing d = 2r (m).
    pub spacing: Real,
    /// Gravitational acceleration (m/s²).
    pub gravity: Vec3,
    pub periodic: &'a Periodic,
    /// Each dynamic particle's dynamic neighbours.
    pub neighbors: &'a NeighborList,
    /// The boundary samples (see [`crate::boundary::BoundaryModel`]) and each dynamic particle's
    /// samples within h.
    pub boundary: &'a BoundarySet,
    pub boundary_neighbors: &'a NeighborList,
    /// Rest state of the solid particles, located for this step.
    pub solids: &'a Solids,
    pub materials: &'a [Material],
    /// This step's Δt (s); 0 before it is chosen.
    pub dt: Real,
    /// The time the step starts from (s).
    pub time: f64,
}

/// What a stage's Δt limit may depend on.
#[derive(Clone, Copy, Debug)]
pub struct LimitContext {
    /// Courant number λ.
    pub cfl: Real,
    pub spacing: Real,
    pub support: Real,
    /// Fastest dynamic particle (m/s) and largest acceleration so far in the step (m/s²).
    pub v_max: Real,
    pub a_max: Real,
    /// |g| (m/s²).
    pub gravity: Real,
}

/// The profile and the statistics a stage adds to.
pub struct StageRun<'a> {
    pub profile: &'a mut Profile,
    pub stats: &'a mut StepStats,
}

/// What a memory estimate knows before the first step: the boundary samples and the pair counts
/// of one neighbour search at the starting positions.
pub struct Sizes<'a> {
    pub boundary: &'a BoundarySet,
    /// Fluid–fluid pairs over all particles (each pair counted from both sides).
    pub fluid_pairs: usize,
    /// Fluid–boundary pairs over all particles.
    pub boundary_pairs: usize,
    /// Dynamic particles.
    pub particles: usize,
}

impl Sizes<'_> {
    /// Mean neighbours per dynamic particle, rounded up (at least 1).
    pub fn pairs_per_particle(&self) -> usize {
        self.fluid_pairs.div_ceil(self.particles.max(1)).max(1)
    }
}

/// Solid bodies whose shape a stage asks to become their rest shape (plastic flow past the
/// range of a small-strain measure): the world rebuilds their rest state (`Solids::reshape`)
/// after the step and tells every stage (`Stage::solids_reshaped`).
#[derive(Clone, Debug, Default)]
pub struct Reshape {
    pub bodies: Vec<u32>,
    /// Rest position per solid (solid order); read for the solids of `bodies`.
    pub rest_x: Vec<Vec3>,
}

/// A method's parameter refused against the particles a scene gave ([`Stage::check`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Refusal {
    /// The material whose block holds the parameter.
    pub material: u16,
    /// The slot of the block (`"magnetic"`).
    pub slot: &'static str,
    pub error: crate::params::ParamError,
}

/// What every stage has.
pub trait Stage: Any + Send + Sync {
    /// A short name, for profiles and messages.
    fn name(&self) -> &'static str;

    /// Reorder per-particle state with the particles (`perm[new] = old`); `p` is already
    /// reordered.
    fn permute(&mut self, _perm: &[u32], _p: &Particles) {}

    /// Keep the per-particle state of the particles with `keep[i]` (before the first step,
    /// when a scene leaves particles out); `p` is already reduced.
    fn retain(&mut self, _keep: &[bool], _p: &Particles) {}

    /// The solid particles are set up (their rest state is in `solids`).
    fn solids_ready(&mut self, _solids: &Solids) {}

    /// Bodies whose rest state it asks to be rebuilt after this step.
    fn reshape(&mut self) -> Option<Reshape> {
        None
    }

    /// The rest state of `bodies` was rebuilt (their solid indices are unchanged).
    fn solids_reshaped(&mut self, _solids: &Solids, _bodies: &[u32]) {}

    /// Refuse, before the first step, particles for which a parameter cannot hold (a point
    /// magnet inside the fluid): which material's parameter, and why. `spacing` is d (m).
    fn check(&self, _p: &Particles, _spacing: Real) -> Result<(), Refusal> {
        Ok(())
    }

    /// Bytes the stage will hold for the particles `p` (an estimate before the first step).
    fn estimated_bytes(&self, _p: &Particles, _sizes: &Sizes) -> usize {
        0
    }

    /// The solves it reports every step.
    fn reports(&self) -> &'static [ReportSpec] {
        &[]
    }

    /// The counts it reports every step.
    fn counts(&self) -> &'static [CountSpec] {
        &[]
    }

    /// The fields it can show.
    fn fields(&self) -> &'static [FieldSpec] {
        &[]
    }

    /// The values of field `name`, one per particle in the order of `p`.
    fn field(&self, _name: &str, _p: &Particles) -> Option<FieldValues> {
        None
    }

    /// Its own limit on Δt.
    fn time_step_limit(&self, _ctx: &LimitContext) -> Option<Limit> {
        None
    }

    /// Save, or load over the stage as built from the same scene, whatever it keeps from one
    /// step to the next and reads before it recomputes it (warm starts, stresses, bodies): what
    /// a checkpoint needs so that a resumed run goes on bit for bit (`checkpoint.rs`). Scratch
    /// kept only for its allocations is left out.
    fn state(&mut self, _s: &mut State) -> Result<(), CheckpointError> {
        Ok(())
    }
}

impl dyn Stage {
    /// The stage as its own type, if it is a `T`.
    pub fn downcast_ref<T: Stage>(&self) -> Option<&T> {
        (self as &dyn Any).downcast_ref()
    }

    pub fn downcast_mut<T: Stage>(&mut self) -> Option<&mut T> {
        (self as &mut dyn Any).downcast_mut()
    }
}

/// An explicit acceleration added to `p.a` before Δt is chosen (the first, gravity, sets it).
pub trait Force: Stage {
    fn accelerate(&mut self, ctx: &StepContext, p: &mut Particles, run: &mut StageRun);
}

/// A velocity update over Δt before the pressure solve: it replaces or adds to `p.a` of its
/// particles, so that v + Δt a is the velocity it solved for. It may also take off `p.density`
/// of its own particles a part it knows to be an artefact of their sampling, before the pressure
/// solve reads it (plastic solids, `elasticity/von_mises.rs`).
pub trait VelocitySolve: Stage {
    fn solve(&mut self, ctx: &StepContext, p: &mut Particles, run: &mut StageRun);

    /// A correction of its particles' velocities after the pressure solve, with the state of its
    /// own solve and the step's pressure (the wall friction of granular media, which needs the
    /// normal stress the solve just found).
    fn after_pressure(&mut self, _ctx: &StepContext, _p: &mut Particles, _run: &mut StageRun) {}
}

/// A correction of the velocities after the pressure solve, before positions move.
pub trait Filter: Stage {
    fn filter(&mut self, ctx: &StepContext, p: &mut Particles, run: &mut StageRun);
}

/// What methods may read while they are put in place.
#[derive(Clone, Copy)]
pub struct Setup<'a> {
    pub kernel: KernelKind,
    pub support: Real,
    pub spacing: Real,
    pub gravity: Vec3,
    pub periodic: &'a Periodic,
    pub materials: &'a [Material],
}

/// Stages of one kind, each with the rank that orders the pipeline.
struct Ranked<T: ?Sized> {
    rank: u32,
    stage: Box<T>,
}

/// Puts stages in place while a world is set up: a method adds its material to its stage,
/// creating the stage if no other material did. Stages run in the order of their rank (the
/// registration order, `methods.rs`), whatever the order of the materials.
#[derive(Default)]
pub struct PipelineBuilder {
    rank: u32,
    forces: Vec<Ranked<dyn Force>>,
    solves: Vec<Ranked<dyn VelocitySolve>>,
    filters: Vec<Ranked<dyn Filter>>,
    pressure_accuracy: Option<Real>,
}

macro_rules! find_or_make {
    ($list:expr, $rank:expr, $make:expr, $t:ty) => {{
        let pos = $list
            .iter()
            .position(|r| (&*r.stage as &dyn Any).type_id() == TypeId::of::<$t>());
        let i = match pos {
            Some(i) => i,
            None => {
                $list.push(Ranked {
                    rank: $rank,
                    stage: Box::new($make()),
                });
                $list.len() - 1
            }
        };
        (&mut *$list[i].stage as &mut dyn Any)
            .downcast_mut::<$t>()
            .expect("found by its type id")
    }};
}

impl PipelineBuilder {
    /// Stages created from now on get `rank`.
    pub fn set_rank(&mut self, rank: u32) {
        self.rank = rank;
    }

    /// The force stage of type `T`, made by `make` if there is none yet.
    pub fn force<T: Force>(&mut self, make: impl FnOnce() -> T) -> &mut T {
        find_or_make!(self.forces, self.rank, make, T)
    }

    /// The velocity solve of type `T`, made by `make` if there is none yet.
    pub fn solve<T: VelocitySolve>(&mut self, make: impl FnOnce() -> T) -> &mut T {
        find_or_make!(self.solves, self.rank, make, T)
    }

    /// The filter of type `T`, made by `make` if there is none yet.
    pub fn filter<T: Filter>(&mut self, make: impl FnOnce() -> T) -> &mut T {
        find_or_make!(self.filters, self.rank, make, T)
    }

    /// Ask the pressure solve for a pressure accurate to `layers` × ρ₀ |g| d, the weight of that
    /// many particle layers: for a method that reads the pressure as a stress (the granular yield
    /// cone), not only through its gradient. The tightest request holds.
    pub fn require_pressure_accuracy(&mut self, layers: Real) {
        self.pressure_accuracy = Some(self.pressure_accuracy.map_or(layers, |l| l.min(layers)));
    }

    /// The stages in rank order (stable: equal ranks keep their order of creation).
    pub fn finish(mut self) -> Stages {
        self.forces.sort_by_key(|r| r.rank);
        self.solves.sort_by_key(|r| r.rank);
        self.filters.sort_by_key(|r| r.rank);
        Stages {
            forces: self.forces.into_iter().map(|r| r.stage).collect(),
            solves: self.solves.into_iter().map(|r| r.stage).collect(),
            filters: self.filters.into_iter().map(|r| r.stage).collect(),
            pressure_accuracy: self.pressure_accuracy,
        }
    }
}

/// The stages a builder put in place, in order, and what they ask of the pressure solve.
pub struct Stages {
    pub forces: Vec<Box<dyn Force>>,
    pub solves: Vec<Box<dyn VelocitySolve>>,
    pub filters: Vec<Box<dyn Filter>>,
    /// See [`PipelineBuilder::require_pressure_accuracy`].
    pub pressure_accuracy: Option<Real>,
}

/// A method's parameters per material: `None` for the materials that use another one.
#[derive(Clone, Debug)]
pub struct ByMaterial<T>(Vec<Option<T>>);

impl<T> Default for ByMaterial<T> {
    fn default() -> Self {
        Self(Vec::new())
    }
}

impl<T: Copy> ByMaterial<T> {
    /// Material `index` (of `count`) uses the method with `value`.
    pub fn set(&mut self, index: u16, count: usize, value: T) {
        self.0.resize_with(count.max(index as usize + 1), || None);
        self.0[index as usize] = Some(value);
    }

    /// Material `m`'s parameters, if it uses the method.
    #[inline(always)]
    pub fn get(&self, m: u16) -> Option<T> {
        self.0.get(m as usize).copied().flatten()
    }

    #[inline(always)]
    pub fn uses(&self, m: u16) -> bool {
        self.get(m).is_some()
    }

    /// Whether no material uses it.
    pub fn is_empty(&self) -> bool {
        self.0.iter().all(Option::is_none)
    }

    /// The parameters of the materials that use it, and those materials.
    pub fn iter(&self) -> impl Iterator<Item = (u16, T)> + '_ {
        self.0
            .iter()
            .enumerate()
            .filter_map(|(m, t)| t.map(|t| (m as u16, t)))
    }

    /// How many of the particles (by their materials) use it.
    pub fn members(&self, material: &[u16]) -> usize {
        material.iter().filter(|&&m| self.uses(m)).count()
    }
}

/// A slot of a material that scenes fill with one method (`"viscosity": {"method": ...}`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SlotSpec {
    /// Its key in a material.
    pub key: &'static str,
    pub doc: &'static str,
    /// Whether a method in it makes the material's particles solid bodies.
    pub solid: bool,
}

/// What a method may read of the material it is configured for.
#[derive(Clone, Copy, Debug)]
pub struct MaterialInfo<'a> {
    pub name: &'a str,
    /// Rest density ρ₀ (kg/m³), as the scene gave it.
    pub density: f64,
    /// The (slot, method) names of every slot the material fills, so that a method can refuse
    /// a material that lacks what it builds on.
    pub methods: &'a [(&'static str, &'static str)],
}

/// Puts a configured method in place for material `index` (`methods.rs` gives it its rank).
pub type Install = Box<dyn FnOnce(&mut PipelineBuilder, &Setup, u16) + Send>;

/// A method a material can use, as its registration (`methods.rs`) lists it: its slot, its
/// declaration, what its stage reports and shows, and how it is put in place.
pub struct MaterialMethod {
    pub slot: &'static SlotSpec,
    pub spec: &'static crate::params::MethodSpec,
    /// The solves its stage reports.
    pub reports: &'static [ReportSpec],
    /// The fields its stage can show.
    pub fields: &'static [FieldSpec],
    /// Check its parameters for a material; what puts it in place.
    pub configure:
        fn(&crate::params::Args, &MaterialInfo) -> Result<Install, crate::params::ParamError>,
}

/// A world's context without a world, for unit tests of single stages.
#[cfg(test)]
pub(crate) mod testing {
    use super::*;
    use crate::kernel::Kernel;
    use crate::neighbors::CellGrid;

    pub(crate) struct Fixture {
        pub support: Real,
        pub spacing: Real,
        pub neighbors: NeighborList,
        pub boundary_neighbors: NeighborList,
        pub boundary: BoundarySet,
        pub solids: Solids,
        pub materials: Vec<Material>,
        pub periodic: Periodic,
    }

    impl Fixture {
        /// The neighbour lists of `p` among themselves and against `boundary` under `k`, at
        /// spacing `d`, with `materials` fluids of ρ₀ 1000.
        pub fn new<K: Kernel>(
            p: &Particles,
            k: &K,
            d: Real,
            boundary: BoundarySet,
            materials: usize,
        ) -> Self {
            let h = k.support();
            let grid = CellGrid::build(&p.x, h);
            let boundary_neighbors = if boundary.is_empty() {
                NeighborList {
                    offsets: vec![0; p.len() + 1],
                    indices: vec![],
                }
            } else {
                boundary.grid.neighbors(&p.x, h, false)
            };
            Self {
                support: h,
                spacing: d,
                neighbors: grid.neighbors(&p.x, h, true),
                boundary_neighbors,
                boundary,
                solids: Solids::default(),
                materials: (0..materials)
                    .map(|m| Material {
                        name: format!("m{m}"),
                        density: 1000.0,
                        xsph: 0.0,
                        solid: false,
                    })
                    .collect(),
                periodic: Periodic::none(),
            }
        }

        pub fn ctx(&self, dt: Real) -> StepContext<'_> {
            StepContext {
                kernel: KernelKind::CubicSpline,
                support: self.support,
                spacing: self.spacing,
                gravity: Vec3::ZERO,
                periodic: &self.periodic,
                neighbors: &self.neighbors,
                boundary: &self.boundary,
                boundary_neighbors: &self.boundary_neighbors,
                solids: &self.solids,
                materials: &self.materials,
                dt,
                time: 0.0,
            }
        }
    }
}
