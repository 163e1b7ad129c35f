//! Bender & Koschier 2015/2017, "Divergence-free smoothed particle hydrodynamics": a
//! divergence-free solve on the current velocities at the start of the step and a constant-density
//! solve on the predicted ones, both relaxed Jacobi with the factor α_i as preconditioner
//! (METHODS.md §6.5). The shared operator is in `ppe.rs`.

use rayon::prelude::*;

use crate::neighbors::NeighborList;
use crate::parallel::CHUNK;
use crate::particles::Particles;
use crate::pressure::ppe::{
    correct_density, CompressionOnly, JacobiSettings, PressureSystem, SolveReport,
};
use crate::Real;

#[derive(Clone, Debug)]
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
const MIN_DIVERGENCE_NEIGHBORS: u32 = 20;
/// Warm-start weights. SPlisHSPlasH restarts the density solve from the full last solution and
/// the divergence solve from half of it. With the full last pressure, a water column at rest
/// (tests/implicit.rs) kept bouncing: the error counts compression only, so an overshooting warm
/// start passes after the minimum iterations and pushes the fluid apart; its kinetic energy grew
/// to 3 % of its potential energy within 1.5 s. From half the last pressure (Ihmsen 2014's IISPH
/// choice) the same column comes to rest.
const WARM_DENSITY: Real = 0.5;
const WARM_DIVERGENCE: Real = 0.5;

impl Dfsph {
    /// Make the current velocities divergence-free where the fluid would compress:
    /// L q = −max(D(v), 0), q = p Δt, Δv = G(q).
    pub fn correct_divergence(
        &self,
        sys: &mut PressureSystem,
        p: &mut Particles,
        ff: &NeighborList,
        fb: &NeighborList,
        material_count: usize,
    ) -> SolveReport {
        let count = std::mem::take(&mut sys.neighbor_count);
        sys.set_source(ff, &p.v, |i, d| {
            if count[i] < MIN_DIVERGENCE_NEIGHBORS {
                0.0
            } else {
                -d.max(0.0)
            }
        });
        sys.neighbor_count = count;
        let warm = if self.warm_start {
            WARM_DIVERGENCE
        } else {
            0.0
        };
        // The buffers trade places: last step's solution is read, the new one written into the
        // system's spare vector, and the old one becomes the spare.
        let previous = std::mem::take(&mut p.divergence_warm_start);
        let mut q = std::mem::take(&mut sys.unknown);
        sys.warm_start(&previous, warm, &mut q);
        let js = JacobiSettings {
            tolerance: self.max_divergence_error,
            min_iterations: self.divergence_min_iterations,
            max_iterations: self.divergence_max_iterations,
            omega: self.omega,
            one_sided: true,
        };
        let report = sys.solve(ff, fb, &p.material, material_count, &mut q, js);
        p.v.par_iter_mut()
            .with_min_len(CHUNK)
            .zip(sys.accel.par_iter())
            .for_each(|(v, a)| *v += *a);
        p.divergence_warm_start = q;
        sys.unknown = previous;
        report
    }

    /// The constant-density solve on the predicted velocities in `p.v`.
    pub fn correct_density(
        &self,
        sys: &mut PressureSystem,
        p: &mut Particles,
        ff: &NeighborList,
        fb: &NeighborList,
        material_count: usize,
        dt: Real,
    ) -> SolveReport {
        let js = JacobiSettings {
            tolerance: self.max_density_error,
            min_iterations: self.min_iterations,
            max_iterations: self.max_iterations,
            omega: self.omega,
            one_sided: true,
        };
        let warm = if self.warm_start { WARM_DENSITY } else { 0.0 };
        // Compression only at the free surface (the particles the divergence solve leaves out
        // for their deficient neighbourhoods): the surface layer then does not sink into the
        // layer below until it reads ρ₀, and the third layer of a resting column reads 2.5 %
        // below ρ₀ g (H − y) instead of 3.9 %. Everywhere, with the one-sided update, the column
        // lost its interior (layers at 0.8 ρ₀, kinetic energy ×10).
        let report = correct_density(
            sys,
            p,
            ff,
            fb,
            material_count,
            dt,
            js,
            warm,
            // Every row warm-started: starting only the compressed ones (SPlisHSPlasH's rule, as
            // IISPH does) left the resting column 4-6 % below hydrostatic in every layer.
            false,
            CompressionOnly::Deficient(MIN_DIVERGENCE_NEIGHBORS),
        );
        // The pressure that acted over the step is both solves' together: the divergence solve
        // changed the velocities by G(q) at the start of the step, the same change as a pressure
        // q/Δt over it. A column at rest shares its weight between the two; the density solve's
        // pressure alone read 1 % low in the third layer under the surface (issue #3).
        if self.divergence_solve {
            let inv_dt = 1.0 / dt;
            p.pressure
                .par_iter_mut()
                .with_min_len(CHUNK)
                .zip(p.divergence_warm_start.par_iter())
                .for_each(|(pr, &q)| *pr += q * inv_dt);
        }
        report
    }
}
