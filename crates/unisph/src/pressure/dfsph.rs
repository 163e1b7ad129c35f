//! Bender & Koschier 2015/2017, "Divergence-free smoothed particle hydrodynamics": a
//! divergence-free solve on the current velocities at the start of the step and a constant-density
//! solve on the predicted ones, both relaxed Jacobi with the factor α_i as preconditioner
//! (METHODS.md §6.5). The shared operator is in `system.rs`, the Jacobi driver in `jacobi.rs`.

use rayon::prelude::*;

use crate::parallel::CHUNK;
use crate::params::{Args, MethodSpec, Param, ParamError, Range};
use crate::particles::Particles;
use crate::pressure::coupling::Solve;
use crate::pressure::jacobi::{correct_density, CompressionOnly, DensitySolve, JacobiSettings};
use crate::pressure::krylov::Solver;
use crate::pressure::{
    accurate_density_tolerance, advance_velocity, density_pressure_field, permute_state,
    retain_state, Couplings, PressureKind, PressureMethod, PressureSolver, PressureSystem,
    SceneInfo, DENSITY_PRESSURE, DENSITY_REPORT,
};
use crate::report::{ErrorKind, ReportSpec};
use crate::stage::{Stage, StageRun, StepContext};
use crate::{Real, Vec3};

/// The parameters, as scenes give them.
const PARAMS: &[Param] = &[
    crate::pressure::krylov::SOLVER_PARAM,
    Param::real(
        "max_density_error",
        "%",
        Range::PERCENT,
        "Largest mean compression after the density solve, in percent of the rest density (SPlisHSPlasH `maxError`). Every material must meet it.",
    )
    .default(0.01),
    Param::real(
        "max_divergence_error",
        "%/s",
        Range::POSITIVE,
        "Largest mean compression rate after the divergence solve, in percent of the rest density per second. 100 %/s equals SPlisHSPlasH's default `maxErrorV` = 0.1 % per step at Δt = 1 ms.",
    )
    .default(100.0),
    Param::count("min_iterations", 2, 0, "Fewest Jacobi iterations of the density solve."),
    Param::count("max_iterations", 100, 0, "Most Jacobi iterations of the density solve."),
    Param::count("divergence_min_iterations", 1, 0, "Fewest iterations of the divergence solve."),
    Param::count("divergence_max_iterations", 100, 0, "Most iterations of the divergence solve."),
    Param::flag("divergence_solve", true, "Run the divergence-free solve."),
    Param::flag("warm_start", true, "Start each solve from the last step's solution."),
    Param::real(
        "omega",
        "1",
        Range::open_closed(0.0, 1.5),
        "Relaxation ω of the one-sided Jacobi update. 1 as in SPlisHSPlasH; above 1 converges in fewer iterations but leaves the fluid slightly over-pressured (livelier).",
    )
    .default(1.0),
];

pub const SPEC: MethodSpec = MethodSpec {
    name: "dfsph",
    doc: "Divergence-free SPH (Bender & Koschier 2015/2017): a divergence-free and a constant-density solve per step.",
    params: PARAMS,
};

/// The divergence solve's report.
pub const DIVERGENCE_REPORT: ReportSpec = ReportSpec {
    key: "divergence",
    label: "divergence solve",
    short: "div",
    error: ErrorKind::CompressionRate,
};

const REPORTS: &[ReportSpec] = &[DENSITY_REPORT, DIVERGENCE_REPORT];

/// The registration of DFSPH.
pub const METHOD: PressureMethod = PressureMethod {
    spec: &SPEC,
    kind: PressureKind::Implicit,
    reports: REPORTS,
    fields: &[DENSITY_PRESSURE],
    build,
};

fn build(a: &Args, _: &SceneInfo) -> Result<Box<dyn PressureSolver>, ParamError> {
    let (min, max) = a.iterations("min_iterations", "max_iterations")?;
    let (dmin, dmax) = a.iterations("divergence_min_iterations", "divergence_max_iterations")?;
    Ok(Box::new(Dfsph {
        max_density_error: (0.01 * a.real("max_density_error")) as Real,
        max_divergence_error: 0.01 * a.real("max_divergence_error") as Real,
        min_iterations: min,
        max_iterations: max,
        divergence_min_iterations: dmin,
        divergence_max_iterations: dmax,
        divergence_solve: a.flag("divergence_solve"),
        warm_start: a.flag("warm_start"),
        omega: a.real("omega") as Real,
        solver: Solver::from_name(a.choice("solver")).unwrap_or_default(),
        ..Dfsph::default()
    }))
}

#[derive(Clone)]
pub struct Dfsph {
    /// Largest mean compression after the density solve, as a fraction of ρ₀ (1e-4 = 0.01 %).
    pub max_density_error: Real,
    /// Largest mean compression rate after the divergence solve, as a fraction of ρ₀ per second.
    pub max_divergence_error: Real,
    pub min_iterations: u32,
    pub max_iterations: u32,
    pub divergence_min_iterations: u32,
    pub divergence_max_iterations: u32,
    /// Run the divergence-free solve (off: the constant-density solve alone).
    pub divergence_solve: bool,
    /// Start each solve from the last step's solution (in Δt-free units).
    pub warm_start: bool,
    /// Relaxation of the one-sided Jacobi update (1 as in SPlisHSPlasH).
    pub omega: Real,
    /// Which iteration solves the pressure system.
    pub solver: Solver,
    /// A stage's request for the pressure's accuracy, in layers' weights
    /// ([`crate::pressure::accurate_density_tolerance`]).
    pub pressure_accuracy: Option<Real>,
    sys: PressureSystem,
    /// Last density-solve pressure per particle (Pa), the warm start of the next.
    density_warm_start: Vec<Real>,
    /// Last divergence-solve pressure times Δt per particle (Pa s).
    divergence_warm_start: Vec<Real>,
}

impl Default for Dfsph {
    fn default() -> Self {
        Self {
            max_density_error: 1e-4,
            max_divergence_error: 1.0,
            min_iterations: 2,
            max_iterations: 100,
            divergence_min_iterations: 1,
            divergence_max_iterations: 100,
            divergence_solve: true,
            warm_start: true,
            omega: DEFAULT_OMEGA,
            solver: Solver::default(),
            pressure_accuracy: None,
            sys: PressureSystem::default(),
            density_warm_start: Vec::new(),
            divergence_warm_start: Vec::new(),
        }
    }
}

/// Default relaxation of the one-sided Jacobi updates. SPlisHSPlasH's DFSPH (TimeStepDFSPH.cpp, 2.x)
/// raises κ by the full compression residual times α_i and never lowers it within a solve; its
/// relaxed, clamped variant (ω = ½, METHODS.md §6.5) is commented out there. Raising only is
/// stable at ω = 1 (the two-sided update diverges above ω ≈ 0.65 here) and converges in a
/// fraction of the iterations. Over-relaxing trades accuracy for speed: on the 57 660-particle
/// dam break ω = 1.3 needs 25.6 iterations per step instead of 45.7 (first 0.3 s), but a resting
/// column keeps 1.7× the kinetic noise, and at ω = 1.6 the dam-break front runs 20 % ahead.
pub const DEFAULT_OMEGA: Real = 1.0;
/// Particles with fewer neighbours (dynamic + boundary) take no part in the divergence solve:
/// deficient surface neighbourhoods otherwise "explode" (METHODS.md §6.5, 3D value).
pub(crate) const MIN_DIVERGENCE_NEIGHBORS: u32 = 20;
/// Warm-start weights. SPlisHSPlasH restarts the density solve from the full last solution and
/// the divergence solve from half of it. With the full last pressure, a water column at rest
/// (tests/implicit.rs) kept bouncing: the error counts compression only, so an overshooting warm
/// start passes after the minimum iterations and pushes the fluid apart; its kinetic energy grew
/// to 3 % of its potential energy within 1.5 s. From half the last pressure (Ihmsen 2014's IISPH
/// choice) the same column comes to rest.
const WARM_DENSITY: Real = 0.5;
const WARM_DIVERGENCE: Real = 0.5;

impl Stage for Dfsph {
    fn name(&self) -> &'static str {
        "dfsph"
    }

    fn time_step_limit(&self, ctx: &crate::stage::LimitContext) -> Option<crate::timestep::Limit> {
        crate::pressure::gravity_limit(ctx)
    }

    fn state(
        &mut self,
        s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        s.value("density_warm_start", &mut self.density_warm_start)?;
        s.value("divergence_warm_start", &mut self.divergence_warm_start)
    }

    fn permute(&mut self, perm: &[u32], _: &Particles) {
        permute_state(&mut self.density_warm_start, perm);
        permute_state(&mut self.divergence_warm_start, perm);
    }

    fn retain(&mut self, keep: &[bool], _: &Particles) {
        retain_state(&mut self.density_warm_start, keep);
        retain_state(&mut self.divergence_warm_start, keep);
    }

    fn estimated_bytes(&self, p: &Particles, sizes: &crate::stage::Sizes) -> usize {
        // The system, and two warm starts.
        PressureSystem::estimated_bytes(sizes, self.solver == Solver::Cg)
            + p.len() * 2 * std::mem::size_of::<Real>()
    }

    fn reports(&self) -> &'static [ReportSpec] {
        REPORTS
    }

    fn fields(&self) -> &'static [crate::field::FieldSpec] {
        &[DENSITY_PRESSURE]
    }

    fn field(&self, name: &str, p: &Particles) -> Option<crate::field::FieldValues> {
        density_pressure_field(name, &self.density_warm_start, p)
    }
}

impl PressureSolver for Dfsph {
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
            "dfsph ({}, density error ≤ {} %, divergence error ≤ {} %/s, {}–{} iterations)",
            self.solver.name(),
            100.0 * self.max_density_error,
            100.0 * self.max_divergence_error,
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
        self.density_warm_start.resize(p.len(), 0.0);
        self.divergence_warm_start.resize(p.len(), 0.0);
        let sys = &mut self.sys;
        run.profile
            .time("pressure/factors", || sys.build(ctx, p, couplings));
    }

    fn correct_divergence(
        &mut self,
        ctx: &StepContext,
        p: &mut Particles,
        couplings: &mut Couplings,
        run: &mut StageRun,
    ) {
        if self.divergence_solve {
            let report = run.profile.time("pressure/divergence solve", || {
                self.divergence(ctx, p, couplings)
            });
            run.stats.add(&DIVERGENCE_REPORT, report);
        }
    }

    fn advance(
        &mut self,
        ctx: &StepContext,
        p: &mut Particles,
        couplings: &mut Couplings,
        run: &mut StageRun,
    ) {
        run.profile
            .time("integrate", || advance_velocity(p, ctx.dt));
        let report = run
            .profile
            .time("pressure/density solve", || self.density(ctx, p, couplings));
        run.stats.add(&DENSITY_REPORT, report);
    }
}

impl Dfsph {
    /// Make the current velocities divergence-free where the fluid would compress: L q = −D(v)
    /// with q ≥ 0 under CG (compressing rows stopped, expanding ones left to expand), L q =
    /// −max(D(v), 0) under Jacobi; q = p Δt, Δv = G(q).
    fn divergence(
        &mut self,
        ctx: &StepContext,
        p: &mut Particles,
        couplings: &mut Couplings,
    ) -> crate::report::SolveReport {
        let sys = &mut self.sys;
        let warm = if self.warm_start {
            WARM_DIVERGENCE
        } else {
            0.0
        };
        // Phases that take part (moving bodies) begin first: their velocities enter the source.
        sys.begin_coupled(Solve::Divergence, &p.v, ctx.dt, warm, couplings);
        let cg = self.solver == Solver::Cg && sys.krylov_possible(couplings);
        let count = std::mem::take(&mut sys.neighbor_count);
        sys.set_source(ctx.neighbors, &p.v, |i, d| {
            if count[i] < MIN_DIVERGENCE_NEIGHBORS {
                0.0
            } else if cg {
                // Both signs: with q ≥ 0 the solve's objective is then the kinetic energy the
                // pressure adds, ½|G q|²_M + ⟨v, G q⟩_M = ½⟨q, −L q⟩_V − ⟨D v, q⟩_V (D = −Gᵀ
                // in these inner products), and its solution the inelastic projection of the
                // velocities onto those that compress nowhere, which adds no energy (the CG
                // iterate starts at or below zero, `Krylov::scale_warm_start`; its projected
                // steps are not guaranteed to descend, so `tests/pressure_solver.rs` checks it).
                // Counting compression alone, rows that expand gave their neighbours' pressure
                // no credit, so the pressure pushed apart what was already parting: a
                // chequerboard of velocities in a closed periodic box grew from 1 to 3.6 cm/s in
                // eight steps (now it decays to 0.5 cm/s and stays).
                -d
            } else {
                // The paper's Jacobi solve counts compression only (SPlisHSPlasH's clamp).
                -d.max(0.0)
            }
        });
        sys.neighbor_count = count;
        // The buffers trade places: last step's solution is read, the new one written into the
        // system's spare vector, and the old one becomes the spare.
        let previous = std::mem::take(&mut self.divergence_warm_start);
        let mut q = std::mem::take(&mut sys.unknown);
        sys.warm_start(&previous, warm, &mut q);
        if cg {
            // Rows left out by their deficient neighbourhoods stay out: a warm start there would
            // make them free rows of the CG solve (`krylov.rs`).
            let count = &sys.neighbor_count;
            q.par_iter_mut()
                .with_min_len(CHUNK)
                .zip(count.par_iter())
                .for_each(|(q, &c)| {
                    if c < MIN_DIVERGENCE_NEIGHBORS {
                        *q = 0.0;
                    }
                });
        }
        let js = JacobiSettings {
            tolerance: self.max_divergence_error,
            min_iterations: self.divergence_min_iterations,
            max_iterations: self.divergence_max_iterations,
            omega: self.omega,
            one_sided: true,
            // The divergence solve goes without: its error only sets how much of the density
            // solve's work is done ahead, and the resting tests did not move with it.
            closing_sweep: false,
            scaled_warm_start: true,
        };
        let report = sys.solve_with(self.solver, ctx, &p.material, &mut q, js, couplings);
        sys.end_coupled(ctx, &p.mass, &q, 1.0, couplings);
        p.v.par_iter_mut()
            .with_min_len(CHUNK)
            .zip(sys.accel.par_iter())
            .for_each(|(v, a)| *v += Vec3::from(*a));
        self.divergence_warm_start = q;
        sys.unknown = previous;
        report
    }

    /// The constant-density solve on the predicted velocities in `p.v`.
    fn density(
        &mut self,
        ctx: &StepContext,
        p: &mut Particles,
        couplings: &mut Couplings,
    ) -> crate::report::SolveReport {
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
                one_sided: true,
                closing_sweep: true,
                // The density solve's objective is not an energy, and a column at rest read
                // low with its warm start scaled (IISPH's 2.3 % from ρ₀ g (H − y) against its
                // bound of 2 %): see `krylov::WARM`.
                scaled_warm_start: false,
            },
            warm: if self.warm_start { WARM_DENSITY } else { 0.0 },
            // Every row warm-started: starting only the compressed ones (SPlisHSPlasH's rule, as
            // IISPH does) left the resting column 4-6 % below hydrostatic in every layer.
            warm_compressed_only: false,
            // Compression only at the free surface (the particles the divergence solve leaves
            // out for their deficient neighbourhoods): the surface layer then does not sink into
            // the layer below until it reads ρ₀, and the third layer of a resting column reads
            // 2.5 % below ρ₀ g (H − y) instead of 3.9 %. Everywhere, with the one-sided update,
            // the column lost its interior (layers at 0.8 ρ₀, kinetic energy ×10).
            solver: self.solver,
            compression_only: CompressionOnly::Deficient(MIN_DIVERGENCE_NEIGHBORS),
        };
        let report = correct_density(
            &mut self.sys,
            ctx,
            p,
            &mut self.density_warm_start,
            couplings,
            how,
        );
        // The pressure that acted over the step is both solves' together: the divergence solve
        // changed the velocities by G(q) at the start of the step, the same change as a pressure
        // q/Δt over it. A column at rest shares its weight between the two; the density solve's
        // pressure alone read 1 % low in the third layer under the surface (issue #3).
        if self.divergence_solve {
            let inv_dt = 1.0 / ctx.dt;
            p.pressure
                .par_iter_mut()
                .with_min_len(CHUNK)
                .zip(self.divergence_warm_start.par_iter())
                .for_each(|(pr, &q)| *pr += q * inv_dt);
        }
        report
    }
}
