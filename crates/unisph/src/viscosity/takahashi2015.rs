//! Takahashi, Dobashi, Fujishiro, Nishita & Lin 2015, "Implicit formulation for SPH-based
//! viscous fluids" (METHODS.md §7.5): the viscous stress of the velocity gradient, made implicit.
//!
//! With the velocity gradient and the stress
//!
//!   G_i = (1/ρ_i) Σ_j m_j (v_j − v_i) ⊗ ∇W_ij,   τ_i = μ (G_i + G_iᵀ),
//!
//! the viscous acceleration is the symmetric SPH divergence a_i = Σ_j m_j (τ_i/ρ_i² + τ_j/ρ_j²)
//! ∇W_ij, over neighbours of the same material. Two neighbour passes per product (gradient,
//! then divergence): the stencil reaches 2h, as in the paper. This divergence is the negative
//! adjoint of this gradient in the mass inner product, Σ_i m_i v_i·a_i = −Σ_i V_i 2μ |sym G_i|²,
//! so backward Euler multiplied by m_i, m_i v_i − Δt m_i a_i(v) = m_i v*_i, is symmetric positive
//! definite and CG solves it exactly (SPlisHSPlasH takes ∇v with m_j/ρ_j, which is not quite
//! symmetric for uneven densities).
//!
//! Walls. SPlisHSPlasH adds an explicit friction for walls. Here walls take part in the implicit
//! gradient as fluid of mass ρ₀ V_b moving with the wall's surface velocity, with Morris's no-slip
//! factor β (`BoundarySet::no_slip_factor`): G_i gains (1/ρ_i) Σ_b β ρ₀V_b (v_b − v_i) ⊗ ∇W_ib.
//! The divergence gains the adjoint of its unknown part, (τ_i/ρ_i²) Σ_b β ρ₀V_b ∇W_ib, so the
//! system stays symmetric; the surface velocities enter the right-hand side. The paper's kernel
//! evaluation at predicted positions is not done (nor in SPlisHSPlasH); μ is dynamic, in Pa·s.
//!
//! Stabilisation. The gradient of a particle takes differences to its neighbours within h, so on
//! a particle lattice at h = 2d it cannot see a velocity that alternates from layer to layer: the
//! two neighbour passes couple layer k only to k ± 2, odd and even layers decouple, and such a
//! zig-zag is never damped (a Couette flow between plates at 20 layers settled into two
//! interleaved profiles, 1.7 mm/s apart). A share θ = `STABILISATION` of the viscosity is
//! therefore carried by the compact Morris-type Laplacian of `weiler2018` (its neighbours within
//! h, walls with Morris's no-slip factor), which is the same ν∇²v for smooth flows and damps the
//! zig-zag: the operator is (1 − θ) A_Takahashi + θ A_Morris, still symmetric. With
//! `STABILISATION` 0 this is the paper's method. The preconditioner is the block diagonal of
//! M + Δt θ K (the Morris part's blocks and the masses).

use rayon::prelude::*;

use crate::boundary::BoundarySet;
use crate::elasticity::outer;
use crate::kernel::Kernel;
use crate::linsolve::{pcg, CgWorkspace};
use crate::neighbors::NeighborList;
use crate::parallel::CHUNK;
use crate::particles::Particles;
use crate::periodic::Periodic;
use crate::pressure::SolveReport;
use crate::viscosity::weiler2018::Laplacian;
use crate::viscosity::ViscosityMethod;
use crate::{Mat3, Real, Vec3};

/// θ, the share of the viscosity carried by the compact Morris Laplacian (see the module docs).
pub const STABILISATION: Real = 0.25;

/// Parameters of one material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Takahashi2015 {
    /// Dynamic viscosity μ (Pa·s).
    pub mu: Real,
    /// Whether walls are no-slip (true) or free-slip.
    pub no_slip: bool,
    /// CG stops when ‖r‖ ≤ tolerance ‖b‖.
    pub tolerance: Real,
    pub max_iterations: u32,
}

/// Per-step arrays, kept for their allocations.
#[derive(Default, Clone, Debug)]
pub struct TakahashiSystem {
    members: Vec<u32>,
    local: Vec<u32>,
    offsets: Vec<u32>,
    /// (local neighbour, m_j ∇W_ij) per pair of same-material members.
    pairs: Vec<(u32, Vec3)>,
    /// Per member: Σ_b β ρ₀V_b ∇W_ib, and (1/ρ_i) Σ_b β ρ₀V_b v_b ⊗ ∇W_ib (the known gradient).
    wall: Vec<Vec3>,
    known: Vec<Mat3>,
    /// Per member: m_i, μ_i, 1/ρ_i.
    mass: Vec<Real>,
    mu: Vec<Real>,
    inv_rho: Vec<Real>,
    /// Per member: τ/ρ² of the current product.
    stress: Vec<Mat3>,
    rhs: Vec<Vec3>,
    solution: Vec<Vec3>,
    inverse_mass: Vec<Mat3>,
    laplacian: Laplacian,
    cg: CgWorkspace,
}

impl TakahashiSystem {
    /// τ_i/ρ_i² for velocities `q` (with the walls' known part when `known`).
    fn stresses(&mut self, q: &[Vec3], known: bool) {
        let (offsets, pairs, wall, known_g, mu, inv_rho) = (
            &self.offsets,
            &self.pairs,
            &self.wall,
            &self.known,
            &self.mu,
            &self.inv_rho,
        );
        self.stress.resize(q.len(), Mat3::ZERO);
        self.stress
            .par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(l, s)| {
                let ql = q[l];
                let mut g = Mat3::ZERO;
                for &(j, mg) in &pairs[offsets[l] as usize..offsets[l + 1] as usize] {
                    g += outer(q[j as usize] - ql, mg);
                }
                g -= outer(ql, wall[l]);
                g *= inv_rho[l];
                if known {
                    g += known_g[l];
                }
                *s = (g + g.transpose()) * (mu[l] * inv_rho[l] * inv_rho[l]);
            });
    }

    /// a_i from the stresses in `self.stress`.
    fn divergence(&self, l: usize) -> Vec3 {
        let s = self.stress[l];
        let mut a = s * self.wall[l];
        for &(j, mg) in &self.pairs[self.offsets[l] as usize..self.offsets[l + 1] as usize] {
            a += (s + self.stress[j as usize]) * mg;
        }
        a
    }
}

/// Solve the implicit viscosity of every Takahashi 2015 material for a step of `dt`, replacing
/// the accelerations `p.a` of their particles (through v* = v + Δt a) by (v_new − v)/Δt.
#[allow(clippy::too_many_arguments)]
pub fn solve<K: Kernel>(
    k: &K,
    methods: &[ViscosityMethod],
    p: &mut Particles,
    ff: &NeighborList,
    fb: &NeighborList,
    b: &BoundarySet,
    per: &Periodic,
    c: Real,
    dt: Real,
    sys: &mut TakahashiSystem,
) -> Option<SolveReport> {
    let by_material = super::per_material(methods, |m| match m {
        ViscosityMethod::Takahashi2015(t) => Some(*t),
        _ => None,
    });
    if by_material.iter().all(Option::is_none) || dt <= 0.0 {
        return None;
    }
    let mat = &p.material;
    // Taken out of `sys` for the solve, which borrows `sys` mutably in its product.
    let (mut members_v, mut local_v) = (
        std::mem::take(&mut sys.members),
        std::mem::take(&mut sys.local),
    );
    let uses = |m: usize| by_material[m].is_some();
    if !super::collect_members(mat, uses, &mut members_v, &mut local_v) {
        sys.members = members_v;
        sys.local = local_v;
        return None;
    }
    let params = |i: usize| by_material[mat[i] as usize].expect("a member's material");
    let cg_stop = super::cg_settings(&by_material, |t| (t.tolerance, t.max_iterations));
    let (x, v, a, m, rho, rho0) = (&p.x, &p.v, &p.a, &p.mass, &p.density, &p.rest_density);
    let (members, local) = (&members_v, &local_v);

    super::same_material_pairs(
        members,
        mat,
        ff,
        &mut sys.offsets,
        &mut sys.pairs,
        |i, j| (local[j], k.grad(per.delta(x[i], x[j])) * m[j]),
    );
    let walls: Vec<(Vec3, Mat3)> = members
        .par_iter()
        .with_min_len(CHUNK)
        .map(|&i| {
            let i = i as usize;
            let (mut sum, mut known) = (Vec3::ZERO, Mat3::ZERO);
            if params(i).no_slip {
                for &bj in fb.of(i) {
                    let bj = bj as usize;
                    let xib = per.delta(x[i], b.x[bj]);
                    let mg = k.grad(xib) * (b.no_slip_factor(bj, xib) * rho0[i] * b.volume[bj]);
                    sum += mg;
                    known += outer(b.velocity(bj), mg);
                }
            }
            (sum, known * (1.0 / rho[i]))
        })
        .collect();
    sys.wall.clear();
    sys.wall.extend(walls.iter().map(|w| w.0));
    sys.known.clear();
    sys.known.extend(walls.iter().map(|w| w.1));
    sys.mass.clear();
    sys.mass.extend(members.iter().map(|&i| m[i as usize]));
    sys.mu.clear();
    sys.mu.extend(
        members
            .iter()
            .map(|&i| (1.0 - STABILISATION) * params(i as usize).mu),
    );
    sys.laplacian.build(
        k,
        members,
        local,
        p,
        ff,
        fb,
        b,
        per,
        c,
        |i| STABILISATION * params(i).mu,
        |i| {
            if params(i).no_slip {
                STABILISATION * params(i).mu
            } else {
                0.0
            }
        },
    );
    sys.inv_rho.clear();
    sys.inv_rho
        .extend(members.iter().map(|&i| 1.0 / rho[i as usize]));
    sys.inverse_mass.clear();
    let lap = &sys.laplacian;
    sys.inverse_mass.extend(
        sys.mass
            .iter()
            .enumerate()
            .map(|(l, &m)| (Mat3::from_diagonal(Vec3::splat(m)) + lap.block(l) * dt).inverse()),
    );

    // b = M v* + Δt M a(known wall velocities alone).
    let zero = vec![Vec3::ZERO; members.len()];
    sys.stresses(&zero, true);
    let rhs: Vec<Vec3> = (0..members.len())
        .into_par_iter()
        .with_min_len(CHUNK)
        .map(|l| {
            let i = members[l] as usize;
            (v[i] + a[i] * dt + sys.divergence(l) * dt) * m[i] + sys.laplacian.drag[l] * dt
        })
        .collect();
    sys.rhs = rhs;
    sys.solution.clear();
    sys.solution.extend(members.iter().map(|&i| {
        let i = i as usize;
        v[i] + a[i] * dt + p.viscosity_warm_start[i]
    }));
    let mut solution = std::mem::take(&mut sys.solution);
    let (rhs, inverse_mass) = (
        std::mem::take(&mut sys.rhs),
        std::mem::take(&mut sys.inverse_mass),
    );
    let mut cg = std::mem::take(&mut sys.cg);
    let report = {
        let apply = |q: &[Vec3], y: &mut [Vec3]| {
            sys.stresses(q, false);
            let s = &*sys;
            y.par_iter_mut()
                .with_min_len(CHUNK)
                .enumerate()
                .for_each(|(l, y)| {
                    *y = (q[l] - s.divergence(l) * dt) * s.mass[l] + s.laplacian.apply(q, l) * dt
                });
        };
        pcg(
            apply,
            Some(&inverse_mass),
            &rhs,
            &mut solution,
            cg_stop,
            None,
            &mut cg,
        )
    };
    sys.cg = cg;
    sys.rhs = rhs;
    sys.inverse_mass = inverse_mass;
    for (l, &i) in members.iter().enumerate() {
        let i = i as usize;
        let new = solution[l];
        p.viscosity_warm_start[i] = new - (p.v[i] + p.a[i] * dt);
        p.a[i] = (new - p.v[i]) / dt;
    }
    sys.solution = solution;
    sys.members = members_v;
    sys.local = local_v;
    Some(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::viscosity::testing::{momenta, non_rigid, step};

    fn takahashi(mu: Real) -> ViscosityMethod {
        ViscosityMethod::Takahashi2015(Takahashi2015 {
            mu,
            no_slip: true,
            tolerance: 1e-6,
            max_iterations: 1000,
        })
    }

    #[test]
    fn an_implicit_step_conserves_momentum_and_removes_shear() {
        // μ = 10⁵ Pa·s over 10 ms (ν Δt / d² = 1000): linear momentum is kept (pairwise forces),
        // kinetic energy drops, the non-rigid part of the field drops more than 10×. (The
        // stress divergence is not along x_ij, so angular momentum is not exactly kept.)
        let (before, after) = step(takahashi(1e5), 0.01);
        let (l0, _, k0) = momenta(&before);
        let (l1, _, k1) = momenta(&after);
        let scale_l = before.mass[0] * before.len() as Real;
        assert!(
            (l1 - l0).length() < 1e-4 * scale_l,
            "linear momentum {l0} -> {l1}"
        );
        assert!(k1 < k0, "kinetic energy {k0} -> {k1}");
        let (fit0, fit1) = (non_rigid(&before), non_rigid(&after));
        assert!(fit1 < 0.1 * fit0, "non-rigid part {fit0} -> {fit1}");
    }

    #[test]
    fn zero_viscosity_leaves_the_velocities_alone() {
        let (before, after) = step(takahashi(0.0), 0.01);
        for i in 0..before.len() {
            assert!((after.v[i] - before.v[i]).length() < 1e-5, "particle {i}");
        }
    }
}
