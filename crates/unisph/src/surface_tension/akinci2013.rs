//! Akinci, Akinci & Teschner 2013, "Versatile surface tension and adhesion for SPH fluids"
//! (METHODS.md §13): cohesion and curvature minimisation between particles of one material, and
//! adhesion to walls. An explicit force.
//!
//! With the paper's normal n_i = h Σ_j (m_j/ρ_j) ∇W_ij (same material) and K_ij = 2ρ₀/(ρ_i + ρ_j)
//! (which strengthens the force where a particle has too few neighbours),
//!
//!   a_i = −γ Σ_j K_ij [ ρ_A V⁰_j C(|x_ij|) x̂_ij + (n_i − n_j) ]  −  β Σ_b ρ_A V_b A(|x_ib|) x̂_ib,
//!
//! with the cohesion kernel C and the adhesion kernel A of the paper (support h), V⁰_j = m_j/ρ₀
//! and ρ_A = 1000 (the number). The paper writes m_j C and ρ₀ V_b A with one coefficient γ (β)
//! for both terms, whose units differ between them; here the coefficients are a surface tension
//! σ and an adhesion tension σ_b in N/m, γ = σ/(ρ₀ h²) and β = σ_b/(ρ₀ h²), both terms in
//! m/s². For water (ρ₀ = 1000 kg/m³) this is the paper's method with its γ = σ/(ρ₀ h²); at any
//! other density the accelerations scale with σ/ρ₀, as a tension's do, and the balance of
//! cohesion and curvature stays the paper's for water. (SPlisHSPlasH's default γ = 0.05 at
//! h = 0.1 m is σ = 0.5 N/m in these units; water's 0.0728 N/m at that resolution is γ = 0.0073.)
//! σ is the coefficient of the model, not a measured surface tension: the tension a droplet
//! shows depends on the kernel and on h/d. The cohesion acts between every pair within h, the
//! bulk included, and attracts at the lattice spacing (C is largest at h/2 = d): a fluid at rest
//! keeps moving at a fraction of √(σ/(ρ₀ d)) unless its viscosity damps that
//! (tests/surface_tension.rs).
//!
//! The force is explicit: Δt ≤ √(ρ₀ h̃³/(2π σ)) (Brackbill et al. 1992, h̃ = h/2).

use rayon::prelude::*;

use crate::field::{FieldKind, FieldSpec, FieldValues};
use crate::kernel::Kernel;
use crate::parallel::CHUNK;
use crate::params::{Args, MethodSpec, Param, ParamError, Range};
use crate::particles::Particles;
use crate::stage::{
    ByMaterial, Force, Install, LimitContext, MaterialInfo, MaterialMethod, SlotSpec, Stage,
    StageRun, StepContext,
};
use crate::timestep::Limit;
use crate::{Real, Vec3, PI};

/// The `surface_tension` slot of a material.
pub const SLOT: SlotSpec = SlotSpec {
    key: "surface_tension",
    doc: "Surface tension between the material's particles and adhesion to walls, picked by `method`. Default none.",
    solid: false,
};

pub const SPEC: MethodSpec = MethodSpec {
    name: "akinci2013",
    doc: "Akinci et al. 2013: cohesion and curvature minimisation within the material, adhesion to walls; explicit.",
    params: &[
        Param::real(
            "surface_tension",
            "N/m",
            Range::NON_NEGATIVE,
            "Surface tension σ of the cohesion and curvature terms: the paper's γ = σ/(ρ₀ h²) (for water, 0.05 at h = 0.1 m is σ = 0.5 N/m). The model's coefficient, not a measured tension.",
        ),
        Param::real(
            "adhesion",
            "N/m",
            Range::NON_NEGATIVE,
            "Adhesion tension σ_b to walls: the paper's β = σ_b/(ρ₀ h²); 0 = none.",
        )
        .default(0.0),
    ],
};

/// The normals n_i it computes, which show where the surface is and how it is oriented.
pub const NORMAL: FieldSpec = FieldSpec {
    name: "surface_normal",
    unit: "1",
    doc: "Akinci 2013's surface normal n_i = h Σ_j (m_j/ρ_j) ∇W_ij (zero inside the fluid, about one at its surface, pointing into the fluid).",
    kind: FieldKind::Vector,
    ply_prefix: "n",
};

/// ρ_A: the paper's cohesion and adhesion weights for water in SI units (see the module docs).
const PAPER_DENSITY: Real = 1000.0;

/// Coefficients of one material: γ and β (m/s²), and σ (N/m) and ρ₀ (kg/m³) for the time-step
/// limit.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Coefficients {
    cohesion: Real,
    adhesion: Real,
    tension: Real,
    rest_density: Real,
}

/// The registration of Akinci 2013.
pub const METHOD: MaterialMethod = MaterialMethod {
    slot: &SLOT,
    spec: &SPEC,
    reports: &[],
    fields: &[NORMAL],
    configure,
};

fn configure(a: &Args, m: &MaterialInfo) -> Result<Install, ParamError> {
    let (sigma, sigma_b, rho0) = (a.real("surface_tension"), a.real("adhesion"), m.density);
    Ok(Box::new(move |b, setup, index| {
        let h = setup.support as f64;
        let coef = Coefficients {
            cohesion: (sigma / (rho0 * h * h)) as Real,
            adhesion: (sigma_b / (rho0 * h * h)) as Real,
            tension: sigma as Real,
            rest_density: rho0 as Real,
        };
        b.force(SurfaceTension::default)
            .by_material
            .set(index, setup.materials.len(), coef);
    }))
}

/// The surface tension of every material that has one.
#[derive(Default)]
pub struct SurfaceTension {
    by_material: ByMaterial<Coefficients>,
    /// n_i of the last step, per particle (zero for particles of other materials).
    normals: Vec<Vec3>,
}

impl Stage for SurfaceTension {
    fn name(&self) -> &'static str {
        "surface tension"
    }

    fn state(
        &mut self,
        s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        s.value("normals", &mut self.normals)
    }

    fn permute(&mut self, perm: &[u32], _: &Particles) {
        if self.normals.len() == perm.len() {
            crate::neighbors::permute(&mut self.normals, perm);
        }
    }

    fn retain(&mut self, keep: &[bool], _: &Particles) {
        if self.normals.len() == keep.len() {
            let mut flags = keep.iter();
            self.normals.retain(|_| *flags.next().unwrap_or(&false));
        }
    }

    fn estimated_bytes(&self, p: &Particles, _: &crate::stage::Sizes) -> usize {
        p.len() * std::mem::size_of::<Vec3>()
    }

    fn fields(&self) -> &'static [FieldSpec] {
        &[NORMAL]
    }

    fn field(&self, name: &str, p: &Particles) -> Option<FieldValues> {
        (name == NORMAL.name).then(|| {
            let mut n = self.normals.clone();
            n.resize(p.len(), Vec3::ZERO);
            FieldValues::Vector(n)
        })
    }

    /// Capillary waves: Δt ≤ √(ρ₀ h̃³/(2π σ)), h̃ = h/2.
    fn time_step_limit(&self, ctx: &LimitContext) -> Option<Limit> {
        let h = 0.5 * ctx.support;
        let dt = self
            .by_material
            .iter()
            .filter(|(_, c)| c.tension > 0.0)
            .map(|(_, c)| (c.rest_density * h * h * h / (2.0 * PI * c.tension)).sqrt())
            .fold(Real::INFINITY, Real::min);
        dt.is_finite().then_some(Limit {
            dt,
            reason: "surface tension",
        })
    }
}

impl Force for SurfaceTension {
    fn accelerate(&mut self, ctx: &StepContext, p: &mut Particles, _: &mut StageRun) {
        crate::with_kernel!(ctx.kernel, ctx.support, |k| self.apply(k, ctx, p))
    }
}

impl SurfaceTension {
    fn apply<K: Kernel>(&mut self, k: &K, ctx: &StepContext, p: &mut Particles) {
        let (ff, fb, b, per) = (
            ctx.neighbors,
            ctx.boundary_neighbors,
            ctx.boundary,
            ctx.periodic,
        );
        let h = k.support();
        let coef = &self.by_material;
        let of = |i: usize| coef.get(p.material[i]);
        let (x, m, rho, mat, rho0) = (&p.x, &p.mass, &p.density, &p.material, &p.rest_density);
        // n_i = h Σ_j (m_j/ρ_j) ∇W_ij over the same material.
        self.normals.clear();
        self.normals
            .par_extend((0..p.len()).into_par_iter().with_min_len(CHUNK).map(|i| {
                if of(i).is_none() {
                    return Vec3::ZERO;
                }
                let mut n = Vec3::ZERO;
                for &j in ff.of(i) {
                    let j = j as usize;
                    if mat[j] == mat[i] {
                        n += k.grad(per.delta(x[i], x[j])) * (m[j] / rho[j]);
                    }
                }
                n * h
            }));
        let normals = &self.normals;
        p.a.par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(i, a)| {
                let Some(c) = of(i) else { return };
                let mut acc = Vec3::ZERO;
                for &j in ff.of(i) {
                    let j = j as usize;
                    if mat[j] != mat[i] {
                        continue;
                    }
                    let xij = per.delta(x[i], x[j]);
                    let r = xij.length();
                    let mut pair = normals[i] - normals[j];
                    if r > 1e-9 {
                        let volume = m[j] / rho0[j];
                        pair += xij * (PAPER_DENSITY * volume * cohesion(r, h) / r);
                    }
                    acc -= pair * (2.0 * rho0[i] / (rho[i] + rho[j]));
                }
                let mut adhesion = Vec3::ZERO;
                if c.adhesion > 0.0 {
                    for &bj in fb.of(i) {
                        let bj = bj as usize;
                        let xib = per.delta(x[i], b.x[bj]);
                        let r = xib.length();
                        if r > 1e-9 {
                            adhesion -=
                                xib * (PAPER_DENSITY * b.volume[bj] * adhesion_kernel(r, h) / r);
                        }
                    }
                }
                *a += acc * c.cohesion + adhesion * c.adhesion;
            });
    }
}

/// The paper's cohesion kernel C(r) (1/m³): attraction beyond h/2, repulsion close in.
fn cohesion(r: Real, h: Real) -> Real {
    if r >= h || r <= 0.0 {
        return 0.0;
    }
    let norm = 32.0 / (PI * h.powi(9));
    let (a, b) = ((h - r).powi(3), r.powi(3));
    if 2.0 * r > h {
        norm * a * b
    } else {
        norm * (2.0 * a * b - h.powi(6) / 64.0)
    }
}

/// The paper's adhesion kernel A(r) (1/m³), non-zero for h/2 < r < h.
fn adhesion_kernel(r: Real, h: Real) -> Real {
    if 2.0 * r <= h || r >= h {
        return 0.0;
    }
    0.007 / h.powf(3.25) * (-4.0 * r * r / h + 6.0 * r - 2.0 * h).powf(0.25)
}

#[cfg(test)]
mod tests {
    use super::*;

    // C integrates to a pair potential: over the support, ∫ C(r) 4π r² dr is a number of order
    // one, the same at any h (the kernel scales as 1/h³); negative (repulsive) below h/2 · 0.7.
    #[test]
    fn the_kernels_scale_with_the_support_and_change_sign_where_the_paper_says() {
        let integral = |h: Real| -> f64 {
            let n = 4000;
            (0..n)
                .map(|s| {
                    let r = (s as f64 + 0.5) / n as f64 * h as f64;
                    4.0 * std::f64::consts::PI * r * r * cohesion(r as Real, h) as f64 * h as f64
                        / n as f64
                })
                .sum()
        };
        let (a, b) = (integral(0.1), integral(0.025));
        assert!((a / b - 1.0).abs() < 1e-3, "{a} vs {b}");
        assert!(
            cohesion(0.01, 0.1) < 0.0 && cohesion(0.04, 0.1) > 0.0 && cohesion(0.07, 0.1) > 0.0
        );
        assert_eq!(cohesion(0.1, 0.1), 0.0);
        assert!(adhesion_kernel(0.04, 0.1) == 0.0 && adhesion_kernel(0.07, 0.1) > 0.0);
    }
}
