//! Projected conjugate gradients on the pressure system (issue #19): `solver: "cg"`, the default
//! of DFSPH's two solves and of IISPH, beside relaxed Jacobi (`jacobi.rs`, the papers' solver).
//!
//! The operator of `system.rs` is L = D G with G = −M⁻¹ Jᵀ V and D = J, J the Jacobian of the
//! constraints ρ̃ (fluid rows and the rows of coupled phases alike), M the masses and V the rest
//! volumes: −L = J M⁻¹ Jᵀ V is self-adjoint and positive in the volume-weighted inner product
//! ⟨x, y⟩_V = Σ_i V_i x_i y_i (tested below), so the constant-density solve with p ≥ 0 is the
//! convex quadratic programme min ½⟨x, −L x⟩_V − ⟨−s, x⟩_V over x ≥ 0, whose gradient
//! g = s − L x is the Jacobi solver's residual (g < 0: compression). Relaxed Jacobi needs a
//! number of sweeps that grows with the square of the particles across the fluid; CG with the
//! same diagonal preconditioner a number that grows with their count.
//!
//! The iteration: CG steps on the free rows (q > 0) in the V inner product, each step projected
//! onto q ≥ 0 (rows it would push below zero are clamped and leave the free set), the gradient
//! recurred without the clamps and evaluated afresh before the solve may stop; when the rows at
//! the bound that are compressed outweigh the free gradient (Γ = 1), a steepest-descent step
//! lets them in and CG restarts (the proportioning step of Dostál & Schöberl 2005's MPRGP). The
//! solve stops when the Jacobi solver's error, the mean compression max(−g, 0) per material and
//! per coupled phase, is within [`TOLERANCE_SHARE`] of the tolerance, and so is the mean
//! over-pressure max(g, 0) over rows with q > 0: the solution is the complementarity point to
//! that tolerance, not merely a pressure that removes compression. That second test is what lets
//! the solve start from the full last pressure (`jacobi::correct_density`, [`WARM`]): Jacobi
//! raises pressure only and must start from half of it, or an overshooting warm start passes and
//! a resting column bounces. The full warm start carries the hydrostatic part over, so each step
//! solves for the change alone.
//!
//! Once CG has converged (or reached its cap), one relaxed Jacobi sweep
//! x ← max(x − ω g / |L_ii|, 0) (ω = 0.6, [`SMOOTHING`]) and a fresh residual end the solve: CG
//! leaves its residual less evenly spread than Jacobi does, and what it leaves at single rows
//! kicked single particles of a liquid filling a closed box at rest to 2.2 % of the CFL velocity
//! (after the sweep 0.12 %; Jacobi 0.73 %).
//!
//! The preconditioner is two-level: the diagonal 1/|L_ii| plus a coarse correction on
//! aggregates of interior rows, one per cell of two support radii (`coarse.rs`), which removes
//! the smooth part of the error that the diagonal leaves to many iterations, and fixes the
//! uniform pressure level of a fluid with no free surface.
//!
//! Measured with bench/scaling.sh (DFSPH, 0.01 %, 2 threads, first 0.05 s): density iterations
//! per step, ms per step in two runs; CG at half the tolerance, with the diagonal alone (one
//! run) and with the coarse space:
//!
//! | particles | Jacobi | CG, diagonal | CG, two-level |
//! |---|---|---|---|
//! | 30 000 | 31.3; 120, 116 ms | 23.8; 105 ms | 18.3; 105, 87 ms |
//! | 240 000 | 76.2 (9 steps at the cap); 2 212, 2 013 ms | 46.1; 1 213 ms | 30.7; 1 279, 1 017 ms |
//!
//! With the closing sweep and the full warm start (the default since), issue #19's notes have
//! the numbers.

use rayon::prelude::*;

use crate::neighbors::NeighborList;
use crate::parallel::CHUNK;
use crate::pressure::coupling::{Couplings, FluidVelocity, FluidView, LinearRows};
use crate::pressure::jacobi::JacobiSettings;
use crate::pressure::system::PressureSystem;
use crate::report::SolveReport;
use crate::stage::StepContext;
use crate::Real;

/// Which iteration solves the pressure system.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Solver {
    /// Relaxed Jacobi (`jacobi.rs`): the papers' solvers.
    Jacobi,
    /// Projected conjugate gradients (this file).
    #[default]
    Cg,
}

impl Solver {
    pub const NAMES: &'static [&'static str] = &["jacobi", "cg"];

    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "jacobi" => Some(Solver::Jacobi),
            "cg" => Some(Solver::Cg),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Solver::Jacobi => "jacobi",
            Solver::Cg => "cg",
        }
    }
}

/// The `solver` parameter both implicit methods declare.
pub const SOLVER_PARAM: crate::params::Param = crate::params::Param::choice(
    "solver",
    Solver::NAMES,
    "cg",
    "Iteration of the pressure solves: `cg`, projected conjugate gradients on the paper's system with a two-level preconditioner, to half the tolerance (its iterations grow little with resolution: 18 → 34 from 30k to 240k particles on the dam break), or `jacobi`, the paper's relaxed Jacobi (its iterations grow with the square of the particles across the fluid: 31 → 76). Scenes with rigid bodies solve by Jacobi either way.",
);

/// Warm start of the CG density solve: this fraction of the last pressure. Below 1 the solve
/// must rebuild the rest of a column's weight every step, and stops once the compression that
/// the shortfall leaves is within the tolerance: at 0.8 a resting DFSPH column read 3 % below
/// ρ₀ g (H − y) (`tests/implicit.rs`, bound 2 %), at 1 it reads 1.6 %. Before the coarse space
/// fixed the uniform level of a fluid filling its container (a near-null mode), 0.95 let a
/// periodic channel between plates blow up; with it the channel tests hold at 1.
pub const WARM: Real = 1.0;

/// Relaxation of the Jacobi sweep that ends a CG solve. The resting-fluid tests move with it:
/// fastest particle of a Takahashi 2015 block at rest (`tests/viscosity.rs`, bound 1 % of the CFL
/// velocity) 1.01 % at ω = 0.4, 0.96 % at 0.5, 0.74 % at 0.6, 0.67 % at 0.7 (Jacobi 0.40 %);
/// IISPH's resting column (`tests/implicit.rs`, bound 2 %) 1.9 %, 1.0 %, 2.5 % at 0.5, 0.6, 0.7.
/// Two sweeps at ½ did as well as one at 0.6, for one more application of L per solve.
const SMOOTHING: Real = 0.6;

/// Fewest neighbours of a row that is not at the free surface: DFSPH's rule (METHODS.md §6.5).
pub const SURFACE_NEIGHBORS: u32 = crate::pressure::dfsph::MIN_DIVERGENCE_NEIGHBORS;

/// The vectors of one solve over the fluid rows and the coupled phases' rows, concatenated
/// (fluid first, then each linear phase in order), kept between steps for their allocations.
#[derive(Default, Clone)]
pub struct Krylov {
    /// g = s − L x, the gradient of the objective (g < 0: compression).
    g: Vec<Real>,
    /// Search direction and −L applied to it.
    d: Vec<Real>,
    /// The preconditioned gradient, with the coarse space.
    z: Vec<Real>,
    w: Vec<Real>,
    /// Solution over all rows.
    x: Vec<Real>,
    /// Inner-product weight (rest volume) and preconditioner 1/|L_ii| of every row (0: out of
    /// the solve).
    weight: Vec<Real>,
    inv_diag: Vec<Real>,
    source: Vec<Real>,
    /// Error group of every row: a fluid material, or a coupled phase after them.
    group: Vec<u16>,
    /// Rows per group that count in its mean, and whether each row counts (every fluid row, as
    /// in the Jacobi solver; a phase's rows that are in the solve).
    counts: Vec<usize>,
    counted: Vec<bool>,
    /// Start of each coupled phase's rows.
    starts: Vec<usize>,
    /// The two-level preconditioner's coarse space.
    coarse: crate::pressure::coarse::Coarse,
}

/// The share of the tolerance the CG solve stops at. With the coarse space at the full
/// tolerance, its residual, spread less evenly than Jacobi's, let the toe of the Martin & Moyce
/// dam break (`tests/implicit.rs`) run 13 % ahead at T = 0.84 (Jacobi 4.1 %); at ½ 7.8 %, at
/// 0.2 4.6 %. The error reported is still against the tolerance itself.
const TOLERANCE_SHARE: Real = 0.5;

/// Side of the coarse space's aggregates, in support radii: about 64 particles each. Three took
/// fewer iterations on the dam break but left the resting DFSPH column's third layer 1.99 % below
/// ρ₀ g (H − y), at the edge of its 2 % bound (`tests/implicit.rs`; 1.60 % at two).
const COARSE_CELL: Real = 2.0;

/// Proportioning parameter Γ: let in rows at the bound when their chopped gradient outweighs
/// the free one by more than Γ.
const GAMMA: f64 = 1.0;

/// What a pass over the rows measures: the largest mean compression and over-pressure over the
/// error groups (see [`Krylov::sweep`]) and the norms ⟨φ, M φ⟩_V, ⟨β, M β⟩_V of the free and
/// the chopped gradient.
#[derive(Clone, Copy, Default)]
struct Stats {
    error: Real,
    over: Real,
    free: f64,
    chopped: f64,
}

impl Krylov {
    /// β_i = min(g_i, 0) on rows of the solve at the bound.
    fn chopped(&self, i: usize) -> Real {
        if self.inv_diag[i] > 0.0 && self.x[i] <= 0.0 {
            self.g[i].min(0.0)
        } else {
            0.0
        }
    }

    /// One pass over the rows: with `alpha`, first the step x ← max(x − α d, 0), g ← g − α w
    /// (w = −L d); then z = M φ (the diagonal part of the preconditioner, φ_i = g_i on the free
    /// rows), the errors and the gradient norms of [`Stats`]. The errors are the Jacobi
    /// solver's: per group (a fluid material, or a coupled phase after them), the mean
    /// compression max(−g, 0) over the rows that count, and the mean over-pressure max(g, 0)
    /// over those with x > 0. Returns whether the step clamped a row (g then misses the clamp).
    /// Sums are combined in chunk order.
    fn sweep(&mut self, alpha: Option<Real>) -> (Stats, bool) {
        let groups = self.counts.len();
        let (d, w, inv_diag, weight) = (&self.d, &self.w, &self.inv_diag, &self.weight);
        let (group, counted) = (&self.group, &self.counted);
        let partial: Vec<(Vec<f64>, bool)> = self
            .x
            .par_chunks_mut(CHUNK)
            .zip(self.g.par_chunks_mut(CHUNK))
            .zip(self.z.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, ((x, g), z))| {
                // Free and chopped norms, then compression and over-pressure per group.
                let mut e = vec![0.0f64; 2 + 2 * groups];
                let mut clamped = false;
                for k in 0..x.len() {
                    let i = c * CHUNK + k;
                    if let Some(alpha) = alpha {
                        let next = x[k] - alpha * d[i];
                        g[k] -= alpha * w[i];
                        x[k] = next.max(0.0);
                        clamped |= next < 0.0;
                    }
                    let (xi, gi, m) = (x[k], g[k], inv_diag[i]);
                    let (phi, beta) = match (m > 0.0, xi > 0.0) {
                        (true, true) => (gi, 0.0),
                        (true, false) => (0.0, gi.min(0.0)),
                        (false, _) => (0.0, 0.0),
                    };
                    z[k] = m * phi;
                    e[0] += (weight[i] * m * phi * phi) as f64;
                    e[1] += (weight[i] * m * beta * beta) as f64;
                    if counted[i] {
                        let gr = group[i] as usize;
                        e[2 + gr] += (-gi).max(0.0) as f64;
                        if xi > 0.0 {
                            e[2 + groups + gr] += gi.max(0.0) as f64;
                        }
                    }
                }
                (e, clamped)
            })
            .collect();
        let mut totals = vec![0.0f64; 2 + 2 * groups];
        let mut clamped = false;
        for (e, c) in &partial {
            for (t, v) in totals.iter_mut().zip(e) {
                *t += v;
            }
            clamped |= c;
        }
        let worst = |t: &[f64]| {
            t.iter()
                .zip(&self.counts)
                .filter(|(_, &c)| c > 0)
                .map(|(t, &c)| (t / c as f64) as Real)
                .fold(0.0, Real::max)
        };
        let stats = Stats {
            error: worst(&totals[2..2 + groups]),
            over: worst(&totals[2 + groups..]),
            free: totals[0],
            chopped: totals[1],
        };
        (stats, clamped)
    }

    /// The warm start x₀ scaled to α x₀, α ∈ [0, 1] the minimum of the objective along it
    /// (g = s − L x₀ on entry, updated): F(α x₀) = ½ a α² + c α, a = ⟨x₀, −L x₀⟩_V, c = ⟨s, x₀⟩_V.
    /// The solve then never starts above F(0) = 0 (its projected steps are not guaranteed to
    /// descend from there, but the unconstrained ones do). A warm start
    /// from the last step's solution can be worse than zero: the last pressure carries large
    /// components along the system's near-null modes (a chequerboard of the pressure moves
    /// nothing), which on this step's positions no longer move nothing. In the divergence solve,
    /// with its two-sided source (`dfsph.rs`), F is the kinetic energy the pressure adds, so no
    /// warm start can begin by adding energy. Returns whether x changed (G x is then stale).
    fn scale_warm_start(&mut self) -> bool {
        let c = dot(&self.weight, &self.source, &self.x);
        let a = dot(&self.weight, &self.x, &self.g) - c;
        if a <= 0.0 {
            return false;
        }
        let alpha = (-c / a).clamp(0.0, 1.0);
        if alpha >= 1.0 {
            return false;
        }
        let alpha = alpha as Real;
        let (x, g, s) = (&mut self.x, &mut self.g, &self.source);
        x.par_iter_mut()
            .zip(g.par_iter_mut())
            .zip(s.par_iter())
            .with_min_len(CHUNK)
            .for_each(|((x, g), &s)| {
                *x *= alpha;
                *g = (1.0 - alpha) * s + alpha * *g;
            });
        true
    }

    /// d = M β, the steepest descent of the chopped gradient (proportioning).
    fn chopped_direction(&mut self) {
        let mut d = std::mem::take(&mut self.d);
        d.par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(i, d)| *d = self.inv_diag[i] * self.chopped(i));
        self.d = d;
    }

    /// The coarse solve for the current φ.
    fn coarse_solve(&mut self) {
        let (x, inv_diag) = (&self.x, &self.inv_diag);
        self.coarse
            .solve(|i| x[i] > 0.0 && inv_diag[i] > 0.0, &self.g, &self.weight);
    }

    /// d = M φ with the coarse correction (z from the last [`Krylov::sweep`]): a fresh start.
    fn restart(&mut self) {
        self.coarse_solve();
        let coarse = &self.coarse;
        let (x, inv_diag) = (&self.x, &self.inv_diag);
        self.z
            .par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(i, z)| {
                if x[i] > 0.0 && inv_diag[i] > 0.0 {
                    *z += coarse.value(i);
                }
            });
        std::mem::swap(&mut self.z, &mut self.d);
    }

    /// d ← M φ − γ d with γ = ⟨M φ, w⟩_V / ⟨d, w⟩_V: conjugate to the last direction (z from
    /// the last [`Krylov::sweep`]; the coarse correction added here).
    fn conjugate(&mut self, dad: f64) {
        self.coarse_solve();
        let coarse = &self.coarse;
        let (x, inv_diag, weight, w) = (&self.x, &self.inv_diag, &self.weight, &self.w);
        let partial: Vec<f64> = self
            .z
            .par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, z)| {
                let mut num = 0.0f64;
                for (k, z) in z.iter_mut().enumerate() {
                    let i = c * CHUNK + k;
                    if x[i] > 0.0 && inv_diag[i] > 0.0 {
                        *z += coarse.value(i);
                    }
                    num += (weight[i] * *z * w[i]) as f64;
                }
                num
            })
            .collect();
        let gamma = (partial.iter().sum::<f64>() / dad) as Real;
        let z = &self.z;
        self.d
            .par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(i, d)| {
                *d = if x[i] > 0.0 && inv_diag[i] > 0.0 {
                    z[i] - gamma * *d
                } else {
                    0.0
                }
            });
    }

    /// The closing sweep: x ← max(x − ω g / |L_ii|, 0) on the rows of the solve (g is stale
    /// after it).
    fn smooth(&mut self) {
        self.x
            .par_iter_mut()
            .with_min_len(CHUNK)
            .zip(self.g.par_iter())
            .zip(self.inv_diag.par_iter())
            .for_each(|((x, &g), &m)| {
                if m > 0.0 {
                    *x = (*x - SMOOTHING * m * g).max(0.0);
                }
            });
    }

    /// w ← −w (w = L d on entry), and ⟨d, w⟩_V, ⟨g, d⟩_V.
    fn negate_and_dots(&mut self) -> (f64, f64) {
        let (weight, d, g) = (&self.weight, &self.d, &self.g);
        let partial: Vec<(f64, f64)> = self
            .w
            .par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, w)| {
                let (mut dad, mut gd) = (0.0f64, 0.0f64);
                for (k, w) in w.iter_mut().enumerate() {
                    let i = c * CHUNK + k;
                    *w = -*w;
                    dad += (weight[i] * d[i] * *w) as f64;
                    gd += (weight[i] * g[i] * d[i]) as f64;
                }
                (dad, gd)
            })
            .collect();
        partial
            .iter()
            .fold((0.0, 0.0), |(a, b), &(c, d)| (a + c, b + d))
    }

    /// Bytes per row: eight scalars, a group, a flag, the row's aggregate and its place in the
    /// aggregates' member lists, and its share of the coarse operator (27 entries of 12 B per
    /// aggregate of about 64 rows).
    pub const BYTES_PER_ROW: usize = 8 * std::mem::size_of::<Real>() + 3 + 4 + 4 + 5;

    pub fn bytes(&self) -> usize {
        let r = std::mem::size_of::<Real>();
        (self.g.capacity()
            + self.d.capacity()
            + self.z.capacity()
            + self.w.capacity()
            + self.x.capacity()
            + self.weight.capacity()
            + self.inv_diag.capacity()
            + self.source.capacity())
            * r
            + self.group.capacity() * 2
            + self.counted.capacity()
            + self.coarse.bytes()
    }
}

/// Call `f(k, rows)` for the k-th coupled phase in the current solve (`coupled`), in order.
fn each_linear(
    couplings: &mut Couplings,
    coupled: &[bool],
    mut f: impl FnMut(usize, &mut dyn LinearRows),
) {
    let on = couplings.iter_mut().zip(coupled).filter(|(_, &on)| on);
    for (k, (c, _)) in on.enumerate() {
        f(k, c.linear_rows().expect("checked by krylov_possible"));
    }
}

/// Σ weight_i a_i b_i in a fixed order.
fn dot(weight: &[Real], a: &[Real], b: &[Real]) -> f64 {
    let partial: Vec<f64> = weight
        .par_chunks(CHUNK)
        .zip(a.par_chunks(CHUNK))
        .zip(b.par_chunks(CHUNK))
        .map(|((w, a), b)| {
            w.iter()
                .zip(a)
                .zip(b)
                .map(|((&w, &a), &b)| (w * a * b) as f64)
                .sum::<f64>()
        })
        .collect();
    partial.iter().sum()
}

impl PressureSystem {
    /// Whether every coupled phase has linear rows (CG can take them; a world with rigid
    /// bodies solves by Jacobi).
    pub(crate) fn krylov_possible(&self, couplings: &mut Couplings) -> bool {
        couplings.iter_mut().all(|c| c.linear_rows().is_some())
    }

    /// L applied to `dir` (fluid rows then the phases' rows) into `out`; G(dir) is left in
    /// `self.accel`.
    fn apply(
        &mut self,
        ff: &NeighborList,
        fb: &NeighborList,
        dir: &[Real],
        out: &mut [Real],
        starts: &[usize],
        couplings: &mut Couplings,
    ) {
        let n = self.accel.len();
        self.apply_gradient(ff, fb, dir, starts, couplings);
        let this = &*self;
        out[..n]
            .par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(i, o)| *o = this.divergence_of(ff, &this.accel, i));
        let fluid = FluidView {
            x: &self.x,
            v: FluidVelocity::Solver(&self.accel),
            periodic: &self.periodic,
        };
        each_linear(couplings, &self.coupled, |k, rows| {
            let s = starts[k];
            rows.apply(&fluid, &mut out[s..s + rows.len()]);
        });
    }

    /// Projected preconditioned CG on min ½⟨x, −L x⟩_V − ⟨−s, x⟩_V over x ≥ 0 (`self.source` =
    /// s), with the coupled phases that began this solve (all of them with linear rows). Same
    /// contract as [`PressureSystem::solve`]: `q` holds the warm start on entry and the solution
    /// on return, `self.accel` holds G q for it, and the error reported is that of the q
    /// returned. Iterations count applications of L.
    pub fn solve_cg(
        &mut self,
        ctx: &StepContext,
        material: &[u16],
        q: &mut [Real],
        js: JacobiSettings,
        couplings: &mut Couplings,
    ) -> SolveReport {
        let (ff, fb) = (ctx.neighbors, ctx.boundary_neighbors);
        let n = q.len();
        let mut kr = std::mem::take(&mut self.krylov);
        self.gather(material, q, ctx.materials.len(), couplings, &mut kr);
        let starts = kr.starts.clone();
        // Rows out of the solve stay at zero.
        kr.x.par_iter_mut()
            .zip(kr.inv_diag.par_iter())
            .for_each(|(x, &m)| *x = if m > 0.0 { x.max(0.0) } else { 0.0 });
        // The coarse space, once per build of the rows (DFSPH's two solves share it).
        if kr.coarse.stamp != self.builds {
            kr.coarse.build(self, ff, COARSE_CELL * ctx.support);
        }
        self.residual(ff, fb, &starts, couplings, &mut kr);
        // Whether `kr.g` is exactly s − L x (no clamp since it was evaluated), and whether
        // `self.accel` is G x.
        let (mut exact, mut fresh) = (true, true);
        if js.scaled_warm_start && kr.scale_warm_start() {
            fresh = false;
        }
        // Applications of L after the first (as the Jacobi solver counts its updates).
        let mut iterations = 0u32;
        let (mut stats, _) = kr.sweep(None);
        kr.restart();
        loop {
            let target = TOLERANCE_SHARE * js.tolerance;
            let converged = stats.error <= target && stats.over <= target;
            let done = converged && iterations >= js.min_iterations;
            if converged && !exact {
                // The recurred gradient does not know the clamps since it was evaluated: check.
                self.residual(ff, fb, &starts, couplings, &mut kr);
                iterations += 1;
                (exact, fresh) = (true, true);
                (stats, _) = kr.sweep(None);
                kr.restart();
                continue;
            }
            if done || iterations >= js.max_iterations {
                break;
            }
            if stats.free <= 0.0 && stats.chopped <= 0.0 {
                break;
            }
            // Proportioning when the compressed rows at the bound outweigh the free ones: a
            // steepest-descent step that lets them in, and CG restarts.
            let proportioning = stats.chopped > GAMMA * GAMMA * stats.free;
            if proportioning {
                kr.chopped_direction();
            }
            let (d, mut w) = (std::mem::take(&mut kr.d), std::mem::take(&mut kr.w));
            self.apply(ff, fb, &d, &mut w, &starts, couplings);
            fresh = false;
            (kr.d, kr.w) = (d, w);
            iterations += 1;
            let (dad, gd) = kr.negate_and_dots();
            if dad <= 0.0 {
                break;
            }
            let clamped;
            (stats, clamped) = kr.sweep(Some((gd / dad) as Real));
            exact &= !clamped;
            if proportioning {
                kr.restart();
            } else {
                kr.conjugate(dad);
            }
        }
        let mut error = stats.error;
        if js.closing_sweep {
            // The closing sweep, at the cap too (a periodic channel whose first three density
            // solves stop there read 5.7 % from the Poiseuille parabola when those three went
            // without it at ω = ½, 2.0 % with it), from the true residual; the error reported is that of
            // what it leaves, and the last residual leaves G x in `accel`.
            if !exact {
                self.residual(ff, fb, &starts, couplings, &mut kr);
                iterations += 1;
            }
            kr.smooth();
            self.residual(ff, fb, &starts, couplings, &mut kr);
            iterations += 1;
            error = kr.sweep(None).0.error;
        } else if !exact {
            // The cap stopped an iterate that clamped rows: the error of what is returned needs
            // the true residual.
            self.residual(ff, fb, &starts, couplings, &mut kr);
            error = kr.sweep(None).0.error;
        } else if !fresh {
            let x = std::mem::take(&mut kr.x);
            self.apply_gradient(ff, fb, &x, &starts, couplings);
            kr.x = x;
        }
        q.copy_from_slice(&kr.x[..n]);
        let (x, samples) = (&kr.x, &mut self.boundary.q);
        each_linear(couplings, &self.coupled, |k, rows| {
            let s = kr.starts[k];
            let m = rows.len();
            rows.set_unknown(&x[s..s + m]);
            rows.scatter(&x[s..s + m], samples);
        });
        self.iterations = iterations;
        self.krylov = kr;
        SolveReport {
            iterations,
            error,
            converged: error <= js.tolerance,
        }
    }

    /// g = s − L x into `kr.g` (G x left in `self.accel`).
    fn residual(
        &mut self,
        ff: &NeighborList,
        fb: &NeighborList,
        starts: &[usize],
        couplings: &mut Couplings,
        kr: &mut Krylov,
    ) {
        let (x, mut g) = (std::mem::take(&mut kr.x), std::mem::take(&mut kr.g));
        self.apply(ff, fb, &x, &mut g, starts, couplings);
        g.par_iter_mut()
            .zip(kr.source.par_iter())
            .for_each(|(g, &s)| *g = s - *g);
        kr.x = x;
        kr.g = g;
    }

    /// G(x) into `self.accel`, the phases' parts of x scattered to their samples.
    fn apply_gradient(
        &mut self,
        ff: &NeighborList,
        fb: &NeighborList,
        x: &[Real],
        starts: &[usize],
        couplings: &mut Couplings,
    ) {
        let n = self.accel.len();
        let samples = &mut self.boundary.q;
        each_linear(couplings, &self.coupled, |k, rows| {
            let s = starts[k];
            rows.scatter(&x[s..s + rows.len()], samples);
        });
        self.gradient(ff, fb, &x[..n]);
    }

    /// Lay out the rows: fluid first, then each coupled phase; warm start, source, weights,
    /// preconditioner and error groups.
    fn gather(
        &self,
        material: &[u16],
        q: &[Real],
        materials: usize,
        couplings: &mut Couplings,
        kr: &mut Krylov,
    ) {
        let n = q.len();
        kr.x.clear();
        kr.x.extend_from_slice(q);
        kr.source.clear();
        kr.source.extend_from_slice(&self.source);
        kr.weight.clear();
        kr.weight.extend_from_slice(&self.volume);
        kr.inv_diag.clear();
        kr.inv_diag.extend_from_slice(&self.inv_diag);
        kr.group.clear();
        kr.group.extend_from_slice(material);
        kr.counts.clear();
        kr.counts.resize(materials, 0);
        for &m in material {
            kr.counts[m as usize] += 1;
        }
        kr.counted.clear();
        kr.counted.resize(n, true);
        kr.starts.clear();
        for (c, &on) in couplings.iter_mut().zip(&self.coupled) {
            if !on {
                continue;
            }
            let rows: &mut dyn LinearRows = c.linear_rows().expect("checked by krylov_possible");
            kr.starts.push(kr.x.len());
            let g = kr.counts.len() as u16;
            kr.x.extend_from_slice(rows.unknown());
            kr.source.extend_from_slice(rows.source());
            kr.weight.extend_from_slice(rows.weight());
            kr.inv_diag.extend_from_slice(rows.inv_diag());
            kr.counted.extend(rows.inv_diag().iter().map(|&d| d > 0.0));
            kr.group.extend(std::iter::repeat_n(g, rows.len()));
            kr.counts
                .push(rows.inv_diag().iter().filter(|&&d| d > 0.0).count());
        }
        let total = kr.x.len();
        debug_assert!(total >= n);
        for v in [&mut kr.g, &mut kr.d, &mut kr.w, &mut kr.z] {
            v.resize(total, 0.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::LatticeWalls;
    use crate::pressure::coupling::Solve;
    use crate::pressure::system::tests::block_on_a_wall;
    use crate::stage::testing::Fixture;
    use crate::Vec3;

    fn pseudo_random(n: usize, seed: usize) -> Vec<Real> {
        (0..n)
            .map(|i| (((i * 7919 + seed * 104_729) % 1000) as Real) / 1000.0 - 0.3)
            .collect()
    }

    /// A two-material block over a lattice wall, its pressure system built for a density solve
    /// with the wall rows coupled, and the rows gathered.
    struct OnAWall {
        f: Fixture,
        n: usize,
        d: Real,
        sys: PressureSystem,
        couplings: Couplings,
        kr: Krylov,
    }

    fn on_a_wall() -> OnAWall {
        let (p, k, d, b) = block_on_a_wall();
        let f = Fixture::new(&p, &k, d, b, 2);
        let ctx = f.ctx(1e-3);
        let mut sys = PressureSystem::default();
        let mut couplings: Couplings = vec![Box::new(LatticeWalls::default())];
        sys.build(&ctx, &p, &mut couplings);
        let v = vec![Vec3::ZERO; p.len()];
        sys.begin_coupled(Solve::Density, &v, 1e-3, 0.0, &mut couplings);
        sys.set_source(&f.neighbors, &v, |_, d| d);
        let q = vec![0.0; p.len()];
        let mut kr = Krylov::default();
        sys.gather(&p.material, &q, 2, &mut couplings, &mut kr);
        OnAWall {
            f,
            n: p.len(),
            d,
            sys,
            couplings,
            kr,
        }
    }

    // CG needs −L self-adjoint in the volume-weighted inner product: ⟨a, L b⟩_V = ⟨L a, b⟩_V over
    // the fluid rows and the wall rows together, across a density ratio of 3.
    #[test]
    fn operator_is_symmetric_in_the_volume_inner_product() {
        let w = on_a_wall();
        let (f, n, mut sys, mut couplings, kr) = (w.f, w.n, w.sys, w.couplings, w.kr);
        let total = kr.x.len();
        assert!(total > n + 50, "wall rows take part: {total}");
        // Rows out of the solve (inv_diag 0) are zero in both vectors.
        let mask = |v: Vec<Real>| -> Vec<Real> {
            v.iter()
                .zip(&kr.inv_diag)
                .map(|(&x, &m)| if m > 0.0 { x } else { 0.0 })
                .collect()
        };
        let a = mask(pseudo_random(total, 1));
        let bv = mask(pseudo_random(total, 2));
        let (mut la, mut lb) = (vec![0.0; total], vec![0.0; total]);
        let starts = kr.starts.clone();
        sys.apply(
            &f.neighbors,
            &f.boundary_neighbors,
            &a,
            &mut la,
            &starts,
            &mut couplings,
        );
        sys.apply(
            &f.neighbors,
            &f.boundary_neighbors,
            &bv,
            &mut lb,
            &starts,
            &mut couplings,
        );
        let (ab, ba) = (dot(&kr.weight, &a, &lb), dot(&kr.weight, &la, &bv));
        let aa = dot(&kr.weight, &a, &la);
        assert!(aa < 0.0, "L is negative: {aa}");
        assert!(
            (ab - ba).abs() < 1e-4 * (ab.abs() + ba.abs()),
            "⟨a, L b⟩ = {ab}, ⟨L a, b⟩ = {ba}"
        );
    }

    // The warm start's scaling lands on the objective's minimum along it, F(t x₀) = ½ a t² + c t
    // (a = ⟨x₀, −L x₀⟩_V from L applied here, c = ⟨s, x₀⟩_V), and leaves g = s − L x as a fresh
    // residual would: a warm start ten times too large is cut to a tenth.
    #[test]
    fn the_scaled_warm_start_is_the_minimum_of_the_objective_along_it() {
        let w = on_a_wall();
        let (f, mut sys, mut couplings, mut kr) = (w.f, w.sys, w.couplings, w.kr);
        let (ff, fb) = (&f.neighbors, &f.boundary_neighbors);
        let total = kr.x.len();
        let starts = kr.starts.clone();
        let on = |v: Vec<Real>| -> Vec<Real> {
            v.iter()
                .zip(&kr.inv_diag)
                .map(|(&x, &m)| if m > 0.0 { x } else { 0.0 })
                .collect()
        };
        // A compressed source, and a positive direction for the warm start.
        let source = on(pseudo_random(total, 4)
            .iter()
            .map(|r| -(r + 0.31).abs() * 1e-3)
            .collect());
        let dir = on(pseudo_random(total, 5)
            .iter()
            .map(|r| (r + 0.31).abs())
            .collect());
        let mut l_dir = vec![0.0; total];
        sys.apply(ff, fb, &dir, &mut l_dir, &starts, &mut couplings);
        let a1 = -dot(&kr.weight, &dir, &l_dir);
        let c1 = dot(&kr.weight, &source, &dir);
        assert!(a1 > 0.0 && c1 < 0.0, "a {a1}, c {c1}");
        // x₀ = K dir with K ten times the minimiser along dir: the best scale is then 0.1.
        let k = 10.0 * (-c1 / a1) as Real;
        kr.source = source.clone();
        kr.x = dir.iter().map(|&d| k * d).collect();
        sys.residual(ff, fb, &starts, &mut couplings, &mut kr);
        assert!(
            kr.scale_warm_start(),
            "a warm start ten times too large is kept"
        );
        let row = (0..total)
            .find(|&i| dir[i] > 0.5)
            .expect("a row of the solve");
        let alpha = kr.x[row] / (k * dir[row]);
        assert!(
            (alpha - 0.1).abs() < 1e-3,
            "scaled by {alpha}, the minimum is at 0.1"
        );
        // g updated in place against a fresh residual of the scaled x.
        let updated = kr.g.clone();
        sys.residual(ff, fb, &starts, &mut couplings, &mut kr);
        let size = kr.g.iter().fold(0.0 as Real, |m, g| m.max(g.abs()));
        for (u, g) in updated.iter().zip(&kr.g) {
            assert!((u - g).abs() <= 1e-4 * size, "g {u} against a fresh {g}");
        }
        // F(α x₀) = ½ a α² K² + c α K below both F(0) = 0 and F(x₀).
        let objective = |t: f64| 0.5 * a1 * t * t + c1 * t;
        let (kf, af) = (k as f64, alpha as f64);
        assert!(objective(af * kf) < 0.0 && objective(af * kf) < objective(kf));
        // A warm start short of the minimum is left alone.
        kr.x = dir.iter().map(|&d| 0.5 * (-c1 / a1) as Real * d).collect();
        sys.residual(ff, fb, &starts, &mut couplings, &mut kr);
        assert!(
            !kr.scale_warm_start(),
            "a warm start below the minimum was scaled"
        );
    }

    // The coarse operator is the Galerkin one: E_IJ = ⟨z_I, −L z_J⟩_V for the aggregates'
    // indicators, with the wall rows coupled (they are not in any aggregate).
    #[test]
    fn the_coarse_operator_is_the_operator_on_the_aggregates() {
        let w = on_a_wall();
        let (f, d, mut sys, mut couplings, kr) = (w.f, w.d, w.sys, w.couplings, w.kr);
        let total = kr.x.len();
        let mut coarse = crate::pressure::coarse::Coarse::default();
        // Cells of 2d: a few particles each, many aggregates, every pair of neighbours tested.
        coarse.build(&sys, &f.neighbors, 2.0 * d);
        let m = coarse.len();
        assert!(m > 8, "{m} aggregates");
        let indicator = |a: usize| -> Vec<Real> {
            let mut z = vec![0.0; total];
            for (i, &g) in coarse.agg.iter().enumerate() {
                if g as usize == a {
                    z[i] = 1.0;
                }
            }
            z
        };
        let starts = kr.starts.clone();
        let mut worst: f64 = 0.0;
        let mut largest: f64 = 0.0;
        for a in [0, 1, m / 2, m - 1] {
            let za = indicator(a);
            let mut la = vec![0.0; total];
            sys.apply(
                &f.neighbors,
                &f.boundary_neighbors,
                &za,
                &mut la,
                &starts,
                &mut couplings,
            );
            for c in 0..m {
                let exact = -dot(&kr.weight, &indicator(c), &la);
                let e = coarse.entry(c, a);
                largest = largest.max(exact.abs());
                worst = worst.max((e - exact).abs());
            }
        }
        assert!(largest > 0.0);
        assert!(worst < 1e-4 * largest, "E off by {worst} of {largest}");
    }
}
