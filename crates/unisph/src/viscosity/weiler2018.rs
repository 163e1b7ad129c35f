//! Weiler, Koschier, Brand & Bender 2018, "A physically consistent implicit viscosity solver for
//! SPH fluids" (METHODS.md §7.6): the Morris-type Laplacian of `standard`, made implicit.
//!
//! With dynamic viscosity μ (Pa·s) the viscous acceleration of particle i is
//!
//!   a_i = (2(d+2) μ/ρ_i) Σ_j V_j (v_ij·x_ij)/(|x_ij|² + 0.01h²) ∇W_ij + (wall part),
//!
//! V_j = m_j/ρ_j, over neighbours of the same material, and the wall part is the same with
//! μ_b, the Akinci/lattice volume ρ₀_i V_b/ρ_i and walls at rest (v_b = 0). Backward Euler,
//! v = v* + Δt a(v), multiplied by m_i, is the symmetric positive definite system
//!
//!   m_i v_i + Δt Σ_j (u_ij·(v_i − v_j)) u_ij + Δt B_i v_i = m_i v*_i,
//!
//! where u_ij = x_ij √w_ij with w_ij = −2(d+2) μ V_i V_j w'(r)/(r (r² + 0.01h²)) ≥ 0 (w' ≤ 0),
//! symmetric in i and j, and B_i = Σ_b w_ib x_ib x_ibᵀ. It is solved matrix-free by CG with its
//! 3×3 diagonal blocks as preconditioner (block Jacobi, as in the paper), warm-started from
//! v* plus the last step's viscous velocity change. The result enters as the acceleration
//! (v − vⁿ)/Δt, so the pressure solve that follows sees the viscous velocities. Pairwise along
//! x_ij, it conserves linear and angular momentum. There is no viscous time-step limit.
//!
//! μ is dynamic, in Pa·s (SPlisHSPlasH's `viscosity` for this method has been kinematic in some
//! versions and dynamic in others; here there is one unit).

use rayon::prelude::*;

use crate::kernel::Kernel;
use crate::linsolve::{pcg, CgWorkspace};
use crate::parallel::CHUNK;
use crate::params::{Args, MethodSpec, Param, ParamError, Range};
use crate::particles::Particles;
use crate::report::ReportSpec;
use crate::stage::{
    ByMaterial, Install, MaterialInfo, MaterialMethod, Stage, StageRun, StepContext, VelocitySolve,
};
use crate::viscosity::{
    cg_settings, laplacian_coefficient, same_material_pairs, timed, MemberState, Members,
    MAX_ITERATIONS, REPORT, SLOT, TOLERANCE,
};
use crate::{Mat3, Real, Vec3};

pub const SPEC: MethodSpec = MethodSpec {
    name: "weiler2018",
    doc: "Weiler et al. 2018: the standard Laplacian solved implicitly (CG, block Jacobi); for high viscosity, with no time-step limit of its own.",
    params: &[
        Param::real(
            "dynamic_viscosity",
            "Pa·s",
            Range::NON_NEGATIVE,
            "Dynamic viscosity μ; water 1e-3, honey 2–10, pitch ≫ 1e3.",
        ),
        Param::real(
            "boundary_viscosity",
            "Pa·s",
            Range::NON_NEGATIVE,
            "Dynamic viscosity against walls μ_b; 0 = free slip.",
        )
        .default(0.0),
        TOLERANCE,
        MAX_ITERATIONS,
    ],
};

/// Parameters of one material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weiler2018 {
    /// Dynamic viscosity μ (Pa·s).
    pub mu: Real,
    /// Dynamic viscosity against walls μ_b (Pa·s); 0 = free slip.
    pub boundary_mu: Real,
    /// CG stops when ‖r‖ ≤ tolerance ‖b‖ (b = M v*).
    pub tolerance: Real,
    pub max_iterations: u32,
}

/// The registration of Weiler 2018.
pub const METHOD: MaterialMethod = MaterialMethod {
    slot: &SLOT,
    spec: &SPEC,
    reports: &[REPORT],
    fields: &[],
    configure,
};

fn configure(a: &Args, _: &MaterialInfo) -> Result<Install, ParamError> {
    let params = Weiler2018 {
        mu: a.real("dynamic_viscosity") as Real,
        boundary_mu: a.real("boundary_viscosity") as Real,
        tolerance: a.real("tolerance") as Real,
        max_iterations: a.count("max_iterations"),
    };
    Ok(Box::new(move |b, setup, index| {
        let stage = b.solve(|| Weiler2018Viscosity {
            laplacian_coefficient: crate::with_kernel!(setup.kernel, setup.support, |k| {
                laplacian_coefficient(k, setup.spacing)
            }),
            ..Weiler2018Viscosity::default()
        });
        stage.by_material.set(index, setup.materials.len(), params);
    }))
}

/// The implicit viscosity of every Weiler 2018 material.
#[derive(Default, Clone, Debug)]
pub struct Weiler2018Viscosity {
    by_material: ByMaterial<Weiler2018>,
    /// The Morris Laplacian's lattice coefficient C.
    laplacian_coefficient: Real,
    /// Particles of its materials, in particle order.
    members: Members,
    /// Last step's viscous velocity change per member (m/s), the warm start of the next solve.
    warm_start: MemberState,
    /// The operator K of the pair and wall terms.
    laplacian: Laplacian,
    /// m_i per member.
    mass: Vec<Real>,
    rhs: Vec<Vec3>,
    solution: Vec<Vec3>,
    inverse_blocks: Vec<Mat3>,
    cg: CgWorkspace,
}

impl Stage for Weiler2018Viscosity {
    fn name(&self) -> &'static str {
        "weiler2018"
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
        // The fluid's mean neighbour count in pairs of (index, u_ij), two blocks and six vectors per member, and its index.
        let (v, m) = (std::mem::size_of::<Vec3>(), std::mem::size_of::<Mat3>());
        let members = self.by_material.members(&p.material);
        members * (sizes.pairs_per_particle() * (4 + v) + 2 * m + 6 * v + 12) + p.len() * 4
    }

    fn reports(&self) -> &'static [ReportSpec] {
        &[REPORT]
    }
}

impl VelocitySolve for Weiler2018Viscosity {
    fn solve(&mut self, ctx: &StepContext, p: &mut Particles, run: &mut StageRun) {
        timed(run, || {
            crate::with_kernel!(ctx.kernel, ctx.support, |k| self.step(k, ctx, p))
        });
    }
}

/// The viscosities of the Morris Laplacian: the lattice coefficient C, μ and μ_b per particle.
pub(crate) struct Weights<F, G> {
    pub c: Real,
    pub mu: F,
    pub mu_b: G,
}

/// The dissipation operator K of the Morris-type Laplacian over a set of members: with it the
/// viscous acceleration is a = M⁻¹ (f − K v), where
///
///   (K v)_i = Σ_j (u_ij·(v_i − v_j)) u_ij + B_i v_i,   f_i = Σ_b w_ib (x_ib·v_b) x_ib,
///
/// u_ij = x_ij √w_ij, w_ij = −C μ V_i V_j w'(r)/(r (r² + 0.01h²)) ≥ 0 for neighbours of the same
/// material, B_i = Σ_b w_ib x_ib x_ibᵀ with μ_b, the Akinci/lattice volume ρ₀V_b/ρ_i and
/// Morris's no-slip factor β_ib, and v_b the walls' surface velocities. K is symmetric positive
/// semi-definite. Shared by Weiler 2018 and the stabilisation of Takahashi 2015.
#[derive(Default, Clone, Debug)]
pub(crate) struct Laplacian {
    /// Pairs of each member: offsets into `pairs` (local neighbour index, u_ij).
    offsets: Vec<u32>,
    pairs: Vec<(u32, Vec3)>,
    /// B_i and f_i per member.
    walls: Vec<Mat3>,
    pub(crate) drag: Vec<Vec3>,
}

impl Laplacian {
    /// Build K and f for the members with per-particle μ and μ_b (Pa·s) and the lattice
    /// coefficient, `weights`.
    pub(crate) fn build<K: Kernel>(
        &mut self,
        k: &K,
        ctx: &StepContext,
        members: &Members,
        p: &Particles,
        weights: Weights<impl Fn(usize) -> Real + Sync, impl Fn(usize) -> Real + Sync>,
    ) {
        let (ff, fb, b, per) = (
            ctx.neighbors,
            ctx.boundary_neighbors,
            ctx.boundary,
            ctx.periodic,
        );
        let (local, c, mu, mu_b) = (&members.local, weights.c, weights.mu, weights.mu_b);
        let members = &members.members;
        let h = k.support();
        let eps = 0.01 * h * h;
        let (x, m, rho, rho0, mat) = (&p.x, &p.mass, &p.density, &p.rest_density, &p.material);
        let volume = |i: usize| m[i] / rho[i];
        // w'(r)/(r (r² + 0.01h²)), ≤ 0.
        let weight = |d: Vec3| {
            let r2 = d.length_squared();
            let r = r2.sqrt();
            k.dw(r) / (r.max(1e-9) * (r2 + eps))
        };
        // u_ij in neighbour-list order.
        let mu_b = &mu_b;
        same_material_pairs(
            members,
            mat,
            ff,
            &mut self.offsets,
            &mut self.pairs,
            |i, j| {
                let d = per.delta(x[i], x[j]);
                let w = -c * mu(i) * volume(i) * volume(j) * weight(d);
                (local[j], d * w.max(0.0).sqrt())
            },
        );
        let walls: Vec<(Mat3, Vec3)> = members
            .par_iter()
            .with_min_len(CHUNK)
            .map(|&i| {
                let i = i as usize;
                let mu_b = mu_b(i);
                let (mut wall, mut drag) = (Mat3::ZERO, Vec3::ZERO);
                if mu_b > 0.0 {
                    let vi = volume(i);
                    for &bj in fb.of(i) {
                        let bj = bj as usize;
                        let d = per.delta(x[i], b.x[bj]);
                        let vb = rho0[i] * b.volume[bj] / rho[i];
                        let w =
                            (-c * mu_b * vi * vb * weight(d)).max(0.0) * b.no_slip_factor(bj, d);
                        wall += crate::elasticity::outer(d, d * w);
                        drag += d * (w * d.dot(b.velocity(bj)));
                    }
                }
                (wall, drag)
            })
            .collect();
        self.walls.clear();
        self.walls.extend(walls.iter().map(|w| w.0));
        self.drag.clear();
        self.drag.extend(walls.iter().map(|w| w.1));
    }

    #[inline(always)]
    fn row(&self, l: usize) -> &[(u32, Vec3)] {
        &self.pairs[self.offsets[l] as usize..self.offsets[l + 1] as usize]
    }

    /// (K q)_l.
    #[inline(always)]
    pub(crate) fn apply(&self, q: &[Vec3], l: usize) -> Vec3 {
        let ql = q[l];
        let mut acc = self.walls[l] * ql;
        for &(j, u) in self.row(l) {
            acc += u * u.dot(ql - q[j as usize]);
        }
        acc
    }

    /// K's 3×3 diagonal block of member l.
    pub(crate) fn block(&self, l: usize) -> Mat3 {
        let mut block = self.walls[l];
        for &(_, u) in self.row(l) {
            block += crate::elasticity::outer(u, u);
        }
        block
    }
}

impl Weiler2018Viscosity {
    /// Solve the implicit viscosity of every Weiler 2018 material for a step of `ctx.dt`,
    /// replacing the accelerations `p.a` of their particles (explicit ones included, through
    /// v* = v + Δt a) by (v_new − v)/Δt. None if no particle uses it.
    fn step<K: Kernel>(
        &mut self,
        k: &K,
        ctx: &StepContext,
        p: &mut Particles,
    ) -> Option<crate::report::SolveReport> {
        let dt = ctx.dt;
        let by_material = &self.by_material;
        if by_material.is_empty() || dt <= 0.0 {
            return None;
        }
        let mat = &p.material;
        if !self.members.collect(mat, by_material) {
            return None;
        }
        self.warm_start.fit(self.members.len());
        let cg = cg_settings(by_material, |w| (w.tolerance, w.max_iterations));
        let (v, a, m) = (&p.v, &p.a, &p.mass);
        let mu = |i: usize| by_material.get(mat[i]).map_or(0.0, |w| w.mu);
        let mu_b = |i: usize| by_material.get(mat[i]).map_or(0.0, |w| w.boundary_mu);
        let c = self.laplacian_coefficient;
        self.laplacian
            .build(k, ctx, &self.members, p, Weights { c, mu, mu_b });
        let (members, lap) = (&self.members.members, &self.laplacian);
        self.mass.clear();
        self.mass.extend(members.iter().map(|&i| m[i as usize]));
        let predicted = |i: usize| v[i] + a[i] * dt;
        self.rhs.clear();
        self.rhs.par_extend(
            members
                .par_iter()
                .with_min_len(CHUNK)
                .zip(lap.drag.par_iter())
                .map(|(&i, &drag)| predicted(i as usize) * m[i as usize] + drag * dt),
        );
        let warm = &self.warm_start.values;
        self.solution.clear();
        self.solution.par_extend(
            members
                .par_iter()
                .zip(warm.par_iter())
                .with_min_len(CHUNK)
                .map(|(&i, &w)| predicted(i as usize) + w),
        );
        let mass = &self.mass;
        self.inverse_blocks.clear();
        self.inverse_blocks.par_extend(
            (0..members.len())
                .into_par_iter()
                .with_min_len(CHUNK)
                .map(|l| (Mat3::from_diagonal(Vec3::splat(mass[l])) + lap.block(l) * dt).inverse()),
        );
        let apply = |q: &[Vec3], y: &mut [Vec3]| {
            y.par_iter_mut()
                .with_min_len(CHUNK)
                .enumerate()
                .for_each(|(l, y)| *y = q[l] * mass[l] + lap.apply(q, l) * dt);
        };
        let report = pcg(
            apply,
            Some(&self.inverse_blocks),
            &self.rhs,
            &mut self.solution,
            cg,
            None,
            &mut self.cg,
        );
        for (l, &i) in members.iter().enumerate() {
            let i = i as usize;
            let new = self.solution[l];
            self.warm_start.values[l] = new - (p.v[i] + p.a[i] * dt);
            p.a[i] = (new - p.v[i]) / dt;
        }
        Some(report)
    }
}

#[cfg(test)]
mod tests {
    use crate::viscosity::testing::{momenta, non_rigid, step};
    use crate::Real;

    fn weiler(mu: f64) -> Vec<(&'static str, f64)> {
        vec![
            ("dynamic_viscosity", mu),
            ("tolerance", 1e-6),
            ("max_iterations", 500.0),
        ]
    }

    #[test]
    fn an_implicit_step_conserves_momentum_and_angular_momentum_and_dissipates() {
        // μ = 10⁵ Pa·s over 10 ms: ν Δt / d² = 1000, far past the explicit limit of 0.125 (the
        // non-rigid part drops 19× at 10⁴ Pa·s, > 20× here).
        let (before, after) = step(&super::METHOD, &weiler(1e5), 0.01);
        let (l0, a0, k0) = momenta(&before);
        let (l1, a1, k1) = momenta(&after);
        let scale_l = before.mass[0] * before.len() as Real;
        assert!(
            (l1 - l0).length() < 1e-4 * scale_l,
            "linear momentum {l0} -> {l1}"
        );
        assert!(
            (a1 - a0).length() < 1e-4 * a0.length().max(scale_l * 0.1),
            "angular momentum {a0} -> {a1}"
        );
        assert!(k1 < k0, "kinetic energy {k0} -> {k1}");
        // Shear is removed but a rigid motion is not: what is left of the velocity field beyond
        // its best-fitting rigid motion V + ω × (x − c) drops by more than 20×.
        let (fit0, fit1) = (non_rigid(&before), non_rigid(&after));
        assert!(fit1 < 0.05 * fit0, "non-rigid part {fit0} -> {fit1}");
    }

    #[test]
    fn zero_viscosity_leaves_the_velocities_alone() {
        let (before, after) = step(&super::METHOD, &weiler(0.0), 0.01);
        for i in 0..before.len() {
            assert!((after.v[i] - before.v[i]).length() < 1e-5, "particle {i}");
        }
    }
}
