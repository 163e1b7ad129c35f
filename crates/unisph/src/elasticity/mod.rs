//! Elastic solids: Peer et al. 2018 (implicit, corotated) and Solenthaler et al. 2007 (explicit
//! baseline), METHODS.md §8.
//!
//! Elastic particles are ordinary dynamic particles (they take part in the pressure solve with
//! their material's rest density, which keeps their volume and resolves contact). The stage of
//! this module, [`ElasticSolids`], is the velocity solve that adds their elastic accelerations:
//! it gathers the solids' particles (their rest state is in [`Solids`], `rest_state.rs`), lets
//! each material's model compute its step (its stress, the zero-energy-mode correction of
//! `zero_energy.rs`, its time integration), and scatters the accelerations back.

pub mod algebra;
pub mod peer2018;
pub mod rest_state;
pub mod solenthaler2007;
pub mod von_mises;
pub mod zero_energy;

use std::any::{Any, TypeId};

pub(crate) use algebra::outer;
pub use algebra::{extract_rotation, CORRECTION_CONDITION, ROTATION_TOLERANCE};
pub use peer2018::Peer2018;
pub use rest_state::{ElasticBody, Group, Solids};
pub use solenthaler2007::Solenthaler2007;
pub use von_mises::VonMises;

use crate::field::{FieldSpec, FieldValues};
use crate::params::{Args, Param, Range};
use crate::particles::Particles;
use crate::profile::Profile;
use crate::report::{ErrorKind, ReportSpec, SolveReport};
use crate::stage::{
    ByMaterial, LimitContext, Reshape, SlotSpec, Stage, StageRun, StepContext, VelocitySolve,
};
use crate::timestep::Limit;
use crate::{Mat3, Mat3A, Real, Vec3};

/// The `elasticity` slot of a material.
pub const SLOT: SlotSpec = SlotSpec {
    key: "elasticity",
    doc: "Makes the material an elastic solid, picked by `method`; its particles come from `elastic_block` and `elastic_mesh` objects. Default none (a fluid).",
    solid: true,
};

/// The implicit models' solve.
pub const REPORT: ReportSpec = ReportSpec {
    key: "elasticity",
    label: "elasticity solve (CG)",
    short: "elastic CG",
    error: ErrorKind::Residual,
};

pub(crate) const YOUNGS_MODULUS: Param = Param::real(
    "youngs_modulus",
    "Pa",
    Range::POSITIVE,
    "Young's modulus E. Rubber 1e5–1e7.",
)
.noun("a Young's modulus");

pub(crate) const POISSON_RATIO: Param = Param::real(
    "poisson_ratio",
    "1",
    Range::open(-1.0, 0.5),
    "Poisson ratio ν. The pressure solve keeps the volume, so values near 0.5 are not needed for incompressible solids.",
)
.default(0.3)
.noun("a Poisson ratio");

/// The zero-energy-mode stiffness α, `default` if left out.
pub(crate) const fn zero_energy_stiffness(default: f64) -> Param {
    Param::real(
        "zero_energy_stiffness",
        "1",
        Range::NON_NEGATIVE,
        "Zero-energy-mode (hourglass) stiffness α (Ganzenmüller 2015 without his factor ½, as in SPlisHSPlasH); 0 = off.",
    )
    .default(default)
}

/// Young's modulus and Poisson ratio, the parameters every model shares.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Elastic {
    /// Young's modulus E (Pa), > 0.
    pub youngs_modulus: Real,
    /// Poisson ratio ν, in (−1, 0.5).
    pub poisson_ratio: Real,
    /// Zero-energy-mode (hourglass) stiffness α (dimensionless, Ganzenmüller 2015 without his ½,
    /// as SPlisHSPlasH; 0 = off).
    pub zero_energy_stiffness: Real,
}

impl Elastic {
    /// From a method's checked parameters (`YOUNGS_MODULUS`, `POISSON_RATIO`, the stiffness).
    pub(crate) fn from_args(a: &Args) -> Self {
        Self {
            youngs_modulus: a.real("youngs_modulus") as Real,
            poisson_ratio: a.real("poisson_ratio") as Real,
            zero_energy_stiffness: a.real("zero_energy_stiffness") as Real,
        }
    }

    /// Lamé parameters (μ, λ) = (E / 2(1 + ν), E ν / ((1 + ν)(1 − 2ν))) (Pa).
    pub fn lame(&self) -> (Real, Real) {
        let (e, nu) = (self.youngs_modulus, self.poisson_ratio);
        (
            e / (2.0 * (1.0 + nu)),
            e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)),
        )
    }

    /// P-wave speed c_p = √((λ + 2μ)/ρ₀) (m/s), the explicit methods' stability speed.
    pub fn p_wave_speed(&self, rest_density: Real) -> Real {
        let (mu, lambda) = self.lame();
        ((lambda + 2.0 * mu) / rest_density).sqrt()
    }
}

/// The solids' particles gathered into solid order for a step, and what the models share.
#[derive(Clone, Debug, Default)]
pub struct Gathered {
    pub x: Vec<Vec3>,
    pub v: Vec<Vec3>,
    /// Accelerations: the other stages' on entry, the elastic step's on return.
    pub a: Vec<Vec3>,
    pub force: Vec<Vec3>,
    /// The deformation gradient that maps rest pairs to current pairs (zero-energy modes).
    pub deformation: Vec<Mat3>,
    /// Q per solid (see `rest_state.rs`), for the force and inside an implicit product; aligned
    /// for the SIMD inner loops that gather it.
    pub q: Vec<Mat3A>,
}

impl Gathered {
    /// Gather the solids' x, v, a, and hold the fixed ones still.
    fn gather(&mut self, solids: &Solids, p: &mut Particles) {
        let n = solids.len();
        let idx = &solids.index;
        for (s, &i) in idx.iter().enumerate() {
            if solids.fixed[s] {
                p.v[i as usize] = Vec3::ZERO;
            }
        }
        self.x.clear();
        self.x.extend(idx.iter().map(|&i| p.x[i as usize]));
        self.v.clear();
        self.v.extend(idx.iter().map(|&i| p.v[i as usize]));
        self.a.clear();
        self.a.extend(idx.iter().map(|&i| p.a[i as usize]));
        self.deformation.resize(n, Mat3::IDENTITY);
        self.q.resize(n, Mat3A::IDENTITY);
        self.force.resize(n, Vec3::ZERO);
    }

    /// Write the solids' accelerations back; fixed solids get none.
    fn scatter(&self, solids: &Solids, p: &mut Particles) {
        for (s, &i) in solids.index.iter().enumerate() {
            p.a[i as usize] = if solids.fixed[s] {
                Vec3::ZERO
            } else {
                self.a[s]
            };
        }
    }
}

/// One elasticity method, for the groups (materials) that use it.
pub trait ElasticModel: Any + Send + Sync {
    /// The rest state is set up.
    fn setup(&mut self, solids: &Solids);

    /// The step of `group` over `dt`: the solids' accelerations in `g.a` replaced by (or added
    /// to) the elastic ones. `plastic`: the group's plasticity, for the models that take one
    /// (scenes give it only to those).
    fn step(
        &mut self,
        solids: &Solids,
        group: &Group,
        g: &mut Gathered,
        dt: Real,
        plastic: Option<Plastic>,
        prof: &mut Profile,
    ) -> Option<SolveReport>;

    /// The Δt an explicit model allows `group` (s).
    fn explicit_time_step(&self, _group: &Group, _cfl: Real, _spacing: Real) -> Option<Real> {
        None
    }

    /// Bytes it holds per solid and per rest pair.
    fn bytes(&self, solids_count: usize, pairs: usize) -> usize;

    /// The rest state of the solids of `bodies` was rebuilt from their positions at the start
    /// of the last step.
    fn reshaped(&mut self, _solids: &Solids, _bodies: &[u32]) {}

    /// What it keeps from one step to the next, for checkpoints (see `Stage::state`).
    fn state(
        &mut self,
        _s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        Ok(())
    }
}

/// A group's plasticity for its model's step: the flow rule and the plastic state of every
/// solid (indexed by solid).
pub struct Plastic<'a> {
    pub rule: VonMises,
    pub points: &'a mut [von_mises::Point],
}

/// The elastic step of every solid material.
#[derive(Default)]
pub struct ElasticSolids {
    models: Vec<Box<dyn ElasticModel>>,
    /// Per material: its model's index in `models`.
    owner: Vec<Option<usize>>,
    /// The groups, as the rest state set them up.
    groups: Vec<Group>,
    gathered: Gathered,
    /// The plastic materials' flow rules, and the plastic state per solid (set up with the
    /// solids when a material is plastic; solid indices never change, so it needs no reorder).
    plasticity: ByMaterial<VonMises>,
    pub plastic: Vec<von_mises::Point>,
    /// Creation id per solid, to hand out fields in particle order.
    ids: Vec<u32>,
    /// Steps since each body's rest state was last rebuilt, and the bodies to rebuild after
    /// this step.
    since_reshape: Vec<u32>,
    pending: Option<Reshape>,
}

/// The fewest steps between two rebuilds of a body's rest state (METHODS.md §9.2: not more often
/// than every ~10 steps).
const RESHAPE_INTERVAL: u32 = 10;

impl ElasticSolids {
    /// The model of type `T`, made if no material uses it yet; it serves material `index`.
    pub fn model<T: ElasticModel + Default>(&mut self, index: u16, materials: usize) -> &mut T {
        let pos = self
            .models
            .iter()
            .position(|m| (&**m as &dyn Any).type_id() == TypeId::of::<T>());
        let i = pos.unwrap_or_else(|| {
            self.models.push(Box::new(T::default()));
            self.models.len() - 1
        });
        self.owner.resize(materials, None);
        self.owner[index as usize] = Some(i);
        (&mut *self.models[i] as &mut dyn Any)
            .downcast_mut::<T>()
            .expect("found by its type id")
    }

    /// Material `index` (of `materials`) flows plastically under `rule`.
    pub fn set_plasticity(&mut self, index: u16, materials: usize, rule: VonMises) {
        self.plasticity.set(index, materials, rule);
    }

    /// Ask for the rest state of every plastic body to be rebuilt whose largest plastic strain
    /// ‖ε_p‖ passed its material's reset strain, at most every `RESHAPE_INTERVAL` steps.
    fn plan_reshape(&mut self, solids: &Solids) {
        self.since_reshape
            .iter_mut()
            .for_each(|n| *n = n.saturating_add(1));
        let mut bodies: Vec<u32> = Vec::new();
        for group in &solids.groups {
            let Some(rule) = self.plasticity.get(group.material) else {
                continue;
            };
            for s in group.range() {
                let b = solids.body[s];
                if self.since_reshape[b as usize] >= RESHAPE_INTERVAL
                    && !bodies.contains(&b)
                    && von_mises::norm(self.plastic[s].strain) > rule.reset_strain
                {
                    bodies.push(b);
                }
            }
        }
        // A request left over from a step that failed is dropped: its positions are gone.
        self.pending = (!bodies.is_empty()).then(|| Reshape {
            bodies,
            rest_x: self.gathered.x.clone(),
        });
    }

    /// Material `m`'s model.
    fn model_of(&self, m: u16) -> Option<&dyn ElasticModel> {
        let i = (*self.owner.get(m as usize)?)?;
        Some(&*self.models[i])
    }

    /// The model of type `T`, if a material uses it.
    pub fn find<T: ElasticModel>(&self) -> Option<&T> {
        self.models
            .iter()
            .find_map(|m| (&**m as &dyn Any).downcast_ref::<T>())
    }
}

impl Stage for ElasticSolids {
    fn name(&self) -> &'static str {
        "elasticity"
    }

    fn state(
        &mut self,
        s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        s.value("plastic", &mut self.plastic)?;
        s.value("since_reshape", &mut self.since_reshape)?;
        for m in &mut self.models {
            m.state(s)?;
        }
        Ok(())
    }

    fn solids_ready(&mut self, solids: &Solids) {
        self.groups = solids.groups.clone();
        if !self.plasticity.is_empty() {
            self.plastic = vec![von_mises::Point::default(); solids.len()];
            self.ids = solids.id.clone();
            let bodies = solids.body.iter().max().map_or(0, |&b| b as usize + 1);
            self.since_reshape = vec![0; bodies];
        }
        for m in &mut self.models {
            m.setup(solids);
        }
    }

    /// The explicit models' P-wave limit, `cfl` d / c_p.
    fn time_step_limit(&self, ctx: &LimitContext) -> Option<Limit> {
        let dt = self
            .groups
            .iter()
            .filter_map(|g| {
                self.model_of(g.material)?
                    .explicit_time_step(g, ctx.cfl, ctx.spacing)
            })
            .fold(Real::INFINITY, Real::min);
        dt.is_finite().then_some(Limit {
            dt,
            reason: "explicit elasticity",
        })
    }

    fn estimated_bytes(&self, p: &Particles, sizes: &crate::stage::Sizes) -> usize {
        // At the fluid's mean neighbour count as rest pairs per solid: the gathered arrays (x, v, a, force, F, Q) and the
        // models' own.
        let solids = p
            .material
            .iter()
            .filter(|&&m| self.model_of(m).is_some())
            .count();
        let (v, m) = (std::mem::size_of::<Vec3>(), std::mem::size_of::<Mat3>());
        let own: usize = self
            .models
            .iter()
            .map(|m| m.bytes(solids, sizes.pairs_per_particle() * solids))
            .sum();
        let plastic = if self.plasticity.is_empty() {
            0
        } else {
            solids * (std::mem::size_of::<von_mises::Point>() + 4)
        };
        solids * (4 * v + 2 * m) + own + plastic
    }

    fn reports(&self) -> &'static [ReportSpec] {
        &[REPORT]
    }

    fn reshape(&mut self) -> Option<Reshape> {
        self.pending.take()
    }

    /// The plastic strain of a rebuilt body becomes minus its elastic strain at the new rest
    /// positions, so it keeps the stress it had (`von_mises.rs`).
    fn solids_reshaped(&mut self, solids: &Solids, bodies: &[u32]) {
        self.groups = solids.groups.clone();
        for m in &mut self.models {
            m.reshaped(solids, bodies);
        }
        if self.plastic.len() == solids.len() {
            for (s, point) in self.plastic.iter_mut().enumerate() {
                if bodies.contains(&solids.body[s]) {
                    point.rest_rebuilt(self.gathered.deformation[s]);
                }
            }
            for &b in bodies {
                self.since_reshape[b as usize] = 0;
            }
        }
    }

    fn fields(&self) -> &'static [FieldSpec] {
        if self.plasticity.is_empty() {
            &[]
        } else {
            von_mises::FIELDS
        }
    }

    fn field(&self, name: &str, p: &Particles) -> Option<FieldValues> {
        if self.plasticity.is_empty() || self.plastic.len() != self.ids.len() {
            return None;
        }
        let inv = p.index_of_id();
        let index = |s: usize| inv[self.ids[s] as usize] as usize;
        let scalar = |f: fn(&von_mises::Point) -> Real| {
            let mut out = vec![0.0; p.len()];
            for (s, point) in self.plastic.iter().enumerate() {
                out[index(s)] = f(point);
            }
            FieldValues::Scalar(out)
        };
        match name {
            "plastic_strain" => Some(scalar(|q| q.equivalent)),
            "von_mises_stress" => Some(scalar(|q| q.stress)),
            "yielded" => {
                let mut out = vec![0; p.len()];
                for (s, point) in self.plastic.iter().enumerate() {
                    out[index(s)] = point.yielding as i32;
                }
                Some(FieldValues::Integer(out))
            }
            _ => None,
        }
    }
}

impl VelocitySolve for ElasticSolids {
    fn solve(&mut self, ctx: &StepContext, p: &mut Particles, run: &mut StageRun) {
        let solids = ctx.solids;
        if solids.is_empty() {
            return;
        }
        let g = &mut self.gathered;
        run.profile
            .time("elasticity/gather", || g.gather(solids, p));
        let mut report: Option<SolveReport> = None;
        for group in &solids.groups {
            let Some(i) = self.owner.get(group.material as usize).copied().flatten() else {
                continue;
            };
            let plastic = self.plasticity.get(group.material).map(|rule| Plastic {
                rule,
                points: &mut self.plastic,
            });
            let r = self.models[i].step(
                solids,
                group,
                &mut self.gathered,
                ctx.dt,
                plastic,
                run.profile,
            );
            if let Some(r) = r {
                report = Some(report.map_or(r, |a| a.merge(r)));
            }
        }
        let g = &self.gathered;
        run.profile
            .time("elasticity/gather", || g.scatter(solids, p));
        // The plastic solids' densities, less the excess their plastic shape gives the SPH sum,
        // before the pressure solve reads them; and the bodies whose plastic strain outgrew the
        // small-strain range (`von_mises.rs`).
        if !self.plasticity.is_empty() {
            let points = &mut self.plastic;
            run.profile.time("elasticity/plastic density", || {
                crate::with_kernel!(ctx.kernel, ctx.support, |k| {
                    for group in &solids.groups {
                        if self.plasticity.uses(group.material) {
                            von_mises::lattice_density(k, solids, group, ctx.spacing, points, p);
                        }
                    }
                })
            });
            self.plan_reshape(solids);
        }
        if let Some(r) = report {
            run.stats.add(&REPORT, r);
        }
    }
}
