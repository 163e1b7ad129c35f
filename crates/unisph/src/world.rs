//! The simulation state: particles, boundaries, materials, settings and clock.

use crate::boundary::akinci2012::lattice_volume;
use crate::boundary::BoundarySet;
use crate::elasticity::{ElasticBody, ElasticityMethod, Solids};
use crate::kernel::{CubicSpline, KernelKind, WendlandC2};
use crate::neighbors::{CellGrid, NeighborList};
use crate::particles::Particles;
use crate::periodic::Periodic;
use crate::pressure::{PressureMethod, PressureSystem, StepStats};
use crate::profile::Profile;
use crate::timestep::TimeStepSettings;
use crate::viscosity::{laplacian_coefficient, ViscosityMethod};
use crate::{Real, SimError, Vec3};

/// A material: what its particles are made of.
#[derive(Clone, Debug)]
pub struct Material {
    pub name: String,
    /// Rest density ρ₀ (kg/m³).
    pub density: Real,
    pub viscosity: ViscosityMethod,
    /// XSPH coefficient (dimensionless, 0 = off).
    pub xsph: Real,
    /// Elasticity model of an elastic solid; `None` for a fluid.
    pub elasticity: Option<ElasticityMethod>,
}

/// Global solver settings.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Particle radius r (m); spacing d = 2r.
    pub particle_radius: Real,
    /// Support radius h (m); 4r is the usual choice.
    pub support_radius: Real,
    pub kernel: KernelKind,
    /// Gravity (m/s²).
    pub gravity: Vec3,
    pub time_step: TimeStepSettings,
    pub pressure: PressureMethod,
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

/// Everything a run evolves.
pub struct World {
    pub settings: Settings,
    pub materials: Vec<Material>,
    pub particles: Particles,
    pub boundary: BoundarySet,
    /// Rest state of the elastic particles (empty without elastic bodies).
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
    pub last_limit_reason: &'static str,
    /// The fastest dynamic particle's speed when the last step was chosen (m/s).
    pub last_v_max: Real,
    pub profile: Profile,
    /// What the pressure solvers did in the last step.
    pub stats: StepStats,
    pub(crate) pressure_system: PressureSystem,
    pub(crate) contact_scratch: crate::contact::ContactScratch,
    pub(crate) viscosity_systems: crate::viscosity::ImplicitSystems,
    pub(crate) scratch: Vec<Vec3>,
    /// The viscous Laplacian's coefficient C at this kernel and spacing
    /// (`viscosity::laplacian_coefficient`).
    pub laplacian: Real,
}

impl World {
    /// Assemble a world; boundary volumes are computed here, once. `boundary_samples` are
    /// surface samples (Akinci volumes); `lattice_walls` continue the fluid lattice (spacing
    /// d = 2r, volume d³, density constraints in the implicit solvers: see `BoundarySet`).
    pub fn new(
        settings: Settings,
        materials: Vec<Material>,
        particles: Particles,
        boundary_samples: Vec<Vec3>,
        lattice_walls: Vec<Vec3>,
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
        let (surface, lattice) = (boundary_samples, lattice_walls);
        let (boundary, laplacian) = match settings.kernel {
            KernelKind::CubicSpline => {
                let k = CubicSpline::new(h);
                (
                    BoundarySet::with_lattice(surface, lattice, lattice_volume(&k, d), &k, per),
                    laplacian_coefficient(&k, d),
                )
            }
            KernelKind::WendlandC2 => {
                let k = WendlandC2::new(h);
                (
                    BoundarySet::with_lattice(surface, lattice, lattice_volume(&k, d), &k, per),
                    laplacian_coefficient(&k, d),
                )
            }
        };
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
            last_limit_reason: "",
            last_v_max: 0.0,
            profile: Profile::default(),
            stats: StepStats::default(),
            pressure_system: PressureSystem::default(),
            contact_scratch: Default::default(),
            viscosity_systems: Default::default(),
            scratch: Vec::new(),
            laplacian,
        })
    }

    /// Make `bodies` elastic: their particles' current positions become their rest state. Every
    /// particle of an elastic material must be in exactly one body. Called once, before the first
    /// step and after any particle is left out (ids must be final).
    pub fn add_elastic_bodies(&mut self, bodies: &[ElasticBody]) -> Result<(), SimError> {
        if !bodies.is_empty() && self.settings.periodic.any() {
            return Err(SimError::InvalidSetup(
                "elastic bodies in a periodic domain are not supported yet".into(),
            ));
        }
        let methods: Vec<_> = self.materials.iter().map(|m| m.elasticity).collect();
        for (m, method) in self.materials.iter().zip(&methods) {
            if let Some(method) = method {
                method
                    .elastic()
                    .check()
                    .map_err(|e| SimError::InvalidSetup(format!("material {}: {e}", m.name)))?;
            }
        }
        let h = self.settings.support_radius;
        self.solids = match self.settings.kernel {
            KernelKind::CubicSpline => {
                Solids::new(&CubicSpline::new(h), &self.particles, &methods, bodies)?
            }
            KernelKind::WendlandC2 => {
                Solids::new(&WendlandC2::new(h), &self.particles, &methods, bodies)?
            }
        };
        Ok(())
    }

    /// Particle spacing d = 2r (m).
    pub fn spacing(&self) -> Real {
        2.0 * self.settings.particle_radius
    }
}

impl World {
    /// Bytes the run will hold, estimated with 40 fluid and 15 boundary neighbours per particle.
    pub fn estimated_memory(&self) -> usize {
        let n = self.particles.len();
        let v = std::mem::size_of::<Vec3>();
        let per_particle = crate::particles::Particles::bytes_per_particle()
            + 4 * (40 + 15 + 2)      // neighbour lists (indices + offsets)
            + 4 + v + 2 * 12          // grid: order, sorted positions, sort pairs and their buffer
            + v; // scratch velocities
        let implicit = if self.settings.pressure.is_implicit() {
            // cached pair scalars, positions, g_i, G q, 1/|L_ii|, 1/ρ₀, source, unknown, next,
            // counts
            40 * std::mem::size_of::<Real>() + 3 * v + 5 * std::mem::size_of::<Real>() + 4
        } else {
            0
        };
        // position, volume, self density, lattice flag, grid; a lattice sample next to the fluid
        // also holds a row of the implicit solve (≈ 15 pair entries of 8 B and 8 scalars).
        let per_boundary = v + 2 * std::mem::size_of::<Real>() + 1 + 4 + v + 12;
        let wall_pairs = if self.settings.pressure.is_implicit() && self.boundary.has_lattice() {
            // V_b ∇W_ib per fluid–wall pair, stored on both sides.
            15 * (v + 8)
        } else {
            0
        };
        // Implicit viscosity: ≈ 40 pairs of (index, u_ij), two blocks and six vectors per member;
        // Takahashi 2015 holds its own pairs (index, m_j ∇W_ij) and stresses beside those.
        let mat3 = std::mem::size_of::<crate::Mat3>();
        let mut viscous = 0;
        if self.materials.iter().any(|m| m.viscosity.is_implicit()) {
            viscous += 40 * (4 + v) + 2 * mat3 + 6 * v + 12;
        }
        if self
            .materials
            .iter()
            .any(|m| matches!(m.viscosity, ViscosityMethod::Takahashi2015(_)))
        {
            viscous += 40 * (4 + v) + 3 * mat3 + 2 * v;
        }
        n * (per_particle + implicit + wall_pairs + viscous)
            + self.boundary.len() * per_boundary
            + self.solids.bytes()
    }
}
