//! Explicit viscosity: the Morris-type Laplacian ("standard") and Müller et al. 2003's
//! viscosity-kernel Laplacian (METHODS.md §7.1), one force stage for both. Viscosity per
//! material; a pair uses the mean ν of its two materials, walls their own ν_b.
//!
//! Scenes give dynamic viscosities μ (Pa·s); the explicit models work with ν = μ/ρ₀ of the
//! material, the ν a scene in kinematic units would have given when it writes μ = ν ρ₀.

use rayon::prelude::*;

use crate::kernel::{Kernel, ViscosityKernel};
use crate::parallel::CHUNK;
use crate::params::{Args, MethodSpec, Param, Range};
use crate::particles::Particles;
use crate::stage::{
    Force, Install, LimitContext, MaterialInfo, MaterialMethod, Stage, StageRun, StepContext,
};
use crate::timestep::Limit;
use crate::viscosity::{laplacian_coefficient, SLOT};
use crate::{Real, Vec3};

const DYNAMIC_VISCOSITY: Param = Param::real(
    "dynamic_viscosity",
    "Pa·s",
    Range::NON_NEGATIVE,
    "Dynamic viscosity μ; water 1e-3. (Every viscosity in a scene is dynamic; the kinematic ν = μ/ρ₀ is derived.)",
);
const BOUNDARY_VISCOSITY: Param = Param::real(
    "boundary_viscosity",
    "Pa·s",
    Range::NON_NEGATIVE,
    "Dynamic viscosity against walls μ_b; 0 = free slip.",
)
.default(0.0);

/// Scenes from before every viscosity was dynamic.
const KINEMATIC: Param = Param::retired(
    "kinematic_viscosity",
    "viscosities are dynamic: give `dynamic_viscosity` μ in Pa·s (μ = ν ρ₀; ν = 0.001 m²/s in water of 1000 kg/m³ is 1 Pa·s)",
);

pub const STANDARD: MethodSpec = MethodSpec {
    name: "standard",
    doc: "Morris-type Laplacian (SPlisHSPlasH \"standard\"), momentum-conserving.",
    params: &[DYNAMIC_VISCOSITY, BOUNDARY_VISCOSITY, KINEMATIC],
};

pub const MULLER2003: MethodSpec = MethodSpec {
    name: "muller2003",
    doc: "Müller et al. 2003 viscosity-kernel Laplacian.",
    params: &[DYNAMIC_VISCOSITY, KINEMATIC],
};

pub const NONE: MethodSpec = MethodSpec {
    name: "none",
    doc: "No explicit viscosity.",
    params: &[],
};

/// A material's explicit viscosity: ν, ν_b (m²/s) and whether it uses Müller's kernel.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Coefficients {
    nu: Real,
    boundary_nu: Real,
    muller: bool,
}

/// The registrations of `none`, `standard` and `muller2003` (one force stage for the last two).
pub const NONE_METHOD: MaterialMethod = MaterialMethod {
    slot: &SLOT,
    spec: &NONE,
    reports: &[],
    fields: &[],
    configure: |_, _| Ok(Box::new(|_, _, _| {})),
};

pub const STANDARD_METHOD: MaterialMethod = MaterialMethod {
    slot: &SLOT,
    spec: &STANDARD,
    reports: &[],
    fields: &[],
    configure: |a, m| {
        Ok(install(Coefficients {
            nu: kinematic(a, m, "dynamic_viscosity"),
            boundary_nu: kinematic(a, m, "boundary_viscosity"),
            muller: false,
        }))
    },
};

pub const MULLER2003_METHOD: MaterialMethod = MaterialMethod {
    slot: &SLOT,
    spec: &MULLER2003,
    reports: &[],
    fields: &[],
    configure: |a, m| {
        Ok(install(Coefficients {
            nu: kinematic(a, m, "dynamic_viscosity"),
            boundary_nu: 0.0,
            muller: true,
        }))
    },
};

/// ν = μ/ρ₀ (m²/s) of the material's dynamic viscosity `key`.
fn kinematic(a: &Args, m: &MaterialInfo, key: &str) -> Real {
    (a.real(key) / m.density) as Real
}

/// Add a material with `coef` to the explicit viscosity stage.
fn install(coef: Coefficients) -> Install {
    Box::new(move |b, setup, index| {
        let stage = b.force(|| ExplicitViscosity {
            coefficients: Vec::new(),
            laplacian: crate::with_kernel!(setup.kernel, setup.support, |k| {
                laplacian_coefficient(k, setup.spacing)
            }),
        });
        stage
            .coefficients
            .resize(setup.materials.len(), Coefficients::default());
        stage.coefficients[index as usize] = coef;
    })
}

/// The explicit viscous force of every material that has one.
pub struct ExplicitViscosity {
    /// Per material (zero for materials without an explicit viscosity).
    coefficients: Vec<Coefficients>,
    /// The Morris Laplacian's lattice coefficient C (`laplacian_coefficient`).
    laplacian: Real,
}

impl Stage for ExplicitViscosity {
    fn name(&self) -> &'static str {
        "explicit viscosity"
    }

    /// Δt ≤ 0.125 h̃²/ν (Morris 1997), h̃ = h/2. The standard Laplacian's lattice coefficient C (10
    /// in the continuum) scales its stiffness, and so the step it allows.
    fn time_step_limit(&self, ctx: &LimitContext) -> Option<Limit> {
        let c = self.laplacian;
        let nu = self
            .coefficients
            .iter()
            .map(|m| {
                if m.muller {
                    m.nu
                } else {
                    m.nu.max(m.boundary_nu) * c / 10.0
                }
            })
            .fold(0.0, Real::max);
        (nu > 0.0).then(|| Limit {
            dt: 0.125 * (0.5 * ctx.support).powi(2) / nu,
            reason: "explicit viscosity",
        })
    }

    fn estimated_bytes(&self, p: &Particles, _: &crate::stage::Sizes) -> usize {
        // V_j = m_j/ρ_j per particle while the force is summed.
        p.len() * std::mem::size_of::<Real>()
    }
}

impl Force for ExplicitViscosity {
    fn accelerate(&mut self, ctx: &StepContext, p: &mut Particles, _: &mut StageRun) {
        crate::with_kernel!(ctx.kernel, ctx.support, |k| {
            accelerate(k, &self.coefficients, self.laplacian, ctx, p)
        })
    }
}

/// Add viscous accelerations to `p.a`, 3D.
/// Standard: a_i += C Σ_j ν_ij V_j (v_ij·x_ij)/(|x_ij|² + 0.01h²) ∇W_ij, V_j = m_j/ρ_j, and the
/// boundary analogue with ν_b and Akinci volumes (walls moving with their surface velocity).
/// Müller 2003: a_i += Σ_j ν_ij V_j (v_j − v_i) ∇²W_visc(r_ij) (ν = μ/ρ₀).
fn accelerate<K: Kernel>(
    k: &K,
    coef: &[Coefficients],
    c: Real,
    ctx: &StepContext,
    p: &mut Particles,
) {
    if coef.iter().all(|c| c.nu == 0.0 && c.boundary_nu == 0.0) {
        return;
    }
    let (ff, fb, b, per) = (
        ctx.neighbors,
        ctx.boundary_neighbors,
        ctx.boundary,
        ctx.periodic,
    );
    let h = k.support();
    let eps = 0.01 * h * h;
    let lap = ViscosityKernel::new(h);
    let (x, v, m, rho, mat) = (&p.x, &p.v, &p.mass, &p.density, &p.material);
    let rho0 = &p.rest_density;
    // One ν for every material (the usual case): no per-pair lookup of the neighbour's.
    let uniform = coef.iter().all(|c| c.nu == coef[0].nu);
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
            let Coefficients {
                nu: nu_i,
                boundary_nu: nub_i,
                muller,
            } = coef[mat[i] as usize];
            let mut acc = Vec3::ZERO;
            for &j in ff.of(i) {
                let j = j as usize;
                let nu = if uniform {
                    nu_i
                } else {
                    0.5 * (nu_i + coef[mat[j] as usize].nu)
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
