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
use crate::viscosity::weiler2018::{Laplacian, Weights};
use crate::viscosity::{
    cg_settings, laplacian_coefficient, same_material_pairs, timed, MemberState, Members,
    MAX_ITERATIONS, REPORT, SLOT, TOLERANCE,
};
use crate::{Mat3, Real, Vec3};

/// θ, the share of the viscosity carried by the compact Morris Laplacian (see the module docs).
pub const STABILISATION: Real = 0.25;

pub const SPEC: MethodSpec = MethodSpec {
    name: "takahashi2015",
    doc: "Takahashi et al. 2015: the viscous stress of the velocity gradient solved implicitly (CG, two neighbour passes per product); no time-step limit of its own.",
    params: &[
        Param::real("dynamic_viscosity", "Pa·s", Range::NON_NEGATIVE, "Dynamic viscosity μ."),
        Param::flag(
            "no_slip",
            true,
            "Walls hold the fluid at their surface velocity (no slip); false = free slip.",
        ),
        TOLERANCE,
        MAX_ITERATIONS,
    ],
};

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

/// The registration of Takahashi 2015.
pub const METHOD: MaterialMethod = MaterialMethod {
    slot: &SLOT,
    spec: &SPEC,
    reports: &[REPORT],
    fields: &[],
    configure,
};

fn configure(a: &Args, _: &MaterialInfo) -> Result<Install, ParamError> {
    let params = Takahashi2015 {
        mu: a.real("dynamic_viscosity") as Real,
        no_slip: a.flag("no_slip"),
        tolerance: a.real("tolerance") as Real,
        max_iterations: a.count("max_iterations"),
    };
    Ok(Box::new(move |b, setup, index| {
        let stage = b.solve(|| Takahashi2015Viscosity {
            laplacian_coefficient: crate::with_kernel!(setup.kernel, setup.support, |k| {
                laplacian_coefficient(k, setup.spacing)
            }),
            ..Takahashi2015Viscosity::default()
        });
        stage.by_material.set(index, setup.materials.len(), params);
    }))
}

/// The implicit viscosity of every Takahashi 2015 material.
#[derive(Default, Clone, Debug)]
pub struct Takahashi2015Viscosity {
    by_material: ByMaterial<Takahashi2015>,
    /// The Morris Laplacian's lattice coefficient C (for the stabilisation).
    laplacian_coefficient: Real,
    members: Members,
    /// Last step's viscous velocity change per member (m/s), the warm start of the next solve.
    warm_start: MemberState,
    sys: TakahashiSystem,
}

impl Stage for Takahashi2015Viscosity {
    fn name(&self) -> &'static str {
        "takahashi2015"
    }

    fn state(
        &mut self,
        s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        self.members.state(s)?;
        self.warm_start.state(s)
    }

    fn permute(&mut self, perm: &[u32], p: &Particles) {
        self.warm_start
            .permute(&mut self.members, perm, p, &self.by_material);
    }

    fn retain(&mut self, keep: &[bool], p: &Particles) {
        self.warm_start
            .retain(&mut self.members, keep, p, &self.by_material);
    }

    fn estimated_bytes(&self, p: &Particles, sizes: &crate::stage::Sizes) -> usize {
        // The Morris part as Weiler 2018's, and its own pairs (index, m_j ∇W_ij), stresses and
        // two vectors per member.
        let (v, m) = (std::mem::size_of::<Vec3>(), std::mem::size_of::<Mat3>());
        let members = self.by_material.members(&p.material);
        let pairs = sizes.pairs_per_particle();
        members * (2 * pairs * (4 + v) + 5 * m + 8 * v + 12) + p.len() * 4
    }

    fn reports(&self) -> &'static [ReportSpec] {
        &[REPORT]
    }
}

impl VelocitySolve for Takahashi2015Viscosity {
    fn solve(&mut self, ctx: &StepContext, p: &mut Particles, run: &mut StageRun) {
        timed(run, || {
            crate::with_kernel!(ctx.kernel, ctx.support, |k| self.step(k, ctx, p))
        });
    }
}

/// Per-step arrays, kept for their allocations.
#[derive(Default, Clone, Debug)]
pub struct TakahashiSystem {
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

impl Takahashi2015Viscosity {
    /// Solve the implicit viscosity of every Takahashi 2015 material for a step of `ctx.dt`,
    /// replacing the accelerations `p.a` of their particles (through v* = v + Δt a) by
    /// (v_new − v)/Δt.
    fn step<K: Kernel>(
        &mut self,
        k: &K,
        ctx: &StepContext,
        p: &mut Particles,
    ) -> Option<SolveReport> {
        let (fb, b, per, dt) = (ctx.boundary_neighbors, ctx.boundary, ctx.periodic, ctx.dt);
        let by_material = &self.by_material;
        if by_material.is_empty() || dt <= 0.0 {
            return None;
        }
        let mat = &p.material;
        if !self.members.collect(mat, by_material) {
            return None;
        }
        self.warm_start.fit(self.members.len());
        let sys = &mut self.sys;
        let params = |i: usize| by_material.get(mat[i]).expect("a member's material");
        let cg_stop = cg_settings(by_material, |t| (t.tolerance, t.max_iterations));
        let (x, v, a, m, rho, rho0) = (&p.x, &p.v, &p.a, &p.mass, &p.density, &p.rest_density);
        let (members, local) = (&self.members.members, &self.members.local);

        same_material_pairs(
            members,
            mat,
            ctx.neighbors,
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
        let weights = Weights {
            c: self.laplacian_coefficient,
            mu: |i| STABILISATION * params(i).mu,
            mu_b: |i| {
                if params(i).no_slip {
                    STABILISATION * params(i).mu
                } else {
                    0.0
                }
            },
        };
        sys.laplacian.build(k, ctx, &self.members, p, weights);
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
        let warm = &self.warm_start.values;
        sys.solution.clear();
        sys.solution
            .extend(members.iter().zip(warm).map(|(&i, &w)| {
                let i = i as usize;
                v[i] + a[i] * dt + w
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
                        *y =
                            (q[l] - s.divergence(l) * dt) * s.mass[l] + s.laplacian.apply(q, l) * dt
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
        for (l, &i) in self.members.members.iter().enumerate() {
            let i = i as usize;
            let new = solution[l];
            self.warm_start.values[l] = new - (p.v[i] + p.a[i] * dt);
            p.a[i] = (new - p.v[i]) / dt;
        }
        self.sys.solution = solution;
        Some(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::viscosity::testing::{momenta, non_rigid, step};

    fn takahashi(mu: f64) -> Vec<(&'static str, f64)> {
        vec![
            ("dynamic_viscosity", mu),
            ("tolerance", 1e-6),
            ("max_iterations", 1000.0),
        ]
    }

    #[test]
    fn an_implicit_step_conserves_momentum_and_removes_shear() {
        // μ = 10⁵ Pa·s over 10 ms (ν Δt / d² = 1000): linear momentum is kept (pairwise forces),
        // kinetic energy drops, the non-rigid part of the field drops more than 10×. (The
        // stress divergence is not along x_ij, so angular momentum is not exactly kept.)
        let (before, after) = step(&METHOD, &takahashi(1e5), 0.01);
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
        let (before, after) = step(&METHOD, &takahashi(0.0), 0.01);
        for i in 0..before.len() {
            assert!((after.v[i] - before.v[i]).length() < 1e-5, "particle {i}");
        }
    }
}
