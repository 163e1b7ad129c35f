//! Peer, Gissler, Band & Teschner 2018, "An implicit SPH formulation for incompressible linearly
//! elastic solids", Computer Graphics Forum 37(6) (METHODS.md §8.1).
//!
//! Per step: rotations R_s extracted from the corrected deformation gradient (Müller 2016,
//! warm-started), corotated strain ε = sym(F) − I, stress P = 2μ ε + λ tr ε I, the zero-energy-mode
//! correction (`zero_energy.rs`), and an implicit Euler step with the rotations frozen, in which
//! the force is affine in the positions:
//! (M − Δt² K) v = M (v + Δt a_other) + Δt (f(x) + f_zero-energy), K = ∂f/∂x. K is minus the
//! Hessian of a convex quadratic energy, so the matrix is symmetric positive definite as it stands
//! (no mass scaling needed) and is solved matrix-free by CG with a 3×3 block-Jacobi
//! preconditioner. Fixed particles are Dirichlet rows: their velocity is zero and drops out of the
//! other rows, which keeps the matrix symmetric. The zero-energy springs enter the matrix too,
//! which makes them unconditionally stable (see `zero_energy.rs`).

use rayon::prelude::*;

use super::algebra::{extract_rotation, outer, trace};
use super::zero_energy::{pair_error, spring, spring_block};
use super::{
    von_mises, zero_energy_stiffness, Elastic, ElasticModel, ElasticSolids, Gathered, Group,
    Plastic, Solids, POISSON_RATIO, REPORT, SLOT, YOUNGS_MODULUS,
};
use crate::linsolve::{pcg, CgSettings, CgWorkspace};
use crate::parallel::CHUNK;
use crate::params::{Args, MethodSpec, Param, ParamError, Range};
use crate::profile::Profile;
use crate::report::SolveReport;
use crate::stage::{ByMaterial, Install, MaterialInfo, MaterialMethod};
use crate::{Mat3, Mat3A, Quat, Real, Vec3, Vec3A};

pub const SPEC: MethodSpec = MethodSpec {
    name: "peer2018",
    doc: "Peer, Gissler, Band & Teschner 2018: implicit corotated linear elasticity, solved by CG each step; stable at the pressure solver's time step.",
    params: &[
        YOUNGS_MODULUS,
        POISSON_RATIO,
        zero_energy_stiffness(0.1),
        Param::real(
            "tolerance",
            "1",
            Range::TOLERANCE,
            "CG stops when the residual is below this fraction of the right-hand side.",
        )
        .default(1e-4),
        Param::count("max_iterations", 100, 1, "Most CG iterations per step."),
        Param::flag(
            "preconditioner",
            true,
            "Precondition the CG with its 3×3 diagonal blocks (block Jacobi).",
        ),
        Param::flag(
            "rotation_extraction",
            true,
            "Extract per-particle rotations (the corotated formulation). Off, the model is plain linear elasticity, which deforms under rotation: for demonstrations only.",
        ),
    ],
};

/// Iterations of the rotation extraction per step (warm-started, METHODS.md §8.1).
const ROTATION_ITERATIONS: u32 = 10;

/// Parameters of the Peer 2018 model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Peer2018 {
    pub elastic: Elastic,
    /// CG stops at ‖r‖ ≤ tolerance (‖M v*‖ + Δt ‖f‖), the sizes of the right-hand side's two
    /// parts (SPlisHSPlasH: 1e-4 of ‖b‖ itself).
    pub tolerance: Real,
    pub max_iterations: u32,
    /// 3×3 block-Jacobi preconditioning of the CG (SPlisHSPlasH uses none).
    pub preconditioner: bool,
    /// Extract rotations (the corotated formulation); off, R = I: plain linear elasticity, which
    /// is not invariant under rotation. For demonstrations and tests.
    pub rotation_extraction: bool,
}

impl Peer2018 {
    pub fn new(elastic: Elastic) -> Self {
        Self {
            elastic,
            tolerance: 1e-4,
            max_iterations: 100,
            preconditioner: true,
            rotation_extraction: true,
        }
    }
}

/// The registration of Peer 2018.
pub const METHOD: MaterialMethod = MaterialMethod {
    slot: &SLOT,
    spec: &SPEC,
    reports: &[REPORT],
    fields: &[],
    configure,
};

fn configure(a: &Args, _: &MaterialInfo) -> Result<Install, ParamError> {
    let params = Peer2018 {
        elastic: Elastic::from_args(a),
        tolerance: a.real("tolerance") as Real,
        max_iterations: a.count("max_iterations"),
        preconditioner: a.flag("preconditioner"),
        rotation_extraction: a.flag("rotation_extraction"),
    };
    Ok(Box::new(move |b, setup, index| {
        b.solve(ElasticSolids::default)
            .model::<Implicit>(index, setup.materials.len())
            .set(index, setup.materials.len(), params);
    }))
}

/// Corotated linear stress P = μ (G + Gᵀ) + λ tr(G) I of the displacement gradient G = F − I.
#[inline(always)]
fn stress(g: Mat3, mu: Real, lambda: Real) -> Mat3 {
    (g + g.transpose()) * mu + Mat3::from_diagonal(Vec3::splat(lambda * trace(g)))
}

/// The constants of the implicit matrix M − Δt² K.
#[derive(Clone, Copy, Debug)]
struct Operator {
    mu: Real,
    lambda: Real,
    dt: Real,
    /// 2 α E: the zero-energy springs' stiffness per unit pair weight and volume.
    spring: Real,
}

/// The implicit step of every Peer 2018 material, with its state: rotations, the accelerations
/// that warm-start the CG, the rest blocks of the preconditioner and the solve's scratch.
#[derive(Default)]
pub struct Implicit {
    by_material: ByMaterial<Peer2018>,
    /// Rotation R per solid, the warm start of the next extraction.
    pub rotation: Vec<Quat>,
    /// Each solid's acceleration from the last implicit step and from the one before, and the
    /// last step's Δt (s): the warm start of the next step extrapolates them.
    last_acceleration: Vec<Option<Vec3>>,
    previous_acceleration: Vec<Option<Vec3>>,
    last_dt: Real,
    /// The diagonal blocks at rest, without mass and Δt: the elastic part and the zero-energy
    /// springs' (see `rest_blocks`).
    rest_blocks: Vec<(Mat3, Mat3)>,
    /// R L per solid.
    rotated_correction: Vec<Mat3>,
    /// Current direction of each rest pair, frozen over the implicit step (zero-energy springs).
    pair_direction: Vec<Vec3>,
    rhs: Vec<Vec3>,
    solution: Vec<Vec3>,
    inverse_blocks: Vec<Mat3>,
    cg: CgWorkspace,
}

impl Implicit {
    fn set(&mut self, index: u16, materials: usize, params: Peer2018) {
        self.by_material.set(index, materials, params);
    }
}

impl ElasticModel for Implicit {
    fn state(
        &mut self,
        s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        let n = self.rotation.len();
        s.sized("peer2018/rotation", &mut self.rotation, n)?;
        s.sized("peer2018/last_acceleration", &mut self.last_acceleration, n)?;
        s.sized(
            "peer2018/previous_acceleration",
            &mut self.previous_acceleration,
            n,
        )?;
        s.value("peer2018/last_dt", &mut self.last_dt)?;
        let blocks = self.rest_blocks.len();
        s.sized("peer2018/rest_blocks", &mut self.rest_blocks, blocks)
    }

    fn setup(&mut self, solids: &Solids) {
        let n = solids.len();
        self.rotation = vec![Quat::IDENTITY; n];
        self.last_acceleration = vec![None; n];
        self.previous_acceleration = vec![None; n];
        self.rest_blocks = self.rest_blocks(solids);
    }

    fn step(
        &mut self,
        solids: &Solids,
        group: &Group,
        g: &mut Gathered,
        dt: Real,
        plastic: Option<Plastic>,
        prof: &mut Profile,
    ) -> Option<SolveReport> {
        let method = self.by_material.get(group.material)?;
        let n = solids.len();
        for m in [&mut self.rotated_correction, &mut self.inverse_blocks] {
            m.resize(n, Mat3::IDENTITY);
        }
        for v in [&mut self.rhs, &mut self.solution] {
            v.resize(n, Vec3::ZERO);
        }
        Some(self.implicit_step(solids, group.range(), &method, g, dt, plastic, prof))
    }

    /// The rebuilt bodies rest in world axes: their rotations start again from the identity.
    fn reshaped(&mut self, solids: &Solids, bodies: &[u32]) {
        for (s, q) in self.rotation.iter_mut().enumerate() {
            if bodies.contains(&solids.body[s]) {
                *q = Quat::IDENTITY;
            }
        }
        self.rest_blocks = self.rest_blocks(solids);
    }

    fn bytes(&self, solids: usize, pairs: usize) -> usize {
        let (v, m) = (std::mem::size_of::<Vec3>(), std::mem::size_of::<Mat3>());
        // R, two accelerations, rest blocks (2), R L, rhs, solution, blocks, CG (4); a
        // direction per pair
        solids * (std::mem::size_of::<Quat>() + 2 * (v + 4) + 2 * m + m + 2 * v + m + 4 * v)
            + pairs * v
    }
}

impl Implicit {
    /// The implicit step of the solids `range`: replaces their accelerations in `g.a` by
    /// (v_new − v)/Δt. The report's error is ‖r‖/‖b‖, as SPlisHSPlasH measures it.
    #[allow(clippy::too_many_arguments)]
    fn implicit_step(
        &mut self,
        solids: &Solids,
        range: std::ops::Range<usize>,
        method: &Peer2018,
        g: &mut Gathered,
        dt: Real,
        plastic: Option<Plastic>,
        prof: &mut Profile,
    ) -> SolveReport {
        let (mu, lambda) = method.elastic.lame();
        prof.time("elasticity/rotations and stress", || {
            self.corotate(solids, method, mu, lambda, range.clone(), g)
        });
        if let Some(plastic) = plastic {
            // The plastic stress is constant over the step: it enters the explicit force only.
            prof.time("elasticity/plastic return", || {
                von_mises::plastic_stress(
                    &plastic.rule,
                    (mu, lambda),
                    plastic.points,
                    range.clone(),
                    &g.deformation,
                    &self.rotation,
                    &self.rotated_correction,
                    &mut g.q,
                    dt,
                )
            });
        }
        let alpha_e = method.elastic.zero_energy_stiffness * method.elastic.youngs_modulus;
        prof.time("elasticity/forces", || {
            self.forces_and_directions(solids, alpha_e, range.clone(), g)
        });
        let (mut momentum, mut impulse, mut rhs) = (0.0f64, 0.0f64, 0.0f64);
        for s in range.clone() {
            let predicted = g.v[s] + g.a[s] * dt;
            // Warm start: the total acceleration (elastic part included) extrapolated linearly
            // from the last two steps; the last one on the second step, v + Δt a_other on the
            // first. On the beam bench this takes CG from 7.6 to 5.7 iterations a step against
            // the last acceleration alone.
            let a = match (self.last_acceleration[s], self.previous_acceleration[s]) {
                (Some(a1), Some(a0)) => a1 + (a1 - a0) * (dt / self.last_dt),
                (Some(a1), None) => a1,
                _ => g.a[s],
            };
            let guess = g.v[s] + a * dt;
            (self.rhs[s], self.solution[s]) = if solids.fixed[s] {
                (Vec3::ZERO, Vec3::ZERO)
            } else {
                momentum += (predicted * solids.mass[s]).length_squared() as f64;
                impulse += (g.force[s] * dt).length_squared() as f64;
                let b = predicted * solids.mass[s] + g.force[s] * dt;
                rhs += b.length_squared() as f64;
                (b, guess)
            };
        }
        // Convergence is measured against the sizes of the right-hand side's two parts, not of
        // their sum: in a solid at rest under load the elastic impulse cancels the predicted
        // momentum, their sum is a tiny imbalance, and single precision cannot meet a tolerance
        // relative to it (the cantilever stalled at 1e-3 of it for 100 iterations).
        let scale = momentum.sqrt() + impulse.sqrt();
        let op = Operator {
            mu,
            lambda,
            dt,
            spring: 2.0 * alpha_e,
        };
        if method.preconditioner {
            let mut blocks = std::mem::take(&mut self.inverse_blocks);
            prof.time("elasticity/preconditioner", || {
                self.rotated_rest_blocks(solids, &op, range.clone(), &mut blocks)
            });
            self.inverse_blocks = blocks;
        }
        let settings = CgSettings {
            tolerance: method.tolerance,
            max_iterations: method.max_iterations,
        };
        let blocks = method
            .preconditioner
            .then(|| &self.inverse_blocks[range.clone()]);
        let frozen = Frozen {
            range: range.clone(),
            rotated_correction: &self.rotated_correction,
            pair_direction: &self.pair_direction,
        };
        let q = &mut g.q;
        let mut report = prof.time("elasticity/CG", || {
            pcg(
                |p, y| product(solids, &op, &frozen, p, y, q),
                blocks,
                &self.rhs[range.clone()],
                &mut self.solution[range.clone()],
                settings,
                Some(scale),
                &mut self.cg,
            )
        });
        if rhs > 0.0 {
            report.error *= (scale / rhs.sqrt()) as Real;
        }
        for s in range {
            g.a[s] = (self.solution[s] - g.v[s]) / dt;
            self.previous_acceleration[s] = self.last_acceleration[s];
            self.last_acceleration[s] = Some(g.a[s]);
        }
        self.last_dt = dt;
        report
    }

    /// Rotations, R L, the pair-predicting gradient and Q = P R L at the current positions.
    fn corotate(
        &mut self,
        solids: &Solids,
        method: &Peer2018,
        mu: Real,
        lambda: Real,
        range: std::ops::Range<usize>,
        g: &mut Gathered,
    ) {
        let off = range.start;
        let x = &g.x;
        self.rotation[range.clone()]
            .par_iter_mut()
            .zip(self.rotated_correction[range.clone()].par_iter_mut())
            .zip(g.deformation[range.clone()].par_iter_mut())
            .zip(g.q[range].par_iter_mut())
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(k, (((q, rl), f), qm))| {
                let s = off + k;
                let fhat = solids.full_gradient(x, s);
                if method.rotation_extraction {
                    *q = extract_rotation(&fhat, *q, ROTATION_ITERATIONS);
                }
                let r = Mat3::from_quat(*q);
                *rl = r * solids.correction[s];
                let b = solids.rest_gradient[s];
                // F = F̂ Rᵀ + I − R B Rᵀ: the identity at rest and under any rotation.
                let g = (fhat - r * b) * r.transpose();
                *f = fhat + r * (Mat3::IDENTITY - b);
                *qm = Mat3A::from(stress(g, mu, lambda) * *rl);
            });
    }

    /// Elastic and zero-energy-mode forces at the current positions, and the current pair
    /// directions e of the zero-energy springs, in one pass over the rest pairs (the same sums as
    /// `Solids::force` and `zero_energy::explicit_force`, which the tests compare).
    fn forces_and_directions(
        &mut self,
        solids: &Solids,
        alpha_e: Real,
        range: std::ops::Range<usize>,
        g: &mut Gathered,
    ) {
        self.pair_direction
            .resize(solids.neighbors.indices.len(), Vec3::ZERO);
        let dir = crate::parallel::SharedMut::new(&mut self.pair_direction);
        let (x, q, f) = (&g.x, &g.q, &g.deformation);
        let off = range.start;
        let nb = &solids.neighbors;
        g.force[range.clone()]
            .par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(k, out)| {
                let s = off + k;
                let pr = solids.pairs(s);
                let mut g = q[s] * Vec3A::from(solids.gradient_sum[s]);
                let mut hg = Vec3A::ZERO;
                let (xs, x0s) = (Vec3A::from(x[s]), solids.rest_x[s]);
                for (pair, (&j, &w)) in nb.indices[pr.clone()]
                    .iter()
                    .zip(&solids.pair_gradient[pr.clone()])
                    .enumerate()
                {
                    let j = j as usize;
                    g += q[j] * Vec3A::from(w);
                    if alpha_e == 0.0 {
                        continue;
                    }
                    let rest = solids.rest_x[j] - x0s;
                    let (e, delta) = pair_error(f[s], f[j], rest, Vec3A::from(x[j]) - xs);
                    hg += e * (solids.pair_weight[pr.start + pair] * delta);
                    // SAFETY: pair indices of different solids are disjoint, and in bounds.
                    unsafe { dir.write(pr.start + pair, Vec3::from(e)) };
                }
                let vs = solids.rest_volume[s];
                *out = Vec3::from(g * vs - hg * (alpha_e * vs));
            });
    }

    /// Per solid of the Peer 2018 groups, the rest state's diagonal-block sums without mass and
    /// Δt (`diagonal_blocks` with R = I, e the rest pair directions): V⁰_s [S(c) + V⁰_s Σ_j S(b_j)
    /// / V⁰_j] with c = L_s Σ_j w_sj, b_j = L_j w_sj, and Σ_j V⁰_s k_sj ê ê ᵀ with k_sj the pair
    /// weight. Zero elsewhere.
    fn rest_blocks(&self, solids: &Solids) -> Vec<(Mat3, Mat3)> {
        let mut out = vec![(Mat3::ZERO, Mat3::ZERO); solids.len()];
        for g in &solids.groups {
            let Some(m) = self.by_material.get(g.material) else {
                continue;
            };
            let (mu, lambda) = m.elastic.lame();
            let s_of = |u: Vec3| {
                Mat3::from_diagonal(Vec3::splat(mu * u.length_squared()))
                    + outer(u, u) * (mu + lambda)
            };
            out[g.start..g.end]
                .par_iter_mut()
                .with_min_len(CHUNK)
                .enumerate()
                .for_each(|(k, block)| {
                    let s = g.start + k;
                    let vs = solids.rest_volume[s];
                    let (mut sum, mut springs) = (Mat3::ZERO, Mat3::ZERO);
                    let pr = solids.pairs(s);
                    for ((&j, &w), &c) in solids.neighbors.indices[pr.clone()]
                        .iter()
                        .zip(&solids.pair_gradient[pr.clone()])
                        .zip(&solids.pair_weight[pr])
                    {
                        let j = j as usize;
                        sum += s_of(solids.correction[j] * w) * (1.0 / solids.rest_volume[j]);
                        let e = (solids.rest_x[j] - solids.rest_x[s]).normalize_or_zero();
                        springs += spring_block(e, c);
                    }
                    let c = solids.correction[s] * solids.gradient_sum[s];
                    *block = ((s_of(c) + sum * vs) * vs, springs * vs);
                });
        }
        out
    }

    /// Inverses of the diagonal blocks from the rest blocks rotated by each solid's R:
    /// m I + Δt² R (B_elastic + 2αE B_springs) Rᵀ. S(R u) = R S(u) Rᵀ, so this is the exact block
    /// wherever the neighbours share the solid's rotation and the pairs keep their rest
    /// directions, and a close one under moderate strain: it costs two matrix products per solid
    /// instead of a pass over the pairs (1.5 ms per step on the 8000-particle beam).
    fn rotated_rest_blocks(
        &self,
        solids: &Solids,
        op: &Operator,
        range: std::ops::Range<usize>,
        out: &mut [Mat3],
    ) {
        let off = range.start;
        let dt2 = op.dt * op.dt;
        out[range]
            .par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(k, block)| {
                let s = off + k;
                let m = Mat3::from_diagonal(Vec3::splat(solids.mass[s]));
                if solids.fixed[s] {
                    *block = m.inverse();
                    return;
                }
                let r = Mat3::from_quat(self.rotation[s]);
                let (elastic, springs) = self.rest_blocks[s];
                let rest = elastic + springs * op.spring;
                *block = (m + r * rest * r.transpose() * dt2).inverse();
            });
    }
}

/// What the implicit matrix freezes over a step: its solids, their R L and the pair directions.
struct Frozen<'a> {
    range: std::ops::Range<usize>,
    rotated_correction: &'a [Mat3],
    pair_direction: &'a [Vec3],
}

/// y = (M − Δt² K) p over the solids `frozen.range`; `p` and `y` are indexed from its start.
/// Fixed solids' entries of `p` are zero throughout CG (their rows of b and of the start are
/// zero, and their rows are m I), so they need no masking here. `q` is scratch for the stresses.
fn product(
    solids: &Solids,
    op: &Operator,
    frozen: &Frozen,
    p: &[Vec3],
    y: &mut [Vec3],
    q: &mut [Mat3A],
) {
    let (range, rl, dir) = (
        frozen.range.clone(),
        frozen.rotated_correction,
        frozen.pair_direction,
    );
    let Operator {
        mu,
        lambda,
        dt,
        spring: stiffness,
    } = *op;
    let off = range.start;
    let nb = &solids.neighbors;
    // Stress of the velocity field's displacement over Δt:
    // G = Δt (Σ_j p_j ⊗ w_sj − p_s ⊗ Σ_j w_sj) (R L)ᵀ.
    q[range.clone()]
        .par_iter_mut()
        .with_min_len(CHUNK)
        .enumerate()
        .for_each(|(k, qs)| {
            let s = off + k;
            let (ps, c) = (Vec3A::from(-p[k]), solids.gradient_sum[s]);
            let (mut d0, mut d1, mut d2) = (ps * c.x, ps * c.y, ps * c.z);
            let pr = solids.pairs(s);
            for (&j, &w) in nb.indices[pr.clone()].iter().zip(&solids.pair_gradient[pr]) {
                let pj = Vec3A::from(p[j as usize - off]);
                d0 += pj * w.x;
                d1 += pj * w.y;
                d2 += pj * w.z;
            }
            let d = Mat3::from(Mat3A::from_cols(d0, d1, d2));
            let g = d * rl[s].transpose() * dt;
            *qs = Mat3A::from(stress(g, mu, lambda) * rl[s]);
        });
    let q = &*q;
    y.par_iter_mut()
        .with_min_len(CHUNK)
        .enumerate()
        .for_each(|(k, ys)| {
            let s = off + k;
            if solids.fixed[s] {
                *ys = p[k] * solids.mass[s];
                return;
            }
            // Σ_j (Q_s + Q_j) w_sj = Q_s Σ_j w_sj + Σ_j Q_j w_sj.
            let mut g = q[s] * Vec3A::from(solids.gradient_sum[s]);
            let pr = solids.pairs(s);
            let vs = solids.rest_volume[s];
            let qa = |j: usize| q[j];
            if stiffness > 0.0 {
                let ps = Vec3A::from(p[k]);
                let mut f = Vec3A::ZERO;
                for (((&j, &w), &c), &e) in nb.indices[pr.clone()]
                    .iter()
                    .zip(&solids.pair_gradient[pr.clone()])
                    .zip(&solids.pair_weight[pr.clone()])
                    .zip(&dir[pr])
                {
                    let j = j as usize;
                    g += qa(j) * Vec3A::from(w);
                    f += spring(Vec3A::from(e), c, ps, Vec3A::from(p[j - off]));
                }
                let y = ps * solids.mass[s] - g * (dt * vs) + f * (dt * dt * stiffness * vs);
                *ys = Vec3::from(y);
            } else {
                for (&j, &w) in nb.indices[pr.clone()].iter().zip(&solids.pair_gradient[pr]) {
                    g += qa(j as usize) * Vec3A::from(w);
                }
                *ys = Vec3::from(Vec3A::from(p[k]) * solids.mass[s] - g * (dt * vs));
            }
        });
}

#[cfg(test)]
impl Implicit {
    /// Inverses of the 3×3 diagonal blocks of M − Δt² K (our derivation, checked against the
    /// product in the tests):
    /// A_ss = m_s I + Δt² V⁰_s [S(c_s) + V⁰_s Σ_j S(b_j)/V⁰_j], c_s = R_s L_s Σ_j w_sj,
    /// b_j = R_j L_j w_sj, S(u) = μ(|u|² I + u uᵀ) + λ u uᵀ; plus the zero-energy springs'
    /// Δt² Σ_j k_sj e eᵀ. The step uses `rotated_rest_blocks`, which the tests compare to this.
    fn diagonal_blocks(
        &self,
        solids: &Solids,
        op: &Operator,
        range: std::ops::Range<usize>,
        out: &mut [Mat3],
    ) {
        let Operator {
            mu,
            lambda,
            dt,
            spring,
        } = *op;
        let (rl, dir) = (&self.rotated_correction, &self.pair_direction);
        let s_of = |u: Vec3| {
            Mat3::from_diagonal(Vec3::splat(mu * u.length_squared())) + outer(u, u) * (mu + lambda)
        };
        let off = range.start;
        out[range]
            .par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(k, block)| {
                let s = off + k;
                let m = Mat3::from_diagonal(Vec3::splat(solids.mass[s]));
                if solids.fixed[s] {
                    *block = m.inverse();
                    return;
                }
                let mut sum = Mat3::ZERO;
                let mut springs = Mat3::ZERO;
                let pr = solids.pairs(s);
                for (((&j, &w), &c), &e) in solids.neighbors.indices[pr.clone()]
                    .iter()
                    .zip(&solids.pair_gradient[pr.clone()])
                    .zip(&solids.pair_weight[pr.clone()])
                    .zip(&dir[pr])
                {
                    let j = j as usize;
                    sum += s_of(rl[j] * w) * (1.0 / solids.rest_volume[j]);
                    springs += outer(e, e) * c;
                }
                let vs = solids.rest_volume[s];
                let c = rl[s] * solids.gradient_sum[s];
                let elastic = (s_of(c) + sum * vs) * (dt * dt * vs);
                *block = (m + elastic + springs * (dt * dt * spring * vs)).inverse();
            });
    }

    /// y = A p with this model's frozen state.
    fn apply(&self, solids: &Solids, op: &Operator, p: &[Vec3], y: &mut [Vec3], q: &mut [Mat3A]) {
        let frozen = Frozen {
            range: 0..solids.len(),
            rotated_correction: &self.rotated_correction,
            pair_direction: &self.pair_direction,
        };
        product(solids, op, &frozen, p, y, q);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::elasticity::zero_energy;
    use crate::elasticity::ElasticBody;
    use crate::kernel::CubicSpline;
    use crate::particles::Particles;

    /// Largest absolute entry of `m`.
    fn max_abs(m: Mat3) -> Real {
        m.abs().to_cols_array().iter().fold(0.0, |a, &b| a.max(b))
    }

    /// A jittered 5×4×3 block, one body, two fixed particles, its rotations random: the rest
    /// state, the model (set up), its parameters and the gathered particles.
    fn block() -> (Solids, Implicit, Peer2018, Gathered) {
        let d = 0.1;
        let mut p = Particles::default();
        let mut seed = 7u64;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % 1000) as Real / 1000.0 - 0.5
        };
        for i in 0..5 {
            for j in 0..4 {
                for k in 0..3 {
                    let x = Vec3::new(i as Real, j as Real, k as Real) * d
                        + Vec3::new(rnd(), rnd(), rnd()) * (0.2 * d);
                    p.push(x, Vec3::ZERO, 1.0 + 0.3 * rnd(), 1000.0, 0);
                }
            }
        }
        let method = Peer2018::new(Elastic {
            youngs_modulus: 1e5,
            poisson_ratio: 0.3,
            zero_energy_stiffness: 0.1,
        });
        let n = p.len();
        let body = ElasticBody {
            ids: (0..n as u32).collect(),
            fixed: (0..n).map(|i| i == 3 || i == 17).collect(),
        };
        let k = CubicSpline::new(2.0 * d);
        let mut s = Solids::new(&k, &p, &[true], &[body]).expect("valid body");
        s.locate(&p);
        let mut model = Implicit::default();
        model.set(0, 1, method);
        model.setup(&s);
        for q in &mut model.rotation {
            *q = Quat::from_axis_angle(Vec3::new(rnd(), rnd(), rnd() + 0.6).normalize(), rnd());
        }
        model.rotated_correction.resize(n, Mat3::IDENTITY);
        model.inverse_blocks.resize(n, Mat3::IDENTITY);
        let mut g = Gathered::default();
        g.gather(&s, &mut p);
        for x in &mut g.x {
            *x += Vec3::new(rnd(), rnd(), rnd()) * 0.01;
        }
        (s, model, method, g)
    }

    #[test]
    fn diagonal_blocks_match_the_product_and_the_operator_is_symmetric() {
        let (s, mut model, method, mut g) = block();
        let (mu, lambda) = method.elastic.lame();
        let dt = 0.01;
        let n = s.len();
        model.corotate(&s, &method, mu, lambda, 0..n, &mut g);
        let alpha_e = method.elastic.zero_energy_stiffness * method.elastic.youngs_modulus;
        zero_energy::pair_directions(&s, &g.x, alpha_e, 0..n, &mut model.pair_direction);
        let op = Operator {
            mu,
            lambda,
            dt,
            spring: 2.0 * alpha_e,
        };
        let mut blocks = vec![Mat3::ZERO; n];
        model.diagonal_blocks(&s, &op, 0..n, &mut blocks);
        // Columns of A from unit vectors of the free solids (CG never gives the product a
        // vector with fixed entries).
        let mut cols = vec![vec![Vec3::ZERO; n]; 3 * n];
        for (c, col) in cols.iter_mut().enumerate() {
            if s.fixed[c / 3] {
                continue;
            }
            let mut e = vec![Vec3::ZERO; n];
            e[c / 3][c % 3] = 1.0;
            model.apply(&s, &op, &e, col, &mut g.q);
        }
        let a = |r: usize, c: usize| cols[c][r / 3][r % 3];
        let mut worst_asym: Real = 0.0;
        let mut scale: Real = 0.0;
        let free: Vec<usize> = (0..3 * n).filter(|&r| !s.fixed[r / 3]).collect();
        for &r in &free {
            for &c in &free {
                worst_asym = worst_asym.max((a(r, c) - a(c, r)).abs());
                scale = scale.max(a(r, c).abs());
            }
        }
        // Fixed rows are decoupled: a free column leaves them at zero.
        for &c in &free {
            for i in (0..n).filter(|&i| s.fixed[i]) {
                assert_eq!(cols[c][i], Vec3::ZERO);
            }
        }
        // Symmetric to float rounding (relative 1e-5 of the largest entry).
        assert!(
            worst_asym < 1e-5 * scale,
            "asymmetry {worst_asym} of {scale}"
        );
        for i in (0..n).filter(|&i| !s.fixed[i]) {
            let block = Mat3::from_cols(
                Vec3::new(a(3 * i, 3 * i), a(3 * i + 1, 3 * i), a(3 * i + 2, 3 * i)),
                Vec3::new(
                    a(3 * i, 3 * i + 1),
                    a(3 * i + 1, 3 * i + 1),
                    a(3 * i + 2, 3 * i + 1),
                ),
                Vec3::new(
                    a(3 * i, 3 * i + 2),
                    a(3 * i + 1, 3 * i + 2),
                    a(3 * i + 2, 3 * i + 2),
                ),
            );
            let derived = blocks[i].inverse();
            // The derived block equals the operator's block to 1e-4 relative.
            assert!(
                max_abs(block - derived) < 1e-4 * max_abs(block),
                "particle {i}: {block:?} vs {derived:?}"
            );
        }
    }

    #[test]
    fn rotated_rest_blocks_are_the_exact_blocks_of_a_rigidly_rotated_body() {
        let (s, mut model, method, mut g) = block();
        let (mu, lambda) = method.elastic.lame();
        let n = s.len();
        let r = Quat::from_axis_angle(Vec3::new(0.3, 1.0, -0.5).normalize(), 1.2);
        g.x = s
            .rest_x
            .iter()
            .map(|&x| r * x + Vec3::new(1.0, 2.0, 3.0))
            .collect();
        model.rotation.iter_mut().for_each(|q| *q = Quat::IDENTITY);
        model.corotate(&s, &method, mu, lambda, 0..n, &mut g);
        let alpha_e = method.elastic.zero_energy_stiffness * method.elastic.youngs_modulus;
        model.forces_and_directions(&s, alpha_e, 0..n, &mut g);
        let op = Operator {
            mu,
            lambda,
            dt: 0.01,
            spring: 2.0 * alpha_e,
        };
        let mut exact = vec![Mat3::ZERO; n];
        model.diagonal_blocks(&s, &op, 0..n, &mut exact);
        let mut rotated = vec![Mat3::ZERO; n];
        model.rotated_rest_blocks(&s, &op, 0..n, &mut rotated);
        for i in 0..n {
            let (a, b) = (exact[i].inverse(), rotated[i].inverse());
            assert!(
                max_abs(a - b) < 1e-4 * max_abs(a),
                "solid {i}: {a:?} vs {b:?}"
            );
        }
    }

    #[test]
    fn the_fused_force_pass_matches_the_separate_sums() {
        let (s, mut model, method, mut g) = block();
        let (mu, lambda) = method.elastic.lame();
        let n = s.len();
        model.corotate(&s, &method, mu, lambda, 0..n, &mut g);
        let alpha_e = 0.1 * method.elastic.youngs_modulus;
        model.forces_and_directions(&s, alpha_e, 0..n, &mut g);
        let (fused, dirs) = (g.force.clone(), model.pair_direction.clone());
        let mut separate = vec![Vec3::ZERO; n];
        s.force(&g.q, 0..n, &mut separate);
        zero_energy::explicit_force(&s, &g.x, &g.deformation, alpha_e, 0..n, &mut separate);
        let mut d = Vec::new();
        zero_energy::pair_directions(&s, &g.x, alpha_e, 0..n, &mut d);
        let scale = separate.iter().map(|f| f.length()).fold(0.0, Real::max);
        for i in 0..n {
            assert!(
                (fused[i] - separate[i]).length() < 1e-5 * scale,
                "{i}: {} vs {}",
                fused[i],
                separate[i]
            );
        }
        for (a, b) in dirs.iter().zip(&d) {
            assert!((*a - *b).length() < 1e-6);
        }
    }

    #[test]
    fn rigid_rotation_velocities_cost_no_elastic_force() {
        // A velocity field ω × x on the rotated block is in the operator's null space up to the
        // strain the jitter of 0.01 adds: (A − M) p stays below 2 % of M p.
        let (mut s, mut model, method, mut g) = block();
        let (mu, lambda) = method.elastic.lame();
        let dt = 0.01;
        model.rotation.iter_mut().for_each(|q| *q = Quat::IDENTITY);
        g.x = s.rest_x.clone();
        let n = s.len();
        model.corotate(&s, &method, mu, lambda, 0..n, &mut g);
        s.fixed.iter_mut().for_each(|f| *f = false);
        let omega = Vec3::new(0.3, -1.0, 2.0);
        let p: Vec<Vec3> = g.x.iter().map(|x| omega.cross(*x)).collect();
        let mut y = vec![Vec3::ZERO; n];
        let op = Operator {
            mu,
            lambda,
            dt,
            spring: 0.0,
        };
        model.apply(&s, &op, &p, &mut y, &mut g.q);
        let (mut dev, mut norm) = (0.0, 0.0);
        for i in 0..n {
            dev += (y[i] - p[i] * s.mass[i]).length_squared();
            norm += (p[i] * s.mass[i]).length_squared();
        }
        assert!((dev / norm).sqrt() < 1e-4, "{}", (dev / norm).sqrt());
    }
}
