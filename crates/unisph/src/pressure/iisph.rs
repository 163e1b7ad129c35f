//! Ihmsen et al. 2014, "Implicit incompressible SPH": one pressure Poisson solve per step on the
//! predicted advection, relaxed Jacobi with ω = ½ and the diagonal a_ii (METHODS.md §6.4).
//!
//! Ihmsen's Σ_j a_ij p_j, evaluated through d_ii and Σ_j d_ij p_j, is the product L p of the
//! operator in `system.rs` (with the volume-form weights for several rest densities); its a_ii is
//! L_ii. We evaluate the product as two gathers over the cached pair gradients instead of the
//! paper's per-particle displacement sums, which give the same numbers with one more pass.

use crate::params::{Args, MethodSpec, Param, ParamError, Range};
use crate::particles::Particles;
use crate::pressure::jacobi::{correct_density, CompressionOnly, DensitySolve, JacobiSettings};
use crate::pressure::krylov::Solver;
use crate::pressure::{
    accurate_density_tolerance, advance_velocity, density_pressure_field, permute_state,
    retain_state, Couplings, PressureKind, PressureMethod, PressureSolver, PressureSystem,
    SceneInfo, DENSITY_PRESSURE, DENSITY_REPORT,
};
use crate::report::ReportSpec;
use crate::stage::{Stage, StageRun, StepContext};
use crate::Real;

const PARAMS: &[Param] = &[
    crate::pressure::krylov::SOLVER_PARAM,
    Param::real(
        "max_density_error",
        "%",
        Range::PERCENT,
        "Largest mean compression, in percent of the rest density. Every material must meet it.",
    )
    .default(0.01),
    Param::count("min_iterations", 2, 0, "Fewest relaxed-Jacobi iterations."),
    Param::count("max_iterations", 100, 0, "Most relaxed-Jacobi iterations."),
    Param::real(
        "omega",
        "1",
        Range::open_closed(0.0, 1.0),
        "Relaxation ω of the Jacobi update (0.5 in the paper).",
    )
    .default(0.5),
    Param::flag(
        "warm_start",
        true,
        "Start from half of the last step's pressure, as in the paper.",
    ),
];

pub const SPEC: MethodSpec = MethodSpec {
    name: "iisph",
    doc: "Implicit incompressible SPH (Ihmsen et al. 2014), relaxed Jacobi.",
    params: PARAMS,
};

const REPORTS: &[ReportSpec] = &[DENSITY_REPORT];

/// The registration of IISPH.
pub const METHOD: PressureMethod = PressureMethod {
    spec: &SPEC,
    kind: PressureKind::Implicit,
    reports: REPORTS,
    fields: &[DENSITY_PRESSURE],
    build,
};

fn build(a: &Args, _: &SceneInfo) -> Result<Box<dyn PressureSolver>, ParamError> {
    let (min, max) = a.iterations("min_iterations", "max_iterations")?;
    Ok(Box::new(Iisph {
        max_density_error: (0.01 * a.real("max_density_error")) as Real,
        min_iterations: min,
        max_iterations: max,
        omega: a.real("omega") as Real,
        solver: Solver::from_name(a.choice("solver")).unwrap_or_default(),
        warm_start: a.flag("warm_start"),
        ..Iisph::default()
    }))
}

#[derive(Clone)]
pub struct Iisph {
    /// Largest mean compression, as a fraction of ρ₀ (1e-4 = 0.01 %).
    pub max_density_error: Real,
    pub min_iterations: u32,
    pub max_iterations: u32,
    /// Relaxation ω of the Jacobi update (½ in the paper).
    pub omega: Real,
    /// Start from ½ of the last step's pressure (Δt-free units) as in the paper, where the
    /// prediction compresses.
    pub warm_start: bool,
    /// Which iteration solves the pressure system.
    pub solver: Solver,
    /// A stage's request for the pressure's accuracy, in layers' weights
    /// ([`crate::pressure::accurate_density_tolerance`]).
    pub pressure_accuracy: Option<Real>,
    sys: PressureSystem,
    /// Last pressure per particle (Pa), the warm start of the next solve.
    warm_pressure: Vec<Real>,
}

impl Default for Iisph {
    fn default() -> Self {
        Self {
            max_density_error: 1e-4,
            min_iterations: 2,
            max_iterations: 100,
            omega: 0.5,
            warm_start: true,
            solver: Solver::default(),
            pressure_accuracy: None,
            sys: PressureSystem::default(),
            warm_pressure: Vec::new(),
        }
    }
}

impl Stage for Iisph {
    fn name(&self) -> &'static str {
        "iisph"
    }

    fn time_step_limit(&self, ctx: &crate::stage::LimitContext) -> Option<crate::timestep::Limit> {
        crate::pressure::gravity_limit(ctx)
    }

    fn state(
        &mut self,
        s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        s.value("warm_pressure", &mut self.warm_pressure)
    }

    fn permute(&mut self, perm: &[u32], _: &Particles) {
        permute_state(&mut self.warm_pressure, perm);
    }

    fn retain(&mut self, keep: &[bool], _: &Particles) {
        retain_state(&mut self.warm_pressure, keep);
    }

    fn estimated_bytes(&self, p: &Particles, sizes: &crate::stage::Sizes) -> usize {
        PressureSystem::estimated_bytes(sizes, self.solver == Solver::Cg)
            + p.len() * std::mem::size_of::<Real>()
    }

    fn reports(&self) -> &'static [ReportSpec] {
        REPORTS
    }

    fn fields(&self) -> &'static [crate::field::FieldSpec] {
        &[DENSITY_PRESSURE]
    }

    fn field(&self, name: &str, p: &Particles) -> Option<crate::field::FieldValues> {
        density_pressure_field(name, &self.warm_pressure, p)
    }
}

impl PressureSolver for Iisph {
    fn kind(&self) -> PressureKind {
        PressureKind::Implicit
    }

    fn density_tolerance(&self) -> Option<Real> {
        Some(self.max_density_error)
    }

    fn require_pressure_accuracy(&mut self, layers: Real) {
        self.pressure_accuracy = Some(layers);
    }

    fn describe(&self) -> String {
        format!(
            "iisph ({}, density error ≤ {} %, ω = {}, {}–{} iterations)",
            self.solver.name(),
            100.0 * self.max_density_error,
            self.omega,
            self.min_iterations,
            self.max_iterations
        )
    }

    fn prepare(
        &mut self,
        ctx: &StepContext,
        p: &Particles,
        couplings: &mut Couplings,
        run: &mut StageRun,
    ) {
        self.warm_pressure.resize(p.len(), 0.0);
        let sys = &mut self.sys;
        run.profile
            .time("pressure/factors", || sys.build(ctx, p, couplings));
    }

    /// Solve for pressure on the predicted velocities and correct them.
    fn advance(
        &mut self,
        ctx: &StepContext,
        p: &mut Particles,
        couplings: &mut Couplings,
        run: &mut StageRun,
    ) {
        run.profile
            .time("integrate", || advance_velocity(p, ctx.dt));
        let how = DensitySolve {
            jacobi: JacobiSettings {
                tolerance: accurate_density_tolerance(
                    self.max_density_error,
                    self.pressure_accuracy,
                    ctx,
                ),
                min_iterations: self.min_iterations,
                max_iterations: self.max_iterations,
                omega: self.omega,
                one_sided: false,
                closing_sweep: true,
                scaled_warm_start: false,
            },
            warm: if self.warm_start { 0.5 } else { 0.0 },
            // Only rows that the prediction compresses start from the last pressure (the others
            // from zero), as SPlisHSPlasH's warm start: a row whose clamped source says "not
            // compressed" then brings no stale pressure into the solve. Resting column:
            // worst layer 0.82 % instead of 1.24 %; dam-break front 8.9 % instead of 9.1 %.
            warm_compressed_only: true,
            // Source 1 − ρ̃* for compression only (METHODS.md §6.4): a particle below rest
            // density does not lend its deficit. With the full source the third layer under the
            // free surface of a resting column read 5 % below ρ₀ g (H − y) (the surface layer
            // compresses into the deficit below it), with compression only 2.5 % above; at the
            // surface particles alone (as DFSPH) 2.7 % below.
            solver: self.solver,
            compression_only: CompressionOnly::Everywhere,
        };
        let (sys, warm) = (&mut self.sys, &mut self.warm_pressure);
        let report = run.profile.time("pressure/density solve", || {
            correct_density(sys, ctx, p, warm, couplings, how)
        });
        run.stats.add(&DENSITY_REPORT, report);
    }
}
