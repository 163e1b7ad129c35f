//! The simulation state: particles, boundaries, materials, the pipeline of stages, settings and
//! clock.

use crate::boundary::akinci2012::lattice_volume;
use crate::boundary::{BoundarySet, LatticeWalls};
use crate::contact::SolidGuard;
use crate::elasticity::{ElasticBody, Solids};
use crate::field::{FieldSpec, FieldValues, PARTICLE_FIELDS};
use crate::gravity::Gravity;
use crate::neighbors::{CellGrid, NeighborList};
use crate::particles::Particles;
use crate::periodic::Periodic;
use crate::pressure::{Couplings, PressureKind, PressureSolver};
use crate::profile::Profile;
use crate::report::{CountSpec, ReportSpec, RunStats, StepStats};
use crate::rigid::{RigidBodies, RigidBody};
use crate::stage::{Filter, Force, Install, PipelineBuilder, Setup, Stage, VelocitySolve};
use crate::timestep::TimeStepSettings;
use crate::viscosity::xsph::Xsph;
use crate::{Real, SimError, Vec3};

pub use crate::stage::Material;

/// Global solver settings.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Particle radius r (m); spacing d = 2r.
    pub particle_radius: Real,
    /// Support radius h (m); 4r is the usual choice.
    pub support_radius: Real,
    pub kernel: crate::kernel::KernelKind,
    /// Gravity (m/s²).
    pub gravity: Vec3,
    pub time_step: TimeStepSettings,
    /// Steps between Z-order reorders of the particle arrays (0 = never).
    pub reorder_interval: u64,
    /// Speed (m/s) above which a particle counts as blown up.
    pub max_speed: Real,
    /// The minimum-distance guard between bodies (see `contact`).
    pub contact: crate::contact::ContactGuard,
    /// Periodic axes of the domain (see `periodic`).
    pub periodic: Periodic,
}

/// Neighbour lists of the dynamic particles: dynamic–dynamic and dynamic–boundary.
#[derive(Default, Clone)]
pub struct Neighborhood {
    pub grid: CellGrid,
    pub fluid: NeighborList,
    pub boundary: NeighborList,
}

/// The stages a world runs each step, in order (`step.rs`).
pub struct Pipeline {
    pub forces: Vec<Box<dyn Force>>,
    pub solves: Vec<Box<dyn VelocitySolve>>,
    pub pressure: Box<dyn PressureSolver>,
    pub couplings: Couplings,
    pub filters: Vec<Box<dyn Filter>>,
}

impl Pipeline {
    /// Every stage, in the order of the step.
    pub fn stages(&self) -> impl Iterator<Item = &dyn Stage> {
        let forces = self.forces.iter().map(|s| &**s as &dyn Stage);
        let solves = self.solves.iter().map(|s| &**s as &dyn Stage);
        let couplings = self.couplings.iter().map(|s| &**s as &dyn Stage);
        let filters = self.filters.iter().map(|s| &**s as &dyn Stage);
        forces
            .chain(solves)
            .chain(std::iter::once(&*self.pressure as &dyn Stage))
            .chain(couplings)
            .chain(filters)
    }

    pub fn stages_mut(&mut self) -> impl Iterator<Item = &mut dyn Stage> {
        let forces = self.forces.iter_mut().map(|s| &mut **s as &mut dyn Stage);
        let solves = self.solves.iter_mut().map(|s| &mut **s as &mut dyn Stage);
        let couplings = self
            .couplings
            .iter_mut()
            .map(|s| &mut **s as &mut dyn Stage);
        let filters = self.filters.iter_mut().map(|s| &mut **s as &mut dyn Stage);
        forces
            .chain(solves)
            .chain(std::iter::once(&mut *self.pressure as &mut dyn Stage))
            .chain(couplings)
            .chain(filters)
    }
}

/// The boundary samples of a world: surface samples (Akinci volumes) and lattice samples that
/// continue the fluid lattice (spacing d = 2r, volume d³, density rows of their own under the
/// implicit solvers: see `BoundarySet`).
#[derive(Clone, Debug, Default)]
pub struct Walls {
    pub surface: Vec<Vec3>,
    pub lattice: Vec<Vec3>,
}

/// The methods of a world: its pressure solver, and each material's methods with the rank of
/// their stage (`methods::rank`) and what puts them in place.
pub struct Methods {
    pub pressure: Box<dyn PressureSolver>,
    pub materials: Vec<(u16, u32, Install)>,
}

/// Stage ranks of the built-in filters: after every registered method.
const SOLID_GUARD_RANK: u32 = 1 << 20;
const XSPH_RANK: u32 = SOLID_GUARD_RANK + 1;

/// Everything a run evolves.
pub struct World {
    pub settings: Settings,
    pub materials: Vec<Material>,
    pub particles: Particles,
    pub boundary: BoundarySet,
    /// Rest state of the solid particles (empty without solid bodies).
    pub solids: Solids,
    pub neighbors: Neighborhood,
    /// Simulated time (s), kept in f64 so long runs do not lose steps to rounding.
    pub time: f64,
    pub steps: u64,
    /// The last step taken (s).
    pub last_dt: Real,
    /// The stability limit of the last step (s), before frame alignment.
    pub last_limit: Real,
    /// What set that limit ("advection CFL", "step growth", ...).
    pub last_limit_reason: std::borrow::Cow<'static, str>,
    /// The fastest dynamic particle's speed when the last step was chosen (m/s).
    pub last_v_max: Real,
    pub profile: Profile,
    /// What the solvers did in the last step.
    pub stats: StepStats,
    pub pipeline: Pipeline,
}

impl World {
    /// Assemble a world; boundary volumes are computed here, once, and every method is put in
    /// place.
    pub fn new(
        settings: Settings,
        materials: Vec<Material>,
        particles: Particles,
        walls: Walls,
        methods: Methods,
    ) -> Result<Self, SimError> {
        if !(settings.particle_radius > 0.0 && settings.support_radius > 0.0) {
            return Err(SimError::InvalidSetup(
                "particle and support radius must be positive".into(),
            ));
        }
        if let Some(&m) = particles
            .material
            .iter()
            .find(|&&m| m as usize >= materials.len())
        {
            return Err(SimError::InvalidSetup(format!(
                "particle material index {m} has no material"
            )));
        }
        let h = settings.support_radius;
        let d = 2.0 * settings.particle_radius;
        let per = settings.periodic;
        for (a, name) in ["x", "y", "z"].iter().enumerate() {
            if per.is_periodic(a) && per.length(a) < 2.0 * h {
                return Err(SimError::InvalidSetup(format!(
                    "the periodic {name} axis is {} m long, less than twice the support radius ({} m)",
                    per.length(a),
                    2.0 * h
                )));
            }
        }
        let mut particles = particles;
        particles.x.iter_mut().for_each(|x| *x = per.wrap(*x));
        let boundary = crate::with_kernel!(settings.kernel, h, |k| {
            BoundarySet::with_lattice(walls.surface, walls.lattice, lattice_volume(k, d), k, per)
        });
        let pipeline = Self::pipeline(&settings, &materials, &boundary, methods);
        Ok(Self {
            settings,
            materials,
            particles,
            boundary,
            solids: Solids::default(),
            neighbors: Neighborhood::default(),
            time: 0.0,
            steps: 0,
            last_dt: 0.0,
            last_limit: 0.0,
            last_limit_reason: "".into(),
            last_v_max: 0.0,
            profile: Profile::default(),
            stats: StepStats::default(),
            pipeline,
        })
    }

    /// The stages: gravity first, the materials' methods in registration order, the pressure
    /// solver with the lattice walls coupled in (implicit solvers), the solids' guard and XSPH.
    fn pipeline(
        settings: &Settings,
        materials: &[Material],
        boundary: &BoundarySet,
        methods: Methods,
    ) -> Pipeline {
        let setup = Setup {
            kernel: settings.kernel,
            support: settings.support_radius,
            spacing: 2.0 * settings.particle_radius,
            gravity: settings.gravity,
            periodic: &settings.periodic,
            materials,
        };
        let mut b = PipelineBuilder::default();
        b.set_rank(0);
        b.force(|| Gravity);
        for (index, rank, install) in methods.materials {
            b.set_rank(rank);
            install(&mut b, &setup, index);
        }
        if materials.iter().any(|m| m.solid) {
            b.set_rank(SOLID_GUARD_RANK);
            b.filter(|| SolidGuard::new(settings.contact));
        }
        if materials.iter().any(|m| m.xsph > 0.0) {
            b.set_rank(XSPH_RANK);
            b.filter(|| Xsph::new(materials.iter().map(|m| m.xsph).collect()));
        }
        let crate::stage::Stages {
            forces,
            solves,
            filters,
            pressure_accuracy,
        } = b.finish();
        let mut pressure = methods.pressure;
        if let Some(layers) = pressure_accuracy {
            pressure.require_pressure_accuracy(layers);
        }
        let mut couplings: Couplings = Vec::new();
        if pressure.kind() == PressureKind::Implicit && boundary.has_lattice() {
            couplings.push(Box::new(LatticeWalls::default()));
        }
        Pipeline {
            forces,
            solves,
            pressure,
            couplings,
            filters,
        }
    }

    /// Make `bodies` solid: their particles' current positions become their rest state. Every
    /// particle of a solid material must be in exactly one body. Called once, before the first
    /// step and after any particle is left out (ids must be final).
    pub fn add_elastic_bodies(&mut self, bodies: &[ElasticBody]) -> Result<(), SimError> {
        if !bodies.is_empty() && self.settings.periodic.any() {
            return Err(SimError::InvalidSetup(
                "elastic bodies in a periodic domain are not supported yet".into(),
            ));
        }
        let solid: Vec<bool> = self.materials.iter().map(|m| m.solid).collect();
        let h = self.settings.support_radius;
        self.solids = crate::with_kernel!(self.settings.kernel, h, |k| {
            Solids::new(k, &self.particles, &solid, bodies)
        })?;
        for s in self.pipeline.stages_mut() {
            s.solids_ready(&self.solids);
        }
        Ok(())
    }

    /// Add rigid bodies (Gissler et al. 2019, `rigid`): their samples join the boundary as moving
    /// samples, and the bodies take part in the pressure solve. Called once, before the first
    /// step.
    pub fn add_rigid_bodies(&mut self, bodies: Vec<RigidBody>) -> Result<(), SimError> {
        if bodies.is_empty() {
            return Ok(());
        }
        if self.settings.periodic.any() {
            return Err(SimError::InvalidSetup(
                "rigid bodies in a periodic domain are not supported yet".into(),
            ));
        }
        if self.stage::<RigidBodies>().is_some() {
            return Err(SimError::InvalidSetup(
                "rigid bodies were already added".into(),
            ));
        }
        for b in &bodies {
            let inertia_ok = b.inertia.to_cols_array().iter().all(|x| x.is_finite())
                && b.inertia.determinant() > 0.0;
            if !(b.mass.is_finite() && b.mass > 0.0 && inertia_ok) {
                return Err(SimError::InvalidSetup(format!(
                    "rigid body {}: mass {} kg and inertia must be positive and finite",
                    b.name, b.mass
                )));
            }
            if b.samples.is_empty() || b.samples.len() != b.normals.len() {
                return Err(SimError::InvalidSetup(format!(
                    "rigid body {}: {} samples and {} normals (one normal per sample, at least one sample)",
                    b.name,
                    b.samples.len(),
                    b.normals.len()
                )));
            }
        }
        let (h, d) = (self.settings.support_radius, self.spacing());
        let mut rigid =
            crate::with_kernel!(self.settings.kernel, h, |k| RigidBodies::new(k, d, bodies));
        let first = self
            .boundary
            .add_moving(&rigid.sample_positions(), rigid.sample_volumes());
        rigid.set_first(first);
        rigid.set_explicit(self.pipeline.pressure.kind() == PressureKind::Explicit);
        rigid.place_samples(&mut self.boundary);
        self.pipeline.couplings.push(Box::new(rigid));
        Ok(())
    }

    /// The stage of type `T`, mutable (a kinematic body's velocity, set from a script).
    pub fn stage_mut<T: Stage>(&mut self) -> Option<&mut T> {
        self.pipeline
            .stages_mut()
            .find_map(|s| (s as &mut dyn std::any::Any).downcast_mut::<T>())
    }

    /// Particle spacing d = 2r (m).
    pub fn spacing(&self) -> Real {
        2.0 * self.settings.particle_radius
    }

    /// The stage of type `T`, if the world has one (a method's state, for tests and tools).
    pub fn stage<T: Stage>(&self) -> Option<&T> {
        self.pipeline.stages().find_map(|s| s.downcast_ref::<T>())
    }

    /// Every stage's check of the particles as they are now (before the first step): the first
    /// refusal.
    pub fn check_stages(&self) -> Result<(), crate::stage::Refusal> {
        let d = self.spacing();
        self.pipeline
            .stages()
            .try_for_each(|s| s.check(&self.particles, d))
    }

    /// The solves this world's stages report, in the order of the step (each key once).
    pub fn reports(&self) -> Vec<&'static ReportSpec> {
        let mut out: Vec<&'static ReportSpec> = Vec::new();
        let pressure = self.pipeline.pressure.reports().iter();
        for r in pressure.chain(self.pipeline.stages().flat_map(|s| s.reports())) {
            if !out.iter().any(|o| o.key == r.key) {
                out.push(r);
            }
        }
        out
    }

    /// The counts this world's stages report.
    pub fn counts(&self) -> Vec<&'static CountSpec> {
        self.pipeline.stages().flat_map(|s| s.counts()).collect()
    }

    /// Empty run totals with this world's reports in their order.
    pub fn run_stats(&self) -> RunStats {
        RunStats {
            solves: self
                .reports()
                .into_iter()
                .map(|r| (r, Default::default()))
                .collect(),
            counts: self.counts().into_iter().map(|c| (c, 0, 0)).collect(),
            ..RunStats::default()
        }
    }

    /// The fields this world can show: the particles', then its stages'.
    pub fn fields(&self) -> Vec<&'static FieldSpec> {
        PARTICLE_FIELDS
            .iter()
            .chain(self.pipeline.stages().flat_map(|s| s.fields()))
            .collect()
    }

    /// The values of field `name`, one per particle in the order of the particle arrays.
    pub fn field(&self, name: &str) -> Option<FieldValues> {
        let p = &self.particles;
        Some(match name {
            "velocity" => FieldValues::Vector(p.v.clone()),
            "density" => FieldValues::Scalar(p.density.clone()),
            "pressure" => FieldValues::Scalar(p.pressure.clone()),
            "material" => FieldValues::Integer(p.material.iter().map(|&m| m as i32).collect()),
            "id" => FieldValues::Integer(p.id.iter().map(|&i| i as i32).collect()),
            _ => return self.pipeline.stages().find_map(|s| s.field(name, p)),
        })
    }

    /// Bytes the run will hold, estimated from one neighbour search at the starting positions
    /// (its lists are dropped again): the pair counts set the neighbour lists and every stage's
    /// per-pair arrays.
    pub fn estimated_memory(&self) -> usize {
        let sizes = self.sizes();
        let n = self.particles.len();
        let v = std::mem::size_of::<Vec3>();
        // Neighbour lists: indices with the room the search writes into (`neighbors_into`: 1/8
        // and two per query more than last time), and offsets.
        let pairs = sizes.fluid_pairs + sizes.boundary_pairs;
        let lists = (pairs * 9 / 8 + 2 * 2 * n) * 4 + 2 * 4 * n;
        // Grid: order, sorted positions, sort pairs and their buffer.
        let per_particle = Particles::bytes_per_particle() + 4 + v + 2 * 12;
        // Position, volume, self density, lattice flag, grid.
        let per_boundary = v + 2 * std::mem::size_of::<Real>() + 1 + 4 + v + 12;
        let stages: usize = self
            .pipeline
            .stages()
            .map(|s| s.estimated_bytes(&self.particles, &sizes))
            .sum();
        n * per_particle + lists + self.boundary.len() * per_boundary + self.solids.bytes() + stages
    }

    /// Pair counts of a neighbour search at the current positions.
    fn sizes(&self) -> crate::stage::Sizes<'_> {
        let (x, h) = (&self.particles.x, self.settings.support_radius);
        let mut grid = CellGrid::default();
        grid.rebuild_periodic(x, h, self.settings.periodic);
        let mut list = NeighborList::default();
        grid.neighbors_into(x, h, true, &mut list);
        let fluid_pairs = list.indices.len();
        self.boundary.grid.neighbors_into(x, h, false, &mut list);
        crate::stage::Sizes {
            boundary: &self.boundary,
            fluid_pairs,
            boundary_pairs: list.indices.len(),
            particles: x.len(),
        }
    }
}
