//! Ihmsen et al. 2014, "Implicit incompressible SPH": one pressure Poisson solve per step on the
//! predicted advection, relaxed Jacobi with ω = ½ and the diagonal a_ii (METHODS.md §6.4).
//!
//! Ihmsen's Σ_j a_ij p_j, evaluated through d_ii and Σ_j d_ij p_j, is the product L p of the
//! operator in `ppe.rs` (with the volume-form weights for several rest densities); its a_ii is
//! L_ii. We evaluate the product as two gathers over the cached pair gradients instead of the
//! paper's per-particle displacement sums, which give the same numbers with one more pass.

use crate::neighbors::NeighborList;
use crate::particles::Particles;
use crate::pressure::ppe::{
    correct_density, CompressionOnly, JacobiSettings, PressureSystem, SolveReport,
};
use crate::Real;

#[derive(Clone, Debug)]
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
}

impl Default for Iisph {
    fn default() -> Self {
        Self {
            max_density_error: 1e-4,
            min_iterations: 2,
            max_iterations: 100,
            omega: 0.5,
            warm_start: true,
        }
    }
}

impl Iisph {
    /// Solve for pressure on the predicted velocities in `p.v` and correct them.
    pub fn solve(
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
            one_sided: false,
        };
        let warm = if self.warm_start { 0.5 } else { 0.0 };
        // Source 1 − ρ̃* for compression only (METHODS.md §6.4): a particle below rest density
        // does not lend its deficit. With the full source the third layer under the free surface
        // of a resting column read 5 % below ρ₀ g (H − y) (the surface layer compresses into the
        // deficit below it), with compression only 2.5 % above; at the surface particles alone
        // (as DFSPH) 2.7 % below.
        correct_density(
            sys,
            p,
            ff,
            fb,
            material_count,
            dt,
            js,
            warm,
            // Only rows that the prediction compresses start from the last pressure (the others
            // from zero), as SPlisHSPlasH's warm start: a row whose clamped source says "not
            // compressed" then brings no stale pressure into the solve. Resting column:
            // worst layer 0.82 % instead of 1.24 %; dam-break front 8.9 % instead of 9.1 %.
            true,
            CompressionOnly::Everywhere,
        )
    }
}
