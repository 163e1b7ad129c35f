//! The discrete pressure Poisson system shared by DFSPH and IISPH (METHODS.md §6, common pieces).
//!
//! Densities are in the volume form, ρ̃_i = ρ_i/ρ₀_i = V_i W(0) + Σ_j V_j W_ij + Σ_b V_b W_ib, which is
//! a number density of rest volumes and so is robust to density ratios. Taking ρ̃_i = 1 as a
//! constraint with multipliers λ_i = V_i p_i gives a momentum-conserving pressure acceleration
//!
//!   a_i = −(1/ρ₀_i) [ p_i g_i + Σ_j p_j V_j ∇W_ij ],   g_i = Σ_j V_j ∇W_ij + Σ_b V_b ∇W_ib,
//!
//! which is METHODS' a_i = −Σ_j V_j (κ_i + (ρ₀_j/ρ₀_i) κ_j) ∇W_ij − Σ_b V_b κ_i ∇W_ib with κ = p/ρ₀.
//! The rate of change of ρ̃_i under velocities v (walls at rest) is
//!
//!   D_i(v) = Σ_j V_j (v_i − v_j)·∇W_ij + Σ_b V_b v_i·∇W_ib = v_i·g_i − Σ_j v_j·V_j ∇W_ij.
//!
//! Both solvers solve L q = s with L q = D(G q), G the acceleration above, for a scaled pressure q:
//! q = p Δt² for the density solve (velocity change Δv = G(q)/Δt) and q = p Δt for the divergence
//! solve (Δv = G(q)). In these units neither L nor the warm start depends on Δt.
//!
//! Walls sampled on the fluid lattice (`BoundarySet`, lattice samples) take part as rows of their
//! own in the constant-density solve: each such sample b next to fluid has the constraint
//! ρ̃_b = V_b W(0) + Σ_k V_k W_bk + Σ_f V_f W_bf ≤ 1 and an unknown q_b ≥ 0, which adds
//! −q_b V_b ∇W_ib/ρ₀_i to the acceleration of each fluid neighbour i: the symmetric SPH pressure
//! force between i and a wall sample that carries a pressure of its own, which is what a fluid
//! particle in its place would exert. Forces stay the transpose of the constraint gradients, so
//! the solve remains a projection and cannot pump energy. Without these rows a wall pushes only
//! with the fluid particle's own pressure (METHODS' Σ_b V_b κ_i ∇W_ib), half the push of the
//! fluid it replaces, and the layer on the floor of a resting column carries 1.5× its
//! hydrostatic pressure, the next one 0.9× (issue #3). The rows are left out of the divergence
//! solve: there they made a dam-break front run 23 % ahead of Martin & Moyce (8.6 % without), as
//! walls that fluid merely slides over also resisted its approach.
//!
//! The pair terms V_j ∇W_ij are evaluated once per step and reused by every iteration, stored
//! as one scalar per pair, V_j w'(r)/r, with the direction x_i − x_j rebuilt from the positions
//! (which stay in cache: neighbours are close in the Z-sorted arrays). Against a 12 B vector per
//! pair this saves 8 B per pair (peak memory of the 57 660-particle dam break 1007 → 785 B per
//! particle) at the same speed: an iteration is bound by the neighbour gathers (≈ 5 cycles per
//! pair and pass), not by streaming the lists.

use rayon::prelude::*;

use crate::boundary::BoundarySet;
use crate::kernel::Kernel;
use crate::neighbors::NeighborList;
use crate::parallel::{SharedMut, CHUNK};
use crate::particles::Particles;
use crate::periodic::{Open, PairVector, Periodic};
use crate::{Real, Vec3};

/// Per-step state of the pressure system, kept between steps only for its allocations.
#[derive(Default, Clone)]
pub struct PressureSystem {
    /// V_j w'(r_ij)/r_ij for each dynamic pair, aligned with the neighbour list's indices:
    /// V_j ∇W_ij = (x_i − x_j) × this.
    pair_grad: Vec<Real>,
    /// Positions the pair terms were evaluated at.
    x: Vec<Vec3>,
    /// g_i = Σ_j V_j ∇W_ij + Σ_b V_b ∇W_ib.
    grad_sum: Vec<Vec3>,
    /// 1 / |L_ii|, the Jacobi preconditioner (METHODS' α_i with the multiphase weights); 0 where
    /// a particle has too few neighbours for its row to be meaningful.
    inv_diag: Vec<Real>,
    /// 1/ρ₀_i.
    inv_rest_density: Vec<Real>,
    /// Neighbours (dynamic + boundary) per particle.
    pub neighbor_count: Vec<u32>,
    /// Solver scratch: pressure acceleration G q, residual, source.
    pub(crate) accel: Vec<Vec3>,
    pub(crate) source: Vec<Real>,
    pub(crate) unknown: Vec<Real>,
    next: Vec<Real>,
    /// V_b ∇W_ib per fluid–boundary pair (aligned with that list) when there are lattice walls.
    wall_pair: Vec<Vec3>,
    /// The rows of the lattice wall samples next to fluid.
    wall: WallRows,
    /// Whether the wall rows take part in the current solve.
    wall_active: bool,
    /// Periodic axes of the positions in `x`.
    periodic: Periodic,
}

/// Density constraints of lattice wall samples: the rows of the samples with fluid neighbours,
/// their transposed pair lists and unknowns.
#[derive(Default, Clone)]
struct WallRows {
    /// Sample index and position of each row.
    sample: Vec<u32>,
    x: Vec<Vec3>,
    /// Fluid neighbours of each row (CSR) and V_f w'(r)/r per entry: V_f ∇W_fb = (x_f − x_b) × it.
    offsets: Vec<u32>,
    fluid: Vec<u32>,
    grad: Vec<Real>,
    /// ρ̃_b, walls and fluid.
    density: Vec<Real>,
    inv_diag: Vec<Real>,
    source: Vec<Real>,
    /// Unknown per row, and the same per sample (zero elsewhere) for the fluid rows' gathers.
    q: Vec<Real>,
    q_sample: Vec<Real>,
    next: Vec<Real>,
    /// Last density-solve pressure per sample (Pa), for the warm start.
    pressure: Vec<Real>,
    /// Scratch: w'(r)/r per fluid–boundary pair while the rows are built.
    pair_dw: Vec<Real>,
}

impl WallRows {
    fn len(&self) -> usize {
        self.sample.len()
    }

    /// D_b(v) = Σ_f V_f v_f·∇W_fb, the rate of change of ρ̃_b (walls at rest).
    #[inline(always)]
    fn divergence_of(&self, per: &Periodic, xf: &[Vec3], v: &[Vec3], r: usize) -> Real {
        let (s, e) = (self.offsets[r] as usize, self.offsets[r + 1] as usize);
        let xb = self.x[r];
        let mut d = 0.0;
        for (&sc, &f) in self.grad[s..e].iter().zip(&self.fluid[s..e]) {
            let f = f as usize;
            d += v[f].dot(per.delta(xf[f], xb)) * sc;
        }
        d
    }

    fn scatter(&mut self) {
        for (&b, &q) in self.sample.iter().zip(&self.q) {
            self.q_sample[b as usize] = q;
        }
    }
}

/// The outcome of one relaxed-Jacobi solve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveReport {
    pub iterations: u32,
    /// Largest, over materials, of the mean compression error (relative to rest density for the
    /// density solve, per second for the divergence solve).
    pub error: Real,
    pub converged: bool,
}

/// Tolerance, iteration bounds and relaxation of one relaxed-Jacobi solve.
#[derive(Clone, Copy, Debug)]
pub struct JacobiSettings {
    pub tolerance: Real,
    pub min_iterations: u32,
    pub max_iterations: u32,
    pub omega: Real,
    /// Raise pressure only where the fluid is compressed (q ← q − ω min(r, 0)/|L_ii|), as
    /// SPlisHSPlasH's DFSPH does, instead of the two-sided relaxed update clamped at zero.
    pub one_sided: bool,
}

impl PressureSystem {
    /// Evaluate the pair terms, g_i and the diagonal for the current positions.
    pub fn build<K: Kernel>(
        &mut self,
        k: &K,
        p: &Particles,
        ff: &NeighborList,
        fb: &NeighborList,
        b: &BoundarySet,
        per: &Periodic,
    ) {
        self.periodic = *per;
        let n = p.len();
        let (x, vol, mass) = (&p.x, &p.rest_volume, &p.mass);
        self.pair_grad.resize(ff.indices.len(), 0.0);
        let pair = SharedMut::new(&mut self.pair_grad);
        let h = k.support();
        (0..n).into_par_iter().with_min_len(CHUNK).for_each(|i| {
            let start = ff.offsets[i] as usize;
            for (k_off, &j) in ff.of(i).iter().enumerate() {
                let j = j as usize;
                let r = per.delta(x[i], x[j]).length();
                let scale = if r < 1e-9 || r >= h {
                    0.0
                } else {
                    vol[j] * k.dw(r) / r
                };
                // SAFETY: particle i writes only its own row of the CSR list.
                unsafe { pair.write(start + k_off, scale) };
            }
        });
        self.x.clear();
        self.x.extend_from_slice(x);
        let pair_grad = &self.pair_grad;
        let rows: Vec<(Vec3, Real, u32)> = (0..n)
            .into_par_iter()
            .with_min_len(CHUNK)
            .map(|i| {
                let row = &pair_grad[ff.offsets[i] as usize..ff.offsets[i + 1] as usize];
                let mut g = Vec3::ZERO;
                let mut self_term = 0.0;
                // Neighbours counted for the deficiency rules: those inside the support, not on
                // its edge. A lattice neighbour at exactly h (2d on a cubic lattice, weight 0) fell
                // inside or outside the search radius by rounding: on a fresh block only 240 of the
                // 900 particles of its top layer counted as deficient.
                let (mut count, inner) = (0u32, (EDGE * h) * (EDGE * h));
                for (&sc, &j) in row.iter().zip(ff.of(i)) {
                    let r = per.delta(x[i], x[j as usize]);
                    let gv = r * sc;
                    g += gv;
                    self_term += gv.length_squared() / mass[j as usize];
                    count += (r.length_squared() < inner) as u32;
                }
                for &bj in fb.of(i) {
                    let bj = bj as usize;
                    let r = per.delta(x[i], b.x[bj]);
                    g += k.grad(r) * b.volume[bj];
                    count += (r.length_squared() < inner) as u32;
                }
                let rho0 = p.rest_density[i];
                let diag = g.length_squared() / rho0 + vol[i] * self_term;
                // |L_ii| of a full neighbourhood is ~1/(ρ₀ h²); far below it the row is empty.
                let inv = if diag * rho0 * h * h > 1e-6 {
                    1.0 / diag
                } else {
                    0.0
                };
                (g, inv, count)
            })
            .collect();
        self.grad_sum.clear();
        self.grad_sum.extend(rows.iter().map(|r| r.0));
        self.inv_diag.clear();
        self.inv_diag.extend(rows.iter().map(|r| r.1));
        self.neighbor_count.clear();
        self.neighbor_count.extend(rows.iter().map(|r| r.2));
        self.inv_rest_density.clear();
        self.inv_rest_density
            .par_extend(p.rest_density.par_iter().map(|&r| 1.0 / r));
        self.accel.resize(n, Vec3::ZERO);
        self.source.resize(n, 0.0);
        self.build_walls(k, p, fb, b);
    }

    /// The wall rows and the fluid–wall pair terms, when `b` has lattice samples.
    fn build_walls<K: Kernel>(&mut self, k: &K, p: &Particles, fb: &NeighborList, b: &BoundarySet) {
        let per = self.periodic;
        let w = &mut self.wall;
        for v in [&mut w.sample, &mut w.offsets, &mut w.fluid] {
            v.clear();
        }
        w.x.clear();
        w.grad.clear();
        self.wall_pair.clear();
        w.q_sample.clear();
        w.q_sample.resize(b.len(), 0.0);
        w.pressure.resize(b.len(), 0.0);
        if !b.has_lattice() {
            w.density.clear();
            w.inv_diag.clear();
            return;
        }
        let (x, h) = (&p.x, k.support());
        let grad_of = |i: usize, bj: usize| {
            let r = per.delta(x[i], b.x[bj]).length();
            if r < 1e-9 || r >= h {
                0.0
            } else {
                k.dw(r) / r
            }
        };
        // w'(r)/r once per pair, for both sides of the pair terms.
        let mut dw = std::mem::take(&mut w.pair_dw);
        dw.resize(fb.indices.len(), 0.0);
        let mut pair = std::mem::take(&mut self.wall_pair);
        pair.resize(fb.indices.len(), Vec3::ZERO);
        let (shared, shared_dw) = (SharedMut::new(&mut pair), SharedMut::new(&mut dw));
        (0..p.len())
            .into_par_iter()
            .with_min_len(CHUNK)
            .for_each(|i| {
                let s0 = fb.offsets[i] as usize;
                for (slot, &bj) in fb.of(i).iter().enumerate() {
                    let bj = bj as usize;
                    let d = grad_of(i, bj);
                    // SAFETY: particle i writes only its own row of the CSR list.
                    unsafe {
                        shared.write(s0 + slot, per.delta(x[i], b.x[bj]) * (b.volume[bj] * d));
                        shared_dw.write(s0 + slot, d);
                    }
                }
            });
        self.wall_pair = pair;
        // Transpose the pairs of lattice samples, in fluid order (sequential: deterministic).
        let mut start = vec![u32::MAX; b.len()];
        let mut count = vec![0u32; b.len()];
        for &bj in &fb.indices {
            if b.lattice[bj as usize] {
                count[bj as usize] += 1;
            }
        }
        let mut total = 0u32;
        for (bj, &c) in count.iter().enumerate() {
            if c > 0 {
                start[bj] = total;
                w.sample.push(bj as u32);
                w.x.push(b.x[bj]);
                w.offsets.push(total);
                total += c;
            }
        }
        w.offsets.push(total);
        w.fluid.resize(total as usize, 0);
        w.grad.resize(total as usize, 0.0);
        for i in 0..p.len() {
            let s0 = fb.offsets[i] as usize;
            for (slot, &bj) in fb.of(i).iter().enumerate() {
                let bj = bj as usize;
                if b.lattice[bj] {
                    let e = start[bj] as usize;
                    start[bj] += 1;
                    w.fluid[e] = i as u32;
                    w.grad[e] = p.rest_volume[i] * dw[s0 + slot];
                }
            }
        }
        w.pair_dw = dw;
        // ρ̃_b and |L_bb| = Σ_f (V_b/(V_f ρ₀_f)) |V_f ∇W_fb|²: (G e_b)_f = −V_b ∇W_fb/ρ₀_f.
        let wr = &*w;
        let rows: Vec<(Real, Real)> = (0..wr.len())
            .into_par_iter()
            .with_min_len(CHUNK)
            .map(|r| {
                let bj = wr.sample[r] as usize;
                let (s, e) = (wr.offsets[r] as usize, wr.offsets[r + 1] as usize);
                let mut rho = b.self_density[bj];
                let mut diag = 0.0;
                let mut rho0 = 0.0;
                for (&sc, &f) in wr.grad[s..e].iter().zip(&wr.fluid[s..e]) {
                    let f = f as usize;
                    let xfb = per.delta(x[f], b.x[bj]);
                    rho += p.rest_volume[f] * k.value(xfb);
                    let gv = xfb * sc;
                    diag +=
                        gv.length_squared() * b.volume[bj] / (p.rest_volume[f] * p.rest_density[f]);
                    rho0 = p.rest_density[f];
                }
                // A sample already compressed by the boundary alone (overlapping walls) cannot be
                // relieved by moving fluid: its row stays out.
                let inv = if diag * rho0 * h * h > 1e-6 && b.self_density[bj] < 1.0 {
                    1.0 / diag
                } else {
                    0.0
                };
                (rho, inv)
            })
            .collect();
        w.density.clear();
        w.density.extend(rows.iter().map(|r| r.0));
        w.inv_diag.clear();
        w.inv_diag.extend(rows.iter().map(|r| r.1));
        let m = w.len();
        w.source.resize(m, 0.0);
        w.q.resize(m, 0.0);
        w.next.resize(m, 0.0);
    }

    /// Switch the wall rows on for a constant-density solve: source s_b = 1 − ρ̃_b − Δt D_b(v),
    /// warm start `warm` × the last pressure, in the units q = p Δt².
    fn begin_walls(&mut self, v: &[Vec3], dt: Real, warm: Real) {
        let w = &mut self.wall;
        let x = &self.x;
        let mut source = std::mem::take(&mut w.source);
        let wr = &*w;
        source
            .par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(r, s)| {
                *s = 1.0 - wr.density[r] - dt * wr.divergence_of(&self.periodic, x, v, r)
            });
        w.source = source;
        let scale = warm * dt * dt;
        for r in 0..w.len() {
            let prev = w.pressure[w.sample[r] as usize];
            w.q[r] = if w.inv_diag[r] > 0.0 {
                (scale * prev).max(0.0)
            } else {
                0.0
            };
        }
        w.scatter();
        self.wall_active = w.len() > 0;
    }

    /// Switch the wall rows off again, keeping their pressures (q/Δt²) for the next warm start.
    fn end_walls(&mut self, dt: Real) {
        let w = &mut self.wall;
        w.pressure.iter_mut().for_each(|p| *p = 0.0);
        for (&b, &q) in w.sample.iter().zip(&w.q) {
            w.pressure[b as usize] = q / (dt * dt);
            w.q_sample[b as usize] = 0.0;
        }
        self.wall_active = false;
    }

    /// D_i(v) = v_i·g_i − Σ_j v_j·V_j ∇W_ij: the rate of change of ρ̃_i (1/s).
    #[inline(always)]
    fn divergence_of(&self, ff: &NeighborList, v: &[Vec3], i: usize) -> Real {
        if self.periodic.any() {
            self.divergence_with(&self.periodic, ff, v, i)
        } else {
            self.divergence_with(&Open, ff, v, i)
        }
    }

    #[inline(always)]
    fn divergence_with<P: PairVector>(
        &self,
        per: &P,
        ff: &NeighborList,
        v: &[Vec3],
        i: usize,
    ) -> Real {
        let (s, e) = (ff.offsets[i] as usize, ff.offsets[i + 1] as usize);
        let x = &self.x;
        let xi = x[i];
        let mut d = v[i].dot(self.grad_sum[i]);
        for (&sc, &j) in self.pair_grad[s..e].iter().zip(&ff.indices[s..e]) {
            let j = j as usize;
            d -= v[j].dot(per.delta(xi, x[j])) * sc;
        }
        d
    }

    /// D(v) for every particle.
    pub fn divergence(&self, ff: &NeighborList, v: &[Vec3], out: &mut Vec<Real>) {
        out.resize(v.len(), 0.0);
        out.par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(i, o)| *o = self.divergence_of(ff, v, i));
    }

    /// Set the source s_i = f(i, D_i(v)).
    pub fn set_source(
        &mut self,
        ff: &NeighborList,
        v: &[Vec3],
        f: impl Fn(usize, Real) -> Real + Sync,
    ) {
        let mut source = std::mem::take(&mut self.source);
        self.divergence(ff, v, &mut source);
        source
            .par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(i, s)| *s = f(i, *s));
        self.source = source;
    }

    /// A warm start q_i = max(scale · previous_i, 0), zero where a row is empty.
    pub fn warm_start(&self, previous: &[Real], scale: Real, q: &mut Vec<Real>) {
        q.clear();
        q.par_extend(
            previous
                .par_iter()
                .zip(self.inv_diag.par_iter())
                .map(|(&x, &inv)| if inv > 0.0 { (scale * x).max(0.0) } else { 0.0 }),
        );
    }

    /// G(q)_i = −(q_i g_i + Σ_j q_j V_j ∇W_ij + Σ_b q_b V_b ∇W_ib)/ρ₀_i into `self.accel` (the
    /// wall term only while the wall rows are active).
    pub fn gradient(&mut self, ff: &NeighborList, fb: &NeighborList, q: &[Real]) {
        let per = self.periodic;
        if per.any() {
            self.gradient_with(&per, ff, fb, q)
        } else {
            self.gradient_with(&Open, ff, fb, q)
        }
    }

    fn gradient_with<P: PairVector>(
        &mut self,
        per: &P,
        ff: &NeighborList,
        fb: &NeighborList,
        q: &[Real],
    ) {
        let walls = self.wall_active;
        let (wall_pair, qb) = (&self.wall_pair, &self.wall.q_sample);
        let (pair, gs, inv_rho0, x) = (
            &self.pair_grad,
            &self.grad_sum,
            &self.inv_rest_density,
            &self.x,
        );
        self.accel
            .par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(i, a)| {
                let (s, e) = (ff.offsets[i] as usize, ff.offsets[i + 1] as usize);
                let xi = x[i];
                let mut acc = gs[i] * q[i];
                for (&sc, &j) in pair[s..e].iter().zip(&ff.indices[s..e]) {
                    let j = j as usize;
                    acc += per.delta(xi, x[j]) * (sc * q[j]);
                }
                if walls {
                    let (s, e) = (fb.offsets[i] as usize, fb.offsets[i + 1] as usize);
                    for (&gv, &bj) in wall_pair[s..e].iter().zip(&fb.indices[s..e]) {
                        acc += gv * qb[bj as usize];
                    }
                }
                *a = -acc * inv_rho0[i];
            });
    }

    /// Relaxed Jacobi on L q = s (`self.source`), q ≥ 0 (pressure clamped at zero: free surfaces).
    ///
    /// Each iteration evaluates G q, then the residual r = s − D(G q) = 1 − ρ̃_final. The error of a
    /// material is the mean over its particles of max(−r, 0), compression only (SPlisHSPlasH's
    /// measure). Expansion under too high a pressure is not counted, so a warm start must not
    /// overshoot: callers start from half the last pressure (see `dfsph.rs`). The loop stops as soon as
    /// every material is within tolerance after at least `min_iterations` updates, so the error
    /// reported is exactly that of the q returned, and `self.accel` holds G q for it.
    pub fn solve(
        &mut self,
        ff: &NeighborList,
        fb: &NeighborList,
        material: &[u16],
        material_count: usize,
        q: &mut [Real],
        js: JacobiSettings,
    ) -> SolveReport {
        let mut counts = vec![0usize; material_count];
        for &m in material {
            counts[m as usize] += 1;
        }
        let mut next = std::mem::take(&mut self.next);
        next.resize(q.len(), 0.0);
        let mut iterations = 0;
        loop {
            self.gradient(ff, fb, q);
            let this = &*self;
            // Residual, Jacobi update and per-chunk error sums in one pass.
            let chunk_errors: Vec<Vec<f64>> = next
                .par_chunks_mut(CHUNK)
                .enumerate()
                .map(|(c, out)| {
                    let mut err = vec![0.0f64; material_count];
                    for (o, i) in out.iter_mut().zip(c * CHUNK..) {
                        let r = this.source[i] - this.divergence_of(ff, &this.accel, i);
                        err[material[i] as usize] += (-r).max(0.0) as f64;
                        let step = if js.one_sided { r.min(0.0) } else { r };
                        *o = (q[i] - js.omega * step * this.inv_diag[i]).max(0.0);
                    }
                    err
                })
                .collect();
            let mut totals = vec![0.0f64; material_count];
            for e in &chunk_errors {
                for (t, v) in totals.iter_mut().zip(e) {
                    *t += v;
                }
            }
            let mut error = totals
                .iter()
                .zip(&counts)
                .filter(|(_, &c)| c > 0)
                .map(|(t, &c)| (t / c as f64) as Real)
                .fold(0.0, Real::max);
            if self.wall_active {
                // The wall rows: one-sided whatever the solver (a wall sample's pressure only
                // rises within a solve; the two-sided update on these rows diverged under IISPH's
                // ω = ½), and a group of their own in the error.
                error = error.max(self.wall_update(js.omega));
            }
            let converged = error <= js.tolerance;
            if (converged && iterations >= js.min_iterations) || iterations >= js.max_iterations {
                self.next = next;
                return SolveReport {
                    iterations,
                    error,
                    converged,
                };
            }
            q.copy_from_slice(&next);
            if self.wall_active {
                let w = &mut self.wall;
                std::mem::swap(&mut w.q, &mut w.next);
                w.scatter();
            }
            iterations += 1;
        }
    }

    /// Residual and one-sided Jacobi update of the wall rows into their `next`; returns their
    /// mean compression. Rows left out of the solve (`inv_diag` 0: samples that the boundary
    /// alone compresses, where a mesh wall crosses the container) neither count nor move: no
    /// fluid motion can relieve them, and counting them kept every solve at its iteration limit.
    fn wall_update(&mut self, omega: Real) -> Real {
        let w = &mut self.wall;
        let mut next = std::mem::take(&mut w.next);
        let (wr, x, accel, per) = (&*w, &self.x, &self.accel, &self.periodic);
        let partial: Vec<(f64, usize)> = next
            .par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, out)| {
                let (mut e, mut rows) = (0.0f64, 0usize);
                for (o, r) in out.iter_mut().zip(c * CHUNK..) {
                    let inv = wr.inv_diag[r];
                    if inv == 0.0 {
                        *o = 0.0;
                        continue;
                    }
                    let res = wr.source[r] - wr.divergence_of(per, x, accel, r);
                    e += (-res).max(0.0) as f64;
                    rows += 1;
                    *o = (wr.q[r] - omega * res.min(0.0) * inv).max(0.0);
                }
                (e, rows)
            })
            .collect();
        w.next = next;
        let (e, rows) = partial
            .iter()
            .fold((0.0f64, 0usize), |a, p| (a.0 + p.0, a.1 + p.1));
        (e / rows.max(1) as f64) as Real
    }

    /// Bytes held, for memory estimates.
    pub fn bytes(&self) -> usize {
        let v = std::mem::size_of::<Vec3>();
        let r = std::mem::size_of::<Real>();
        self.pair_grad.capacity() * r
            + self.x.capacity() * v
            + (self.grad_sum.capacity() + self.accel.capacity()) * v
            + (self.inv_diag.capacity() + self.inv_rest_density.capacity()) * r
            + (self.source.capacity() + self.next.capacity() + self.unknown.capacity()) * r
            + self.neighbor_count.capacity() * 4
            + self.wall_pair.capacity() * v
            + (self.wall.fluid.capacity() + self.wall.grad.capacity()) * 4
            + (self.wall.q_sample.capacity() + self.wall.pressure.capacity()) * r
            + self.wall.pair_dw.capacity() * r
    }
}

/// Neighbours beyond `EDGE` × the support radius are not counted as neighbours (their weight is
/// below 10⁻⁸ W(0) under the cubic spline).
const EDGE: Real = 0.999;

/// Where the constant-density source counts compression only.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CompressionOnly {
    Nowhere,
    /// At particles with fewer neighbours (dynamic + boundary) than this: the free surface.
    Deficient(u32),
    Everywhere,
}

/// The constant-density solve both DFSPH and IISPH end with. On entry `p.v` holds the predicted
/// velocities v* = v + Δt a_nonpressure; on return the pressure-corrected ones. Source
/// s_i = 1 − ρ̃_i − Δt D_i(v*) (METHODS' ρ̃*), unknown q = p Δt². The warm start is `warm` × the
/// last step's pressure p (in `p.density_warm_start`), not its q: a fluid at rest needs the same
/// p at any Δt, while q = p Δt² would be off by (Δt_new/Δt_old)² whenever the step size changes.
/// Where `compression_only` applies, the source is min(s_i, 0): a particle below rest density
/// does not lend its deficit to its neighbours (see `dfsph.rs`, `iisph.rs`). With
/// `warm_compressed_only` only the rows whose source is a compression start from the last
/// pressure, the others from zero. The wall rows take part, from `warm` × their last pressure.
#[allow(clippy::too_many_arguments)]
pub fn correct_density(
    sys: &mut PressureSystem,
    p: &mut Particles,
    ff: &NeighborList,
    fb: &NeighborList,
    material_count: usize,
    dt: Real,
    js: JacobiSettings,
    warm: Real,
    warm_compressed_only: bool,
    compression_only: CompressionOnly,
) -> SolveReport {
    let (density, rest_density) = (&p.density, &p.rest_density);
    let counts = std::mem::take(&mut sys.neighbor_count);
    sys.set_source(ff, &p.v, |i, d| {
        let s = 1.0 - density[i] / rest_density[i] - dt * d;
        let clamp = match compression_only {
            CompressionOnly::Nowhere => false,
            CompressionOnly::Deficient(min) => counts[i] < min,
            CompressionOnly::Everywhere => true,
        };
        if clamp {
            s.min(0.0)
        } else {
            s
        }
    });
    sys.neighbor_count = counts;
    sys.begin_walls(&p.v, dt, warm);
    let mut q = std::mem::take(&mut sys.unknown);
    sys.warm_start(&p.density_warm_start, warm * dt * dt, &mut q);
    if warm_compressed_only {
        q.par_iter_mut()
            .with_min_len(CHUNK)
            .zip(sys.source.par_iter())
            .for_each(|(q, &s)| {
                if s >= 0.0 {
                    *q = 0.0;
                }
            });
    }
    let report = sys.solve(ff, fb, &p.material, material_count, &mut q, js);
    sys.end_walls(dt);
    let inv_dt = 1.0 / dt;
    let inv_dt2 = inv_dt * inv_dt;
    p.v.par_iter_mut()
        .with_min_len(CHUNK)
        .zip(sys.accel.par_iter())
        .for_each(|(v, a)| *v += *a * inv_dt);
    p.density_warm_start
        .par_iter_mut()
        .with_min_len(CHUNK)
        .zip(q.par_iter())
        .for_each(|(pr, &q)| *pr = q * inv_dt2);
    p.pressure.clone_from(&p.density_warm_start);
    sys.unknown = q;
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::CubicSpline;
    use crate::neighbors::CellGrid;

    /// A jittered 8³ lattice of two materials (ρ₀ 1000 and 3000), no walls.
    fn block() -> (Particles, CubicSpline, Real) {
        let d = 0.1;
        let mut p = Particles::default();
        let mut seed = 1u64;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as Real / (1u64 << 53) as Real - 0.5
        };
        for i in 0..8 {
            for j in 0..8 {
                for k in 0..8 {
                    let x = Vec3::new(i as Real, j as Real, k as Real) * d
                        + Vec3::new(rnd(), rnd(), rnd()) * (0.2 * d);
                    let rho0 = if i < 4 { 1000.0 } else { 3000.0 };
                    p.push(x, Vec3::ZERO, rho0 * d * d * d, rho0, (i >= 4) as u16);
                }
            }
        }
        (p, CubicSpline::new(2.0 * d), d)
    }

    fn lists(p: &Particles, h: Real) -> (NeighborList, NeighborList) {
        let grid = CellGrid::build(&p.x, h);
        (
            grid.neighbors(&p.x, h, true),
            NeighborList {
                offsets: vec![0; p.len() + 1],
                indices: vec![],
            },
        )
    }

    fn number_density(p: &Particles, k: &CubicSpline) -> Vec<f64> {
        (0..p.len())
            .map(|i| {
                (0..p.len())
                    .map(|j| (p.rest_volume[j] * k.value(p.x[i] - p.x[j])) as f64)
                    .sum()
            })
            .collect()
    }

    // The deficiency rules count neighbours inside the support: on an exact lattice at h = 2d,
    // the neighbours at exactly 2d (weight 0) must not count, whatever the rounding puts them on
    // either side of the search radius. Interior 26 (the 3 × 3 × 3 cube), top face 17.
    #[test]
    fn neighbour_counts_leave_out_the_support_edge() {
        for d in [0.02 as Real, 0.1, 0.0125] {
            let mut p = Particles::default();
            for i in 0..7 {
                for j in 0..7 {
                    for k in 0..7 {
                        let x = Vec3::new(i as Real, j as Real, k as Real) * d;
                        p.push(x, Vec3::ZERO, 1000.0 * d * d * d, 1000.0, 0);
                    }
                }
            }
            let k = CubicSpline::new(2.0 * d);
            let (ff, fb) = lists(&p, k.support());
            let mut sys = PressureSystem::default();
            sys.build(&k, &p, &ff, &fb, &BoundarySet::default(), &Periodic::none());
            let at = |i: usize, j: usize, l: usize| sys.neighbor_count[(i * 7 + j) * 7 + l];
            assert_eq!(at(3, 3, 3), 26, "interior, d = {d}");
            assert_eq!(at(3, 6, 3), 17, "top face, d = {d}");
        }
    }

    // L q = D(G q) is the first-order change of ρ̃ when particles move by G q: the operator the
    // solvers invert is the linearisation of the constraint they enforce.
    #[test]
    fn operator_is_the_linearised_density_change() {
        let (mut p, k, _) = block();
        let (ff, fb) = lists(&p, k.support());
        let mut sys = PressureSystem::default();
        sys.build(&k, &p, &ff, &fb, &BoundarySet::default(), &Periodic::none());
        let q: Vec<Real> = (0..p.len()).map(|i| ((i * 7919) % 13) as Real).collect();
        sys.gradient(&ff, &fb, &q);
        let disp = sys.accel.clone();
        let mut lq = Vec::new();
        sys.divergence(&ff, &disp, &mut lq);
        let before = number_density(&p, &k);
        let eps = 1e-4 / disp.iter().map(|a| a.length()).fold(0.0, Real::max);
        for (x, a) in p.x.iter_mut().zip(&disp) {
            *x += *a * eps;
        }
        let after = number_density(&p, &k);
        let scale = lq.iter().map(|v| v.abs()).fold(0.0, Real::max) as f64;
        for i in 0..p.len() {
            let fd = (after[i] - before[i]) / eps as f64;
            assert!(
                (fd - lq[i] as f64).abs() < 0.02 * scale,
                "{i}: {fd} vs {}",
                lq[i]
            );
        }
    }

    // Pressure forces between particles are equal and opposite: Σ m_i (G q)_i = 0.
    #[test]
    fn pressure_forces_conserve_momentum_across_density_ratios() {
        let (p, k, _) = block();
        let (ff, fb) = lists(&p, k.support());
        let mut sys = PressureSystem::default();
        sys.build(&k, &p, &ff, &fb, &BoundarySet::default(), &Periodic::none());
        let q: Vec<Real> = (0..p.len()).map(|i| 1.0 + (i % 5) as Real).collect();
        sys.gradient(&ff, &fb, &q);
        let total: Vec3 = (0..p.len()).map(|i| sys.accel[i] * p.mass[i]).sum();
        let scale: Real = (0..p.len())
            .map(|i| (sys.accel[i] * p.mass[i]).length())
            .sum();
        assert!(total.length() < 1e-5 * scale, "{total} vs {scale}");
    }

    // A wall row's unknown moves the fluid by G: its rate D_b is the first-order change of that
    // sample's ρ̃_b, and the fluid rows see the wall through the transpose (momentum goes into
    // the wall only).
    #[test]
    fn wall_rows_are_the_linearised_wall_density_change() {
        let (mut p, k, d) = block();
        // Lift the block one spacing above a 2-layer lattice wall under it.
        for x in p.x.iter_mut() {
            x.y += d;
        }
        let mut wall = Vec::new();
        for l in 0..2 {
            for i in -2..10 {
                for j in -2..10 {
                    wall.push(Vec3::new(i as Real * d, -(l as Real) * d, j as Real * d));
                }
            }
        }
        let b = BoundarySet::with_lattice(Vec::new(), wall, d * d * d, &k, Periodic::none());
        let h = k.support();
        let grid = CellGrid::build(&p.x, h);
        let ff = grid.neighbors(&p.x, h, true);
        let fb = b.grid.neighbors(&p.x, h, false);
        let mut sys = PressureSystem::default();
        sys.build(&k, &p, &ff, &fb, &b, &Periodic::none());
        assert!(sys.wall.len() > 50, "{} wall rows", sys.wall.len());
        sys.begin_walls(&p.v, 1.0, 0.0);
        for (r, q) in sys.wall.q.iter_mut().enumerate() {
            *q = 1.0 + (r % 3) as Real;
        }
        sys.wall.scatter();
        sys.gradient(&ff, &fb, &vec![0.0; p.len()]);
        let disp = sys.accel.clone();
        let rate: Vec<Real> = (0..sys.wall.len())
            .map(|r| sys.wall.divergence_of(&Periodic::none(), &sys.x, &disp, r))
            .collect();
        let density = |p: &Particles, r: usize| -> f64 {
            let xb = sys.wall.x[r];
            (0..p.len())
                .map(|f| (p.rest_volume[f] * k.value(p.x[f] - xb)) as f64)
                .sum()
        };
        let before: Vec<f64> = (0..sys.wall.len()).map(|r| density(&p, r)).collect();
        let eps = 1e-4 / disp.iter().map(|a| a.length()).fold(0.0, Real::max);
        for (x, a) in p.x.iter_mut().zip(&disp) {
            *x += *a * eps;
        }
        let scale = rate.iter().map(|v| v.abs()).fold(0.0, Real::max) as f64;
        assert!(scale > 0.0);
        for r in 0..sys.wall.len() {
            let fd = (density(&p, r) - before[r]) / eps as f64;
            assert!(
                (fd - rate[r] as f64).abs() < 0.02 * scale,
                "row {r}: {fd} vs {}",
                rate[r]
            );
        }
        // Positive wall pressures push the fluid away from the wall (up).
        let push: Real = (0..p.len()).map(|i| disp[i].y * p.mass[i]).sum();
        assert!(push > 0.0, "net push {push}");
    }
}
