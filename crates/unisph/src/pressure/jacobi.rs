//! Relaxed Jacobi on the pressure system, and the constant-density solve both DFSPH and IISPH
//! end their step with (METHODS.md §6.4, §6.5).

use rayon::prelude::*;

use crate::neighbors::NeighborList;
use crate::parallel::CHUNK;
use crate::particles::Particles;
use crate::pressure::coupling::{Couplings, FluidVelocity, FluidView, Solve};
use crate::pressure::krylov::Solver;
use crate::pressure::system::PressureSystem;
use crate::report::SolveReport;
use crate::stage::StepContext;
use crate::{Real, Vec3};

/// The coupled phases that have rows in the current solve (`on`, one flag per phase).
fn active<'a>(
    couplings: &'a mut Couplings,
    on: &'a [bool],
) -> impl Iterator<Item = &'a mut Box<dyn crate::pressure::PressureCoupling>> {
    couplings
        .iter_mut()
        .zip(on)
        .filter(|(_, &on)| on)
        .map(|(c, _)| c)
}

/// Tolerance, iteration bounds and relaxation of one relaxed-Jacobi solve.
#[derive(Clone, Copy, Debug)]
pub struct JacobiSettings {
    pub tolerance: Real,
    pub min_iterations: u32,
    pub max_iterations: u32,
    pub omega: Real,
    /// Raise pressure only where the fluid is compressed (q ← q − ω min(r, 0)/|L_ii|), as
    /// SPlisHSPlasH's DFSPH does, instead of the two-sided relaxed update clamped at zero.
    pub one_sided: bool,
    /// Under CG, end with the relaxed Jacobi sweep of `krylov.rs` (the density solves).
    pub closing_sweep: bool,
    /// Under CG, scale the warm start back to the minimum of the objective along it when that
    /// lies below 1 (the divergence solve, whose objective is the kinetic energy it adds).
    pub scaled_warm_start: bool,
}

/// Where the constant-density source counts compression only.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CompressionOnly {
    Nowhere,
    /// At particles with fewer neighbours (dynamic + boundary) than this: the free surface.
    Deficient(u32),
    Everywhere,
}

/// How a solver runs its constant-density solve (see [`correct_density`]).
#[derive(Clone, Copy, Debug)]
pub struct DensitySolve {
    pub jacobi: JacobiSettings,
    /// Warm start: this fraction of the last step's pressure.
    pub warm: Real,
    /// Only rows whose source is a compression start from the last pressure.
    pub warm_compressed_only: bool,
    pub compression_only: CompressionOnly,
    /// Which iteration solves it.
    pub solver: Solver,
}

impl PressureSystem {
    /// Relaxed Jacobi on L q = s (`self.source`), q ≥ 0 (pressure clamped at zero: free surfaces),
    /// with the coupled phases that began this solve.
    ///
    /// Each iteration evaluates G q, then the residual r = s − D(G q) = 1 − ρ̃_final. The error of a
    /// material is the mean over its particles of max(−r, 0), compression only (SPlisHSPlasH's
    /// measure); each coupled phase is a group of its own. Expansion under too high a pressure is
    /// not counted, so a warm start must not overshoot: callers start from half the last pressure
    /// (see `dfsph.rs`). The loop stops as soon as every group is within tolerance after at least
    /// `min_iterations` updates, so the error reported is exactly that of the q returned, and
    /// `self.accel` holds G q for it.
    pub fn solve(
        &mut self,
        ctx: &StepContext,
        material: &[u16],
        q: &mut [Real],
        js: JacobiSettings,
        couplings: &mut Couplings,
    ) -> SolveReport {
        let (ff, fb, material_count) = (ctx.neighbors, ctx.boundary_neighbors, ctx.materials.len());
        let mut counts = vec![0usize; material_count];
        for &m in material {
            counts[m as usize] += 1;
        }
        let mut next = std::mem::take(&mut self.next);
        next.resize(q.len(), 0.0);
        let mut iterations = 0;
        loop {
            self.gradient(ff, fb, q);
            let fluid = FluidView {
                x: &self.x,
                v: FluidVelocity::Solver(&self.accel),
                periodic: &self.periodic,
            };
            for c in active(couplings, &self.coupled) {
                c.respond(&fluid, q, &mut self.boundary);
            }
            let mut error = self.sweep(ff, material, &counts, q, &mut next, js);
            for c in active(couplings, &self.coupled) {
                error = error.max(c.update(&fluid, &js));
            }
            let converged = error <= js.tolerance;
            if (converged && iterations >= js.min_iterations) || iterations >= js.max_iterations {
                self.next = next;
                self.iterations = iterations;
                return SolveReport {
                    iterations,
                    error,
                    converged,
                };
            }
            q.copy_from_slice(&next);
            for c in active(couplings, &self.coupled) {
                c.accept(&mut self.boundary);
            }
            iterations += 1;
        }
    }

    /// Solve with `solver`: CG where every coupled phase has linear rows, relaxed Jacobi
    /// otherwise (and when asked for).
    pub fn solve_with(
        &mut self,
        solver: Solver,
        ctx: &StepContext,
        material: &[u16],
        q: &mut [Real],
        js: JacobiSettings,
        couplings: &mut Couplings,
    ) -> SolveReport {
        if solver == Solver::Cg && self.krylov_possible(couplings) {
            self.solve_cg(ctx, material, q, js, couplings)
        } else {
            self.solve(ctx, material, q, js, couplings)
        }
    }

    /// Residual, Jacobi update into `next` and per-chunk error sums in one pass; the largest
    /// mean error over the materials.
    fn sweep(
        &self,
        ff: &NeighborList,
        material: &[u16],
        counts: &[usize],
        q: &[Real],
        next: &mut [Real],
        js: JacobiSettings,
    ) -> Real {
        let material_count = counts.len();
        let chunk_errors: Vec<Vec<f64>> = next
            .par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, out)| {
                let mut err = vec![0.0f64; material_count];
                for (o, i) in out.iter_mut().zip(c * CHUNK..) {
                    let r = self.source[i] - self.divergence_of(ff, &self.accel, i);
                    err[material[i] as usize] += (-r).max(0.0) as f64;
                    let step = if js.one_sided { r.min(0.0) } else { r };
                    *o = (q[i] - js.omega * step * self.inv_diag[i]).max(0.0);
                }
                err
            })
            .collect();
        let mut totals = vec![0.0f64; material_count];
        for e in &chunk_errors {
            for (t, v) in totals.iter_mut().zip(e) {
                *t += v;
            }
        }
        totals
            .iter()
            .zip(counts)
            .filter(|(_, &c)| c > 0)
            .map(|(t, &c)| (t / c as f64) as Real)
            .fold(0.0, Real::max)
    }

    /// Let the coupled phases that take part in `solve` begin it; the boundary unknowns act on
    /// the fluid while any of them has rows.
    pub(crate) fn begin_coupled(
        &mut self,
        solve: Solve,
        v: &[Vec3],
        dt: Real,
        warm: Real,
        couplings: &mut Couplings,
    ) {
        let fluid = FluidView {
            x: &self.x,
            v: FluidVelocity::Particles(v),
            periodic: &self.periodic,
        };
        self.coupled.clear();
        let mut any = false;
        for c in couplings.iter_mut() {
            let on = c.begin(solve, &fluid, dt, warm, &mut self.boundary);
            self.coupled.push(on);
            any |= on;
        }
        self.boundary.active = any;
    }

    /// End the coupled phases' part in the solve; those that want them get the fluid's forces
    /// on the boundary samples (`q` the fluid's solution, `scale` its units, see
    /// `boundary_reaction`).
    pub(crate) fn end_coupled(
        &mut self,
        ctx: &StepContext,
        mass: &[Real],
        q: &[Real],
        scale: Real,
        couplings: &mut Couplings,
    ) {
        if couplings.iter().any(|c| c.takes_forces()) {
            let mut forces = Vec::new();
            self.boundary_reaction(ctx.boundary_neighbors, mass, q, scale, &mut forces);
            for c in couplings.iter_mut().filter(|c| c.takes_forces()) {
                c.receive(&forces, ctx.boundary_neighbors);
            }
        }
        for (c, &on) in couplings.iter_mut().zip(&self.coupled) {
            if on {
                c.end(ctx.dt, self.iterations, &mut self.boundary);
            }
        }
        self.coupled.clear();
        self.boundary.active = false;
        self.boundary.moving = false;
    }
}

/// The most compression 1 − ρ̃ that one step's density solve removes: Δt/τ with τ = √(d/|g|),
/// the time scale of a particle falling through its spacing (unbounded without gravity).
/// Removing a compression ε creates a velocity of about ε d/Δt, so it stays below about √(|g| d)
/// however small the step: a compression the solve cannot undo (water pinned between a wall and
/// a heavy body) is not pushed out at d/Δt. At the gravity limit's step
/// (`pressure::gravity_limit`) the bound is 12 %, far above what a step leaves.
fn compression_per_step(ctx: &StepContext) -> Real {
    let g = ctx.gravity.length();
    if g > 0.0 {
        ctx.dt * (g / ctx.spacing).sqrt()
    } else {
        Real::INFINITY
    }
}

/// The constant-density solve both DFSPH and IISPH end with. On entry `p.v` holds the predicted
/// velocities v* = v + Δt a_nonpressure; on return the pressure-corrected ones. Source
/// s_i = 1 − ρ̃_i − Δt D_i(v*) (METHODS' ρ̃*), unknown q = p Δt². The warm start is `how.warm` × the
/// last step's pressure p (`pressure`, which returns this step's), not its q: a fluid at rest
/// needs the same p at any Δt, while q = p Δt² would be off by (Δt_new/Δt_old)² whenever the step
/// size changes. Where `compression_only` applies, the source is min(s_i, 0): a particle below
/// rest density does not lend its deficit to its neighbours (see `dfsph.rs`, `iisph.rs`). With
/// `warm_compressed_only` only the rows whose source is a compression start from the last
/// pressure, the others from zero. Coupled phases take part, from `warm` × their last pressure.
/// Under the CG solver (`krylov.rs`) every row starts from `krylov::WARM` × the last pressure
/// instead, and the source counts compression only at the free surface.
pub fn correct_density(
    sys: &mut PressureSystem,
    ctx: &StepContext,
    p: &mut Particles,
    pressure: &mut [Real],
    couplings: &mut Couplings,
    how: DensitySolve,
) -> SolveReport {
    let dt = ctx.dt;
    let (density, rest_density) = (&p.density, &p.rest_density);
    // CG starts every row from `krylov::WARM` × the last pressure: its stopping test counts
    // over-pressure too (`krylov.rs`), so an overshooting warm start is worked off, not passed.
    let cg = how.solver == Solver::Cg && sys.krylov_possible(couplings);
    // Under CG the source counts compression only at the free surface, whatever the solver
    // asks: with IISPH's clamp everywhere, the complementarity test held the under-dense
    // surface layers of a resting column apart (layer 2 at 1.24 ρ₀g(H − y)).
    let compression_only = match cg {
        true => CompressionOnly::Deficient(crate::pressure::krylov::SURFACE_NEIGHBORS),
        false => how.compression_only,
    };
    let (warm, compressed_only) = match cg {
        true if how.warm > 0.0 => (crate::pressure::krylov::WARM, false),
        _ => (how.warm, how.warm_compressed_only),
    };
    // The coupled phases begin first: moving samples' velocities enter the fluid's source.
    sys.begin_coupled(Solve::Density, &p.v, dt, warm, couplings);
    let counts = std::mem::take(&mut sys.neighbor_count);
    let most = compression_per_step(ctx);
    sys.set_source(ctx.neighbors, &p.v, |i, d| {
        let s = (1.0 - density[i] / rest_density[i]).max(-most) - dt * d;
        let clamp = match compression_only {
            CompressionOnly::Nowhere => false,
            CompressionOnly::Deficient(min) => counts[i] < min,
            CompressionOnly::Everywhere => true,
        };
        if clamp {
            s.min(0.0)
        } else {
            s
        }
    });
    sys.neighbor_count = counts;
    let mut q = std::mem::take(&mut sys.unknown);
    sys.warm_start(pressure, warm * dt * dt, &mut q);
    if compressed_only {
        q.par_iter_mut()
            .with_min_len(CHUNK)
            .zip(sys.source.par_iter())
            .for_each(|(q, &s)| {
                if s >= 0.0 {
                    *q = 0.0;
                }
            });
    }
    let report = sys.solve_with(how.solver, ctx, &p.material, &mut q, how.jacobi, couplings);
    let inv_dt = 1.0 / dt;
    let inv_dt2 = inv_dt * inv_dt;
    sys.end_coupled(ctx, &p.mass, &q, inv_dt2, couplings);
    p.v.par_iter_mut()
        .with_min_len(CHUNK)
        .zip(sys.accel.par_iter())
        .for_each(|(v, a)| *v += Vec3::from(*a * inv_dt));
    pressure
        .par_iter_mut()
        .with_min_len(CHUNK)
        .zip(q.par_iter())
        .for_each(|(pr, &q)| *pr = q * inv_dt2);
    p.pressure.copy_from_slice(pressure);
    sys.unknown = q;
    report
}
