//! Peer, Ihmsen, Cornelis & Teschner 2015, "An implicit viscosity formulation for SPH fluids"
//! (METHODS.md §7.4): velocity-gradient reduction.
//!
//! From the velocity gradient G_i = (1/ρ_i) Σ_j m_j (v_j − v_i) ⊗ ∇W_ij, split into spin R,
//! expansion V = ⅓ tr G I and shear S, the method builds a target gradient T_i = R + V + (1 − ξ) S
//! (V dropped where the fluid is below rest density and expanding, so that free surfaces are not
//! pulled apart) and finds the velocities whose kernel-weighted average reproduces it:
//!
//!   Σ_j m_j W_ij (v_i − v_j) + Σ_b ρ₀V_b W_ib (v_i − v_b) = Σ_j m_j W_ij ½(T_i + T_j) x_ij,
//!
//! over neighbours of the same material, walls at their surface velocity v_b. The left side is
//! symmetric positive definite (one mass per material); its three components are solved together
//! by CG with the diagonal as (Jacobi) preconditioner.
//!
//! ξ ∈ [0, 1] is the fraction of the shear removed per step: the method has no viscosity
//! coefficient, and its parameter is not in Pa·s. It is not a Newtonian viscosity either: in the
//! continuum the solve gives ∇²v_new = ∇·T = (1 − ξ/2) ∇²v for a divergence-free flow, so every
//! non-harmonic part of the velocity is damped by the same factor 1 − ξ/2 per step, whatever its
//! wavelength, where a viscosity damps as ν k²; walls enter only through the diagonal, holding
//! their neighbours towards v_b. The step's accelerations are added after the filter (as in
//! SPlisHSPlasH, which filters the velocities before its non-pressure forces are integrated).
//! A body force in a channel therefore drives a flat plug held back at the walls, not a parabola
//! (tests/channel.rs measures it).

use rayon::prelude::*;

use crate::elasticity::outer;
use crate::kernel::Kernel;
use crate::linsolve::{pcg, CgWorkspace};
use crate::parallel::CHUNK;
use crate::params::{Args, MethodSpec, Param, ParamError, Range};
use crate::particles::Particles;
use crate::report::{ReportSpec, SolveReport};
use crate::stage::{
    ByMaterial, Install, MaterialInfo, MaterialMethod, Stage, StageRun, StepContext, VelocitySolve,
};
use crate::viscosity::{
    cg_settings, same_material_pairs, timed, Members, MAX_ITERATIONS, REPORT, SLOT, TOLERANCE,
};
use crate::{Mat3, Real, Vec3};

pub const SPEC: MethodSpec = MethodSpec {
    name: "peer2015",
    doc: "Peer et al. 2015: removes a fraction of the shear per step (CG); not a Newtonian viscosity, and its parameter is dimensionless.",
    params: &[
        Param::real(
            "shear_reduction",
            "1",
            Range::UNIT,
            "ξ, the fraction of the shear removed per step (1 = as viscous as the method goes). The method has no viscosity coefficient: ξ is not a viscosity in Pa·s, and its effect depends on the step size.",
        )
        .noun("a fraction"),
        TOLERANCE,
        MAX_ITERATIONS,
    ],
};

/// Parameters of one material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Peer2015 {
    /// ξ, the fraction of shear removed per step (dimensionless, in [0, 1]).
    pub shear_reduction: Real,
    /// CG stops when ‖r‖ ≤ tolerance ‖b‖.
    pub tolerance: Real,
    pub max_iterations: u32,
}

/// The registration of Peer 2015.
pub const METHOD: MaterialMethod = MaterialMethod {
    slot: &SLOT,
    spec: &SPEC,
    reports: &[REPORT],
    fields: &[],
    configure,
};

fn configure(a: &Args, _: &MaterialInfo) -> Result<Install, ParamError> {
    let params = Peer2015 {
        shear_reduction: a.real("shear_reduction") as Real,
        tolerance: a.real("tolerance") as Real,
        max_iterations: a.count("max_iterations"),
    };
    Ok(Box::new(move |b, setup, index| {
        let stage = b.solve(Peer2015Viscosity::default);
        stage.by_material.set(index, setup.materials.len(), params);
    }))
}

/// The velocity filter of every Peer 2015 material.
#[derive(Default, Clone, Debug)]
pub struct Peer2015Viscosity {
    by_material: ByMaterial<Peer2015>,
    members: Members,
    sys: PeerSystem,
}

impl Stage for Peer2015Viscosity {
    fn name(&self) -> &'static str {
        "peer2015"
    }

    fn estimated_bytes(&self, p: &Particles, sizes: &crate::stage::Sizes) -> usize {
        // The fluid's mean neighbour count in pairs of (index, m_j W_ij), a diagonal, a block and three vectors per member.
        let (v, m, r) = (
            std::mem::size_of::<Vec3>(),
            std::mem::size_of::<Mat3>(),
            std::mem::size_of::<Real>(),
        );
        let members = self.by_material.members(&p.material);
        members * (sizes.pairs_per_particle() * (4 + r) + r + m + 3 * v + 8) + p.len() * 4
    }

    fn reports(&self) -> &'static [ReportSpec] {
        &[REPORT]
    }
}

impl VelocitySolve for Peer2015Viscosity {
    fn solve(&mut self, ctx: &StepContext, p: &mut Particles, run: &mut StageRun) {
        timed(run, || {
            crate::with_kernel!(ctx.kernel, ctx.support, |k| self.step(k, ctx, p))
        });
    }
}

/// Per-step arrays, kept for their allocations.
#[derive(Default, Clone, Debug)]
pub struct PeerSystem {
    offsets: Vec<u32>,
    /// (local neighbour, m_j W_ij) per pair of same-material members.
    pairs: Vec<(u32, Real)>,
    /// Diagonal Σ_j m_j W_ij + Σ_b ρ₀V_b W_ib per member.
    diagonal: Vec<Real>,
    rhs: Vec<Vec3>,
    solution: Vec<Vec3>,
    inverse_diagonal: Vec<Mat3>,
    cg: CgWorkspace,
}

impl Peer2015Viscosity {
    /// Apply Peer 2015 to every material that uses it, for a step of `ctx.dt`: the filtered
    /// velocity change of their particles, (v_new − v)/Δt with v_new found from the step's
    /// starting velocity v, is added to their accelerations `p.a`.
    fn step<K: Kernel>(
        &mut self,
        k: &K,
        ctx: &StepContext,
        p: &mut Particles,
    ) -> Option<SolveReport> {
        let (ff, fb, b, per, dt) = (
            ctx.neighbors,
            ctx.boundary_neighbors,
            ctx.boundary,
            ctx.periodic,
            ctx.dt,
        );
        let by_material = &self.by_material;
        if by_material.is_empty() || dt <= 0.0 {
            return None;
        }
        let mat = &p.material;
        if !self.members.collect(mat, by_material) {
            return None;
        }
        let sys = &mut self.sys;
        let params = |i: usize| by_material.get(mat[i]).expect("a member's material");
        let cg = cg_settings(by_material, |t| (t.tolerance, t.max_iterations));
        let (x, v, m, rho, rho0) = (&p.x, &p.v, &p.mass, &p.density, &p.rest_density);
        let (members, local) = (&self.members.members, &self.members.local);
        // The filter acts on the velocities the step starts from; this step's accelerations (gravity,
        // explicit forces) are added after it, as in SPlisHSPlasH, so that a uniform acceleration
        // is not filtered away.
        let predicted = |i: usize| v[i];
        let same = |i: usize, j: usize| mat[j] == mat[i];

        // Target gradients from v*.
        let target: Vec<Mat3> = members
            .par_iter()
            .with_min_len(CHUNK)
            .map(|&i| {
                let i = i as usize;
                let vi = predicted(i);
                let mut g = Mat3::ZERO;
                for &j in ff.of(i) {
                    let j = j as usize;
                    if same(i, j) {
                        g += outer(predicted(j) - vi, k.grad(per.delta(x[i], x[j])) * m[j]);
                    }
                }
                g *= 1.0 / rho[i];
                let spin = (g - g.transpose()) * 0.5;
                let expansion =
                    Mat3::from_diagonal(Vec3::splat((g.x_axis.x + g.y_axis.y + g.z_axis.z) / 3.0));
                let shear = (g + g.transpose()) * 0.5 - expansion;
                let keep_expansion = !(rho[i] < rho0[i] && expansion.x_axis.x > 0.0);
                let xi = params(i).shear_reduction;
                spin + shear * (1.0 - xi)
                    + if keep_expansion {
                        expansion
                    } else {
                        Mat3::ZERO
                    }
            })
            .collect();

        same_material_pairs(
            members,
            mat,
            ff,
            &mut sys.offsets,
            &mut sys.pairs,
            |i, j| (local[j], m[j] * k.value(per.delta(x[i], x[j]))),
        );
        let (offsets, pairs) = (&sys.offsets, &sys.pairs);
        let row = |l: usize| offsets[l] as usize..offsets[l + 1] as usize;
        // Diagonal and right-hand side: Σ_j m_j W_ij ½(T_i + T_j) x_ij + Σ_b ρ₀V_b W_ib v_b.
        let rows: Vec<(Real, Vec3)> = (0..members.len())
            .into_par_iter()
            .with_min_len(CHUNK)
            .map(|l| {
                let i = members[l] as usize;
                let (mut diag, mut rhs) = (0.0, Vec3::ZERO);
                for (&(jl, mw), &j) in pairs[row(l)]
                    .iter()
                    .zip(ff.of(i).iter().filter(|&&j| same(i, j as usize)))
                {
                    diag += mw;
                    let t = (target[l] + target[jl as usize]) * 0.5;
                    rhs += t * per.delta(x[i], x[j as usize]) * mw;
                }
                for &bj in fb.of(i) {
                    let bj = bj as usize;
                    let mw = rho0[i] * b.volume[bj] * k.value(per.delta(x[i], b.x[bj]));
                    diag += mw;
                    rhs += b.velocity(bj) * mw;
                }
                (diag, rhs)
            })
            .collect();
        sys.diagonal.clear();
        sys.diagonal.extend(rows.iter().map(|r| r.0));
        sys.rhs.clear();
        sys.rhs.extend(rows.iter().map(|r| r.1));
        sys.inverse_diagonal.clear();
        sys.inverse_diagonal.extend(
            sys.diagonal
                .iter()
                .map(|&d| Mat3::from_diagonal(Vec3::splat(if d > 0.0 { 1.0 / d } else { 0.0 }))),
        );
        sys.solution.clear();
        sys.solution
            .extend(members.iter().map(|&i| predicted(i as usize)));
        let diagonal = &sys.diagonal;
        let apply = |q: &[Vec3], y: &mut [Vec3]| {
            y.par_iter_mut()
                .with_min_len(CHUNK)
                .enumerate()
                .for_each(|(l, y)| {
                    let mut acc = q[l] * diagonal[l];
                    for &(j, mw) in &pairs[row(l)] {
                        acc -= q[j as usize] * mw;
                    }
                    *y = acc;
                });
        };
        let report = pcg(
            apply,
            Some(&sys.inverse_diagonal),
            &sys.rhs,
            &mut sys.solution,
            cg,
            None,
            &mut sys.cg,
        );
        // A particle with no neighbour at all (an empty row) keeps v*.
        let new: Vec<Vec3> = members
            .iter()
            .enumerate()
            .map(|(l, &i)| {
                if sys.diagonal[l] > 0.0 {
                    sys.solution[l]
                } else {
                    predicted(i as usize)
                }
            })
            .collect();
        for (&i, new) in members.iter().zip(new) {
            let i = i as usize;
            p.a[i] += (new - p.v[i]) / dt;
        }
        Some(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::viscosity::testing::{momenta, non_rigid, step};

    fn peer(xi: f64) -> Vec<(&'static str, f64)> {
        vec![
            ("shear_reduction", xi),
            ("tolerance", 1e-6),
            ("max_iterations", 1000.0),
        ]
    }

    #[test]
    fn full_shear_reduction_keeps_momentum_and_removes_shear() {
        // ξ = 1 on a free block: the kernel-weighted averaging is symmetric and its right-hand
        // side sums to zero, so the exact solution keeps the momentum. Without walls the system
        // is singular (a uniform velocity is free), and Jacobi-preconditioned CG moves that
        // component a little: 0.18 % of m N · 1 m/s here, hence the 0.5 % bound. The non-rigid
        // part of the field drops.
        let (before, after) = step(&METHOD, &peer(1.0), 0.01);
        let (l0, _, k0) = momenta(&before);
        let (l1, _, k1) = momenta(&after);
        let scale_l = before.mass[0] * before.len() as Real;
        assert!(
            (l1 - l0).length() < 5e-3 * scale_l,
            "linear momentum {l0} -> {l1}"
        );
        assert!(k1 < k0, "kinetic energy {k0} -> {k1}");
        let (fit0, fit1) = (non_rigid(&before), non_rigid(&after));
        assert!(fit1 < 0.7 * fit0, "non-rigid part {fit0} -> {fit1}");
    }
}
