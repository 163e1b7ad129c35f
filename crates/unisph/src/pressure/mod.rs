//! Pressure solvers. Every dynamic particle of every phase takes part; phases with rows of their
//! own join through [`PressureCoupling`].

pub mod coarse;
pub mod coupling;
pub mod dfsph;
pub mod iisph;
pub mod jacobi;
pub mod krylov;
pub mod system;
pub mod wcsph;

pub use coupling::{CouplingBuild, Couplings, FluidView, PressureCoupling, Solve};
pub use dfsph::Dfsph;
pub use iisph::Iisph;
pub use jacobi::{CompressionOnly, DensitySolve, JacobiSettings};
pub use krylov::Solver;
pub use system::PressureSystem;
pub use wcsph::Wcsph;

use crate::field::{FieldKind, FieldSpec};
use crate::params::{Args, MethodSpec, ParamError};
use crate::particles::Particles;
use crate::report::ReportSpec;
use crate::stage::{Stage, StageRun, StepContext};
use crate::Real;

/// How a solver finds pressure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PressureKind {
    /// From an equation of state (no solve; an acoustic Δt limit).
    Explicit,
    /// By solving for constant density (no acoustic Δt limit; walls on the fluid lattice take
    /// part with rows of their own).
    Implicit,
}

/// A pressure solver: the stage that turns the non-pressure accelerations of a step into its
/// velocities.
pub trait PressureSolver: Stage {
    /// Explicit or implicit: every solver says which (nothing is implicit by default).
    fn kind(&self) -> PressureKind;

    /// One line for `unisph check`: the method and its settings.
    fn describe(&self) -> String;

    /// The tolerance of its constant-density solve, as a fraction of ρ₀ (implicit solvers).
    fn density_tolerance(&self) -> Option<Real> {
        None
    }

    /// The mean compression max(ρ/ρ₀ − 1, 0) at which a run stops because the solver's pressure
    /// no longer holds the fluid, if it has one. An explicit state equation can fall that far
    /// behind; the implicit solves report their own error, and their density field reads above
    /// ρ₀ between close walls without being compressed (the periodic channels, about 11 %).
    fn compression_bound(&self) -> Option<Real> {
        None
    }

    /// A stage reads the pressure as a stress and asks for it to `layers` × ρ₀ |g| d (see
    /// [`crate::stage::PipelineBuilder::require_pressure_accuracy`]). Implicit solvers then
    /// tighten their density tolerance each step ([`accurate_density_tolerance`]); an explicit
    /// solver's pressure is its state equation's, and it ignores the request.
    fn require_pressure_accuracy(&mut self, _layers: Real) {}

    /// After the densities: what the step's solves share (factors, pair terms), and the coupled
    /// phases' rows.
    fn prepare(
        &mut self,
        _ctx: &StepContext,
        _p: &Particles,
        _couplings: &mut Couplings,
        _run: &mut StageRun,
    ) {
    }

    /// Before the non-pressure forces, on the current velocities (DFSPH's divergence solve).
    fn correct_divergence(
        &mut self,
        _ctx: &StepContext,
        _p: &mut Particles,
        _couplings: &mut Couplings,
        _run: &mut StageRun,
    ) {
    }

    /// With the step's non-pressure accelerations in `p.a`: the step's velocities in `p.v` and
    /// the pressure that acted in `p.pressure`.
    fn advance(
        &mut self,
        ctx: &StepContext,
        p: &mut Particles,
        couplings: &mut Couplings,
        run: &mut StageRun,
    );
}

/// The implicit solves' bound on Δt from gravity: Δt ≤ λ √(d/|g|), λ = [`GRAVITY_LIMIT`]. Over
/// one step gravity moves a particle |g| Δt²/d spacings unresisted, and the density solve must
/// undo that compression from a linearised prediction: past about 2 % per step a resting box of
/// water blew up (λ = 0.22 at d = 5 mm and at 1 cm; λ = 0.155 settled). Gravity, not the step's
/// largest acceleration: the other forces keep their own limits.
pub fn gravity_limit(ctx: &crate::stage::LimitContext) -> Option<crate::timestep::Limit> {
    (ctx.gravity > 0.0).then(|| crate::timestep::Limit {
        dt: GRAVITY_LIMIT * (ctx.spacing / ctx.gravity).sqrt(),
        reason: "incompressible gravity limit",
    })
}

/// λ of [`gravity_limit`]: |g| Δt²/d ≤ 1.4 %. At d = 2 cm it allows 5.4 ms, above the default
/// largest step, so coarser scenes keep their steps (at 0.1, 4.5 ms there, IISPH's resting column
/// read 2.35 % off hydrostatic, tests/implicit.rs).
pub const GRAVITY_LIMIT: Real = 0.12;

/// The tightest mean density error an accuracy request may ask for: about what f32 density sums
/// resolve.
pub const MIN_DENSITY_ERROR: Real = 1e-6;

/// The density tolerance of an implicit solve whose pressure must be accurate to `layers` ×
/// ρ₀ |g| d (`None`: `tolerance` as the scene gives it). A pressure error δp leaves a compression of
/// about δp Δt² /(ρ₀ d²) after a step, so the error stays below the request when the solve meets
/// layers × |g| Δt²/d: at a small Δt the scene's tolerance lets the pressure, which moves the
/// fluid only through Δt² ∇p, swing by many times the weight of a layer from step to step. Never
/// below [`MIN_DENSITY_ERROR`] nor above `tolerance`; without gravity, `tolerance`.
pub fn accurate_density_tolerance(
    tolerance: Real,
    layers: Option<Real>,
    ctx: &StepContext,
) -> Real {
    let Some(layers) = layers else {
        return tolerance;
    };
    let g = ctx.gravity.length();
    if g <= 0.0 || ctx.spacing <= 0.0 {
        return tolerance;
    }
    (layers * g * ctx.dt * ctx.dt / ctx.spacing)
        .max(MIN_DENSITY_ERROR)
        .min(tolerance)
}

/// What a pressure solver's defaults may depend on.
#[derive(Clone, Copy, Debug)]
pub struct SceneInfo {
    /// Magnitude of the gravitational acceleration |g| (m/s²).
    pub gravity: f64,
    /// Height of the fluid along gravity, one spacing included (m).
    pub fluid_height: f64,
    /// Fastest initial speed (m/s).
    pub max_initial_speed: f64,
}

/// A pressure solver as a scene picks it (`methods.rs` lists them): its declaration, its kind,
/// what its stage reports and shows, and how it is built.
pub struct PressureMethod {
    pub spec: &'static MethodSpec,
    pub kind: PressureKind,
    /// The solves it reports.
    pub reports: &'static [ReportSpec],
    /// The fields its stage can show.
    pub fields: &'static [FieldSpec],
    pub build: Build,
}

/// Build a pressure solver from its checked parameters.
pub type Build = fn(&Args, &SceneInfo) -> Result<Box<dyn PressureSolver>, ParamError>;

/// v += Δt a: the velocity half of symplectic Euler.
pub(crate) fn advance_velocity(p: &mut Particles, dt: Real) {
    use rayon::prelude::*;
    p.v.par_iter_mut()
        .with_min_len(crate::parallel::CHUNK)
        .zip(p.a.par_iter())
        .for_each(|(v, a)| *v += *a * dt);
}

/// Keep `state` (one value per particle, or empty before its first use) with the particles.
pub(crate) fn permute_state<T: Copy + Send + Sync>(state: &mut Vec<T>, perm: &[u32]) {
    if state.len() == perm.len() {
        crate::neighbors::permute(state, perm);
    }
}

/// Keep `state` of the particles with `keep[i]` (nothing while it is empty).
pub(crate) fn retain_state<T: Copy>(state: &mut Vec<T>, keep: &[bool]) {
    if state.len() == keep.len() {
        let mut flags = keep.iter();
        state.retain(|_| *flags.next().unwrap_or(&false));
    }
}

/// The density-solve report every implicit solver makes.
pub const DENSITY_REPORT: ReportSpec = ReportSpec {
    key: "density",
    label: "density solve",
    short: "ρ",
    error: crate::report::ErrorKind::Compression,
};

/// The density solve's own pressure, shown by the implicit solvers.
pub const DENSITY_PRESSURE: FieldSpec = FieldSpec {
    name: "density_pressure",
    unit: "Pa",
    doc: "Pressure of the constant-density solve alone (under DFSPH without the divergence solve's share).",
    kind: FieldKind::Scalar,
    ply_prefix: "",
};

/// The field `name` of an implicit solver whose last density-solve pressure per particle is
/// `pressure` (empty before the first solve: zeros).
pub(crate) fn density_pressure_field(
    name: &str,
    pressure: &[Real],
    p: &Particles,
) -> Option<crate::field::FieldValues> {
    (name == DENSITY_PRESSURE.name).then(|| {
        let mut v = pressure.to_vec();
        v.resize(p.len(), 0.0);
        crate::field::FieldValues::Scalar(v)
    })
}
