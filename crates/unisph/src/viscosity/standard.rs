//! Explicit viscosity: the Morris-type Laplacian ("standard") and Müller et al. 2003's
//! viscosity-kernel Laplacian (METHODS.md §7.1). Viscosity per material; a pair uses the mean ν.

use rayon::prelude::*;

use crate::boundary::BoundarySet;
use crate::kernel::{Kernel, ViscosityKernel};
use crate::neighbors::NeighborList;
use crate::parallel::CHUNK;
use crate::particles::Particles;
use crate::periodic::Periodic;
use crate::viscosity::ViscosityMethod;
use crate::{Real, Vec3};

/// Per-material (ν, ν_b, use Müller's kernel) looked up by particle.
fn coefficients(methods: &[ViscosityMethod]) -> Vec<(Real, Real, bool)> {
    methods
        .iter()
        .map(|m| match *m {
            ViscosityMethod::None
            | ViscosityMethod::Weiler2018(_)
            | ViscosityMethod::Takahashi2015(_)
            | ViscosityMethod::Peer2015(_) => (0.0, 0.0, false),
            ViscosityMethod::Standard { nu, boundary_nu } => (nu, boundary_nu, false),
            ViscosityMethod::Muller2003 { nu } => (nu, 0.0, true),
        })
        .collect()
}

/// Add viscous accelerations to `p.a`, 3D.
/// Standard: a_i += 10 Σ_j ν_ij V_j (v_ij·x_ij)/(|x_ij|² + 0.01h²) ∇W_ij, V_j = m_j/ρ_j, and the
/// boundary analogue with ν_b and Akinci volumes (walls at rest).
/// Müller 2003: a_i += Σ_j ν_ij V_j (v_j − v_i) ∇²W_visc(r_ij) (ν = μ/ρ₀).
#[allow(clippy::too_many_arguments)]
pub fn accelerate<K: Kernel>(
    k: &K,
    methods: &[ViscosityMethod],
    p: &mut Particles,
    ff: &NeighborList,
    fb: &NeighborList,
    b: &BoundarySet,
    per: &Periodic,
    c: Real,
) {
    let coef = coefficients(methods);
    if coef.iter().all(|c| c.0 == 0.0 && c.1 == 0.0) {
        return;
    }
    let h = k.support();
    let eps = 0.01 * h * h;
    let lap = ViscosityKernel::new(h);
    let (x, v, m, rho, mat) = (&p.x, &p.v, &p.mass, &p.density, &p.material);
    let rho0 = &p.rest_density;
    // One ν for every material (the usual case): no per-pair lookup of the neighbour's.
    let uniform = coef.iter().all(|c| c.0 == coef[0].0);
    // V_j = m_j/ρ_j once per particle rather than once per pair.
    let vol: Vec<Real> = m
        .par_iter()
        .with_min_len(CHUNK)
        .zip(rho.par_iter())
        .map(|(&m, &r)| m / r)
        .collect();
    p.a.par_iter_mut()
        .with_min_len(CHUNK)
        .enumerate()
        .for_each(|(i, a)| {
            let (nu_i, nub_i, muller) = coef[mat[i] as usize];
            let mut acc = Vec3::ZERO;
            for &j in ff.of(i) {
                let j = j as usize;
                let nu = if uniform {
                    nu_i
                } else {
                    0.5 * (nu_i + coef[mat[j] as usize].0)
                };
                if nu == 0.0 {
                    continue;
                }
                let xij = per.delta(x[i], x[j]);
                let vij = v[i] - v[j];
                if muller {
                    acc -= vij * (nu * vol[j] * lap.laplacian(xij.length()));
                } else {
                    // ∇W_ij = x_ij w'(r)/r: one division for the pair's whole coefficient
                    // (r > 0 guarded; w'(0) = 0).
                    let r2 = xij.length_squared();
                    let r = r2.sqrt();
                    acc += xij
                        * (c * nu * vol[j] * vij.dot(xij) * k.dw(r) / (r.max(1e-9) * (r2 + eps)));
                }
            }
            if nub_i > 0.0 {
                // Walls move with their surface velocity v_b; volume ρ₀V_b/ρ_i per Akinci.
                for &bj in fb.of(i) {
                    let bj = bj as usize;
                    let xib = per.delta(x[i], b.x[bj]);
                    let vol = rho0[i] * b.volume[bj] / rho[i];
                    let vib = (v[i] - b.velocity(bj)) * b.no_slip_factor(bj, xib);
                    acc += k.grad(xib)
                        * (c * nub_i * vol * vib.dot(xib) / (xib.length_squared() + eps));
                }
            }
            *a += acc;
        });
}
