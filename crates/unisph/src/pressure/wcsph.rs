//! Becker & Teschner 2007, "Weakly compressible SPH for free surface flows": the Tait equation of
//! state and the symmetric pressure force, with Akinci 2012 boundary terms (METHODS.md §6.1).

use rayon::prelude::*;

use crate::kernel::Kernel;
use crate::parallel::CHUNK;
use crate::params::{Args, MethodSpec, Param, ParamError, Range};
use crate::particles::Particles;
use crate::pressure::{
    advance_velocity, Couplings, PressureKind, PressureMethod, PressureSolver, SceneInfo,
};
use crate::stage::{LimitContext, Stage, StageRun, StepContext};
use crate::timestep::Limit;
use crate::Real;

const PARAMS: &[Param] = &[
    Param::real(
        "speed_of_sound",
        "m/s",
        Range::POSITIVE,
        "Numerical speed of sound c_s. Default 10 × (√(2 |g| H) + max initial speed), H the fluid's initial height along gravity, which keeps density errors near 1 %.",
    )
    .derived(),
    Param::real("exponent", "1", Range::open_closed(0.0, 10.0), "Tait exponent γ.").default(7.0),
];

pub const SPEC: MethodSpec = MethodSpec {
    name: "wcsph",
    doc: "Weakly compressible SPH (Becker & Teschner 2007), Tait equation of state.",
    params: PARAMS,
};

/// The registration of WCSPH.
pub const METHOD: PressureMethod = PressureMethod {
    spec: &SPEC,
    kind: PressureKind::Explicit,
    reports: &[],
    fields: &[],
    build,
};

fn build(a: &Args, scene: &SceneInfo) -> Result<Box<dyn PressureSolver>, ParamError> {
    let c = match a.optional("speed_of_sound") {
        Some(c) => c,
        None => (10.0
            * ((2.0 * scene.gravity * scene.fluid_height).sqrt() + scene.max_initial_speed))
            .max(1.0),
    };
    Ok(Box::new(Wcsph {
        speed_of_sound: c as Real,
        exponent: a.real("exponent") as Real,
    }))
}

#[derive(Clone, Debug)]
pub struct Wcsph {
    /// Numerical speed of sound c_s (m/s); ≈ 10 v_max keeps density errors near 1 %.
    pub speed_of_sound: Real,
    /// Tait exponent γ (7 for water).
    pub exponent: Real,
}

impl Wcsph {
    /// Tait: p = B((ρ/ρ₀)^γ − 1), B = ρ₀ c_s²/γ, clamped at p ≥ 0 against tensile instability.
    pub fn update_pressure(&self, p: &mut Particles) {
        let (c2, g) = (self.speed_of_sound * self.speed_of_sound, self.exponent);
        p.pressure
            .par_iter_mut()
            .with_min_len(CHUNK)
            .zip(p.density.par_iter().zip(p.rest_density.par_iter()))
            .for_each(|(pr, (&rho, &rho0))| {
                let b = rho0 * c2 / g;
                *pr = (b * ((rho / rho0).powf(g) - 1.0)).max(0.0);
            });
    }

    /// a_i −= Σ_j m_j (p_i/ρ_i² + p_j/ρ_j²) ∇W_ij + Σ_b ρ₀ V_b (p_i/ρ_i² + p_b/ρ₀²) ∇W_ib.
    ///
    /// The wall sample's pressure is Akinci's mirror p_b = p_i plus the hydrostatic difference
    /// ρ_i g·(x_b − x_i) (the static-wall case of Adami, Hu & Adams 2012). Pure mirroring gives the
    /// wall layer no pressure gradient from below, and a resting column then sits 5–9 % above
    /// ρ g (H − y); with the hydrostatic term the deviation drops to 2–4 % (tests/wcsph.rs).
    pub fn accelerate<K: Kernel>(&self, k: &K, ctx: &StepContext, p: &mut Particles) {
        let (ff, fb, b, per, gravity) = (
            ctx.neighbors,
            ctx.boundary_neighbors,
            ctx.boundary,
            ctx.periodic,
            ctx.gravity,
        );
        let (x, m, rho, pr, rho0) = (&p.x, &p.mass, &p.density, &p.pressure, &p.rest_density);
        // p/ρ² once per particle rather than once per pair.
        let ratio: Vec<Real> = pr
            .par_iter()
            .with_min_len(CHUNK)
            .zip(rho.par_iter())
            .map(|(&p, &r)| p / (r * r))
            .collect();
        let wall_term = |bj: usize, i: usize, pi: Real| {
            let xib = per.delta(x[i], b.x[bj]);
            wall_pair(k, xib, gravity, b.volume[bj], pr[i], rho[i], rho0[i], pi)
        };
        p.a.par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(i, a)| {
                let pi = ratio[i];
                let mut acc = crate::Vec3::ZERO;
                for &j in ff.of(i) {
                    let j = j as usize;
                    acc -= k.grad(per.delta(x[i], x[j])) * (m[j] * (pi + ratio[j]));
                }
                for &bj in fb.of(i) {
                    acc -= wall_term(bj as usize, i, pi);
                }
                *a += acc;
            });
    }

    /// The force of the fluid's pressure on each moving boundary sample (the reaction of the
    /// wall terms above, m_i Σ ρ₀ V_b (p_i/ρ_i² + p_b/ρ₀²) ∇W_ib), for the coupled phases that take
    /// it (rigid bodies under WCSPH: explicit coupling). Summed in particle order: deterministic.
    fn moving_sample_forces<K: Kernel>(
        &self,
        k: &K,
        ctx: &StepContext,
        p: &Particles,
    ) -> Vec<crate::Vec3> {
        let (fb, b) = (ctx.boundary_neighbors, ctx.boundary);
        let mut out = vec![crate::Vec3::ZERO; b.len()];
        let start = b.moving_start() as u32;
        for i in 0..p.len() {
            let pi = p.pressure[i] / (p.density[i] * p.density[i]);
            for &bj in fb.of(i).iter().filter(|&&bj| bj >= start) {
                let bj = bj as usize;
                let xib = ctx.periodic.delta(p.x[i], b.x[bj]);
                let (pr, rho, rho0) = (p.pressure[i], p.density[i], p.rest_density[i]);
                let f = wall_pair(k, xib, ctx.gravity, b.volume[bj], pr, rho, rho0, pi);
                out[bj] += f * p.mass[i];
            }
        }
        out
    }
}

/// ρ₀ V_b (p_i/ρ_i² + p_b/ρ₀²) ∇W_ib of particle i and a boundary sample of volume `vb` at
/// x_ib = `xib`, with Akinci's mirrored p_b = p_i plus the hydrostatic difference (see
/// `Wcsph::accelerate`); `pi` = p_i/ρ_i².
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn wall_pair<K: Kernel>(
    k: &K,
    xib: crate::Vec3,
    gravity: crate::Vec3,
    vb: Real,
    pr: Real,
    rho: Real,
    rho0: Real,
    pi: Real,
) -> crate::Vec3 {
    let p_b = (pr - rho * gravity.dot(xib)).max(0.0);
    let pb = rho0 * (pi + p_b / (rho0 * rho0));
    k.grad(xib) * (vb * pb)
}

impl Stage for Wcsph {
    fn name(&self) -> &'static str {
        "wcsph"
    }

    /// Acoustic limit Δt ≤ λ h̃/(c_s + v_max), with h̃ = h/2 the smoothing length.
    fn time_step_limit(&self, ctx: &LimitContext) -> Option<Limit> {
        Some(Limit {
            dt: ctx.cfl * 0.5 * ctx.support / (self.speed_of_sound + ctx.v_max),
            reason: "WCSPH acoustic CFL",
        })
    }

    fn estimated_bytes(&self, p: &Particles, _: &crate::stage::Sizes) -> usize {
        // p/ρ² per particle while the force is summed.
        p.len() * std::mem::size_of::<Real>()
    }
}

impl PressureSolver for Wcsph {
    fn kind(&self) -> PressureKind {
        PressureKind::Explicit
    }

    /// Ten times the 1 % WCSPH is usually run at: a speed of sound of 0.01 m/s ran to its end
    /// at 118 % mean compression.
    fn compression_bound(&self) -> Option<Real> {
        Some(0.1)
    }

    fn describe(&self) -> String {
        format!(
            "wcsph (speed of sound {:.3} m/s, exponent {})",
            self.speed_of_sound, self.exponent
        )
    }

    /// Pressure from the state equation, its force added to the accelerations, then v += Δt a.
    fn advance(
        &mut self,
        ctx: &StepContext,
        p: &mut Particles,
        couplings: &mut Couplings,
        run: &mut StageRun,
    ) {
        run.profile.time("pressure/state equation and force", || {
            self.update_pressure(p);
            crate::with_kernel!(ctx.kernel, ctx.support, |k| self.accelerate(k, ctx, p));
        });
        if couplings.iter().any(|c| c.takes_forces()) && ctx.boundary.has_moving() {
            let forces = crate::with_kernel!(ctx.kernel, ctx.support, |k| {
                self.moving_sample_forces(k, ctx, p)
            });
            for c in couplings.iter_mut().filter(|c| c.takes_forces()) {
                c.receive(&forces, ctx.boundary_neighbors);
            }
        }
        run.profile
            .time("integrate", || advance_velocity(p, ctx.dt));
    }
}
