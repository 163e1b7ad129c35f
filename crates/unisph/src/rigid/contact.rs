//! Rigid–rigid and rigid–wall contact as a density deviation (Gissler et al. 2019, METHODS.md
//! §11): each sample r of a dynamic body with samples k of other bodies or walls within h has
//! ρ̃_r = 1 + Σ_k V_k W_rk (its own body's samples count exactly 1: that is what their Akinci volume
//! means) and the constraint ρ̃_r ≤ 1, with an unknown q_r ≥ 0 in the units of the fluid's q. The
//! pair impulses −V_r V_k (q_r + q_k) ∇W_rk are the transpose of the constraint gradients, so the
//! contact forces are equal and opposite and the relaxed Jacobi on them is a projection.
//!
//! The constraint is ρ̃_r ≤ 1 + `TOUCHING`, the overlap of two bodies whose surfaces touch (their
//! sample layers, each d/2 inside its surface, a spacing d apart), not the PR's ρ̃_r ≤ 1 (which
//! holds only with no foreign sample within h, so that bodies rest almost h apart).

use rayon::prelude::*;

use crate::boundary::BoundarySet;
use crate::kernel::Kernel;
use crate::neighbors::NeighborList;
use crate::pressure::coupling::Solve;
use crate::rigid::{Body, Motion, CONTACT_OMEGA};
use crate::{Real, Vec3};

/// The contact rows of a step.
#[derive(Clone, Default)]
pub struct Contacts {
    /// Sample (local index) of each row, and the row of each sample (`u32::MAX`: none).
    sample: Vec<u32>,
    row_of: Vec<u32>,
    /// Per row: foreign neighbours (CSR): global boundary index, V_k ∇W_rk, W_rk.
    offsets: Vec<u32>,
    other: Vec<u32>,
    grad: Vec<Vec3>,
    weight: Vec<Real>,
    /// Per row: ρ̃_r, 1/a_rr (0: out of the solve), source, unknown and next iterate,
    /// impulse of the current iterate.
    density: Vec<Real>,
    inv_diag: Vec<Real>,
    source: Vec<Real>,
    q: Vec<Real>,
    next: Vec<Real>,
    impulse: Vec<Vec3>,
    /// Contact rows per body, V_r per row.
    per_body: Vec<u32>,
    volume: Vec<Real>,
    /// Error of the last iterate (mean compression, or compression rate, over the rows).
    error: Real,
    /// Last solution per sample: density-solve pressure (Pa), divergence-solve q (Pa s).
    last_pressure: Vec<Real>,
    last_divergence: Vec<Real>,
    /// Global index of the first body sample.
    first: usize,
    /// Each body sample's wall and moving samples within h, kept for their allocations
    /// (`CellGrid::neighbors_into` sizes its search from the last one).
    walls: NeighborList,
    moving: NeighborList,
}

/// ρ̃_r − 1 of bodies that touch: Σ_k V_k W_rk of a sample a spacing d from a lattice wall's
/// first layer (0.15 under the cubic spline at h = 2d; 0.21 from a plane of Akinci samples). The
/// PR's constraint is ρ̃_r ≤ 1, no foreign sample within h: bodies then rest with their sample
/// layers ≈ 0.9 h apart, and a box placed on a floor (sample layers d apart, surfaces touching)
/// was thrown 9 cm up at the start. With ρ̃_r ≤ 1 + 0.15 they rest touching.
const TOUCHING: Real = 0.15;

/// Fraction of a contact row's overlap (ρ̃_r − 1) the density solve removes per step. The PR
/// removes all of it (α = 1): a heavy box (ρ_b/ρ_f = 10) landing on a lattice floor at 1.66 m/s
/// came off it at +0.79 m/s, then +1.42 m/s, pushed out of the overlap it had made within the step
/// it made it. With α = 0.2 the overlap goes over a few steps and the landing stays inelastic; a
/// resting body still settles to within the tolerance.
const POSITION_CORRECTION: Real = 0.2;

/// Friction passes per step (see `Contacts::friction`).
const FRICTION_PASSES: usize = 8;

/// Smallest |g_r| h of a contact row in the solve (g_r = Σ_k V_k ∇W_rk).
const EDGE_ROW: Real = 0.02;

/// u K u for the mobility K = I/M − [ℓ]× I⁻¹ [ℓ]× of a body at lever arm ℓ.
#[inline]
pub(crate) fn mobility(m: &Motion, lever: Vec3, u: Vec3) -> Real {
    let t = lever.cross(u);
    u.length_squared() * m.inv_mass + t.dot(m.inv_inertia * t)
}

impl Contacts {
    /// The last solution per sample, the next solve's warm start, for checkpoints.
    pub fn state(
        &mut self,
        s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        s.value("contacts/last_pressure", &mut self.last_pressure)?;
        s.value("contacts/last_divergence", &mut self.last_divergence)
    }

    pub fn rows(&self) -> usize {
        self.sample.len()
    }

    pub fn error(&self) -> Real {
        self.error
    }

    /// Find each dynamic sample's foreign neighbours, and set up the rows.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn build<K: Kernel>(
        &mut self,
        k: &K,
        boundary: &BoundarySet,
        first: usize,
        x: &[Vec3],
        lever: &[Vec3],
        volume: &[Real],
        body_of: &[u32],
        bodies: &[Body],
        motion: &[Motion],
    ) {
        let n = x.len();
        let h = k.support();
        self.first = first;
        self.last_pressure.resize(n, 0.0);
        self.last_divergence.resize(n, 0.0);
        let (mut walls, mut moving) = (
            std::mem::take(&mut self.walls),
            std::mem::take(&mut self.moving),
        );
        boundary.grid.neighbors_into(x, h, false, &mut walls);
        boundary.moving_grid.neighbors_into(x, h, true, &mut moving);
        let entries: Vec<Vec<(u32, Vec3, Real)>> = (0..n)
            .into_par_iter()
            .map(|s| {
                let body = body_of[s];
                if bodies[body as usize].kinematic {
                    return Vec::new();
                }
                let mut e = Vec::new();
                let mut add = |kb: usize| {
                    let r = x[s] - boundary.x[kb];
                    let w = k.value(r);
                    if w > 0.0 {
                        e.push((kb as u32, k.grad(r) * boundary.volume[kb], w));
                    }
                };
                for &kb in walls.of(s) {
                    add(kb as usize);
                }
                for &j in moving.of(s) {
                    if body_of[j as usize] != body {
                        add(first + j as usize);
                    }
                }
                e
            })
            .collect();
        (self.walls, self.moving) = (walls, moving);
        for v in [&mut self.sample, &mut self.offsets, &mut self.other] {
            v.clear();
        }
        self.grad.clear();
        self.weight.clear();
        self.row_of.clear();
        self.row_of.resize(n, u32::MAX);
        self.offsets.push(0);
        for (s, e) in entries.iter().enumerate() {
            if e.is_empty() {
                continue;
            }
            self.row_of[s] = self.sample.len() as u32;
            self.sample.push(s as u32);
            for &(kb, g, w) in e {
                self.other.push(kb);
                self.grad.push(g);
                self.weight.push(w);
            }
            self.offsets.push(self.other.len() as u32);
        }
        let m = self.sample.len();
        let rows: Vec<(Real, Real)> = (0..m)
            .into_par_iter()
            .map(|r| {
                let s = self.sample[r] as usize;
                let (a, e) = (self.offsets[r] as usize, self.offsets[r + 1] as usize);
                let mut rho = 1.0;
                let mut g = Vec3::ZERO;
                let mut foreign = 0.0;
                for ((&kb, &gk), &w) in self.other[a..e]
                    .iter()
                    .zip(&self.grad[a..e])
                    .zip(&self.weight[a..e])
                {
                    let kb = kb as usize;
                    rho += boundary.volume[kb] * w;
                    g += gk;
                    if kb >= first {
                        let j = kb - first;
                        foreign += mobility(&motion[body_of[j] as usize], lever[j], gk);
                    }
                }
                let own = mobility(&motion[body_of[s] as usize], lever[s], g);
                let diag = volume[s] * (own + foreign);
                // A row whose foreign samples all lie at the edge of the support (|g| h below
                // 0.02: beyond ≈ 0.9 h under the cubic spline; one neighbour at d gives 0.48)
                // stays out: its push moves nothing, so its pressure would grow without bound
                // and, warm-started, burst out once the samples come closer.
                let inv = if g.length() * h >= EDGE_ROW && diag > 0.0 && diag.is_finite() {
                    1.0 / diag
                } else {
                    0.0
                };
                (rho, inv)
            })
            .collect();
        self.density.clear();
        self.density.extend(rows.iter().map(|r| r.0));
        self.inv_diag.clear();
        self.inv_diag.extend(rows.iter().map(|r| r.1));
        self.per_body.clear();
        self.per_body.resize(bodies.len(), 0);
        for (&s, &inv) in self.sample.iter().zip(&self.inv_diag) {
            if inv > 0.0 {
                self.per_body[body_of[s as usize] as usize] += 1;
            }
        }
        self.volume.clear();
        self.volume
            .extend(self.sample.iter().map(|&s| volume[s as usize]));
        for v in [&mut self.source, &mut self.q, &mut self.next] {
            v.clear();
            v.resize(m, 0.0);
        }
        self.impulse.clear();
        self.impulse.resize(m, Vec3::ZERO);
        self.error = 0.0;
    }

    /// Rate of change of ρ̃_r under sample velocities (or displacements) `v` (global indices;
    /// walls at rest).
    #[inline]
    fn rate(&self, r: usize, first: usize, v: &[Vec3]) -> Real {
        let s = self.sample[r] as usize;
        let (a, e) = (self.offsets[r] as usize, self.offsets[r + 1] as usize);
        let vr = v[first + s];
        let mut d = 0.0;
        for (&kb, &g) in self.other[a..e].iter().zip(&self.grad[a..e]) {
            let kb = kb as usize;
            let vk = if kb >= first { v[kb] } else { Vec3::ZERO };
            d += (vr - vk).dot(g);
        }
        d
    }

    /// Sources from the samples' velocities `v` at the start of the solve, and warm starts.
    /// `last_dt` is the last density solve's Δt: in the divergence solve a row short of
    /// touching may still approach by what it lacks over one such step.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn begin(
        &mut self,
        solve: Solve,
        dt: Real,
        last_dt: Real,
        warm: Real,
        first: usize,
        v: &[Vec3],
    ) {
        let this = &*self;
        let source: Vec<Real> = (0..self.rows())
            .into_par_iter()
            .map(|r| {
                let rate = this.rate(r, first, v);
                let room = 1.0 + TOUCHING - this.density[r];
                // Room left before touching may be closed in one step; an overlap is removed at
                // the rate α.
                let room = room.max(0.0) + POSITION_CORRECTION * room.min(0.0);
                match solve {
                    Solve::Density => room - dt * rate,
                    Solve::Divergence => room.max(0.0) / last_dt - rate.max(0.0),
                }
            })
            .collect();
        self.source = source;
        for r in 0..self.rows() {
            let s = self.sample[r] as usize;
            let last = match solve {
                Solve::Density => self.last_pressure[s] * dt * dt,
                Solve::Divergence => self.last_divergence[s],
            };
            self.q[r] = if self.inv_diag[r] > 0.0 {
                (warm * last).max(0.0)
            } else {
                0.0
            };
        }
    }

    /// Add the contact impulses of the current unknowns to the samples' impulses (local
    /// indices): −V_r Σ_k V_k (q_r + q_k) ∇W_rk.
    pub(crate) fn add_impulses(&mut self, impulse: &mut [Vec3]) {
        let this = &*self;
        let per_row: Vec<Vec3> = (0..self.rows())
            .into_par_iter()
            .map(|r| this.row_impulse(r))
            .collect();
        for (r, p) in per_row.iter().enumerate() {
            impulse[self.sample[r] as usize] += *p;
        }
        self.impulse = per_row;
    }

    fn row_impulse(&self, r: usize) -> Vec3 {
        let (a, e) = (self.offsets[r] as usize, self.offsets[r + 1] as usize);
        let mut p = Vec3::ZERO;
        let first = self.first;
        for (&kb, &g) in self.other[a..e].iter().zip(&self.grad[a..e]) {
            let qk = if (kb as usize) >= first {
                let row = self.row_of[kb as usize - first];
                if row == u32::MAX {
                    0.0
                } else {
                    self.q[row as usize]
                }
            } else {
                0.0
            };
            p -= g * (self.q[r] + qk);
        }
        p * self.volume[r]
    }

    /// Residuals under the sample displacements `u` (global indices), the error, and the
    /// relaxed, clamped update into the next unknowns.
    pub(crate) fn relax(&mut self, u: &[Vec3], first: usize, body_of: &[u32]) {
        let this = &*self;
        let parts: Vec<(Real, Real)> = (0..self.rows())
            .into_par_iter()
            .map(|r| {
                if this.inv_diag[r] == 0.0 {
                    return (0.0, 0.0);
                }
                let res = this.source[r] - this.rate(r, first, u);
                let s = this.sample[r] as usize;
                let omega = CONTACT_OMEGA / this.per_body[body_of[s] as usize] as Real;
                (
                    (-res).max(0.0),
                    (this.q[r] - omega * res * this.inv_diag[r]).max(0.0),
                )
            })
            .collect();
        let mut e = 0.0f64;
        for (r, &(err, next)) in parts.iter().enumerate() {
            e += err as f64;
            self.next[r] = next;
        }
        let active = self.per_body.iter().map(|&n| n as usize).sum::<usize>();
        self.error = (e / active.max(1) as f64) as Real;
    }

    pub(crate) fn accept(&mut self) {
        std::mem::swap(&mut self.q, &mut self.next);
    }

    /// Keep the solution per sample for the next warm start.
    pub(crate) fn end(&mut self, density: bool, dt: Real) {
        let last = if density {
            &mut self.last_pressure
        } else {
            &mut self.last_divergence
        };
        last.iter_mut().for_each(|p| *p = 0.0);
        for (&s, &q) in self.sample.iter().zip(&self.q) {
            last[s as usize] = if density { q / (dt * dt) } else { q };
        }
    }

    /// Coulomb friction from each row's normal impulse N_r: opposing the sliding of its sample
    /// against the weighted mean velocity of its foreign neighbours, at most μ N_r in all, and in
    /// each pass at most what stops the sliding when the body's n_c contact samples all push
    /// (the PR's anti-reversal cap, with the lever arm x_r − c). The cap counts the rotation a
    /// push also causes, so one pass stops only part of the sliding: a box at rest on a 10° slope
    /// (μ = 0.2, tan θ < μ) crept at 0.1 m/s² with a single pass. `FRICTION_PASSES` passes
    /// (Jacobi over the rows, the bodies' velocities updated between them) spend the budget.
    pub(crate) fn friction(
        &self,
        dt: Real,
        first: usize,
        lever: &[Vec3],
        bodies: &mut [Body],
        motion: &[Motion],
        body_of: &[u32],
    ) {
        let mut budget: Vec<Real> = (0..self.rows())
            .map(|r| {
                let mu = bodies[body_of[self.sample[r] as usize] as usize].friction;
                if self.inv_diag[r] == 0.0 {
                    0.0
                } else {
                    mu * self.impulse[r].length() / dt
                }
            })
            .collect();
        for _ in 0..FRICTION_PASSES {
            let vel = |s: usize| {
                let b = &bodies[body_of[s] as usize];
                b.velocity + b.angular_velocity.cross(lever[s])
            };
            let impulses: Vec<Vec3> = (0..self.rows())
                .map(|r| {
                    if budget[r] <= 0.0 {
                        return Vec3::ZERO;
                    }
                    let s = self.sample[r] as usize;
                    let b = body_of[s] as usize;
                    // The contact normal is the direction of the row's push (the mean of its
                    // kernel gradients), not the sample's surface normal: along a box's edges
                    // that normal is diagonal, and N taken along it carried 18 % less than the
                    // body's weight.
                    let n = self.impulse[r].normalize_or_zero();
                    let (a, e) = (self.offsets[r] as usize, self.offsets[r + 1] as usize);
                    let (mut vk, mut wsum) = (Vec3::ZERO, 0.0);
                    for (&kb, &w) in self.other[a..e].iter().zip(&self.weight[a..e]) {
                        let kb = kb as usize;
                        if kb >= first {
                            vk += vel(kb - first) * w;
                        }
                        wsum += w;
                    }
                    let rel = vel(s) - vk / wsum;
                    let slide = rel - n * rel.dot(n);
                    let speed = slide.length();
                    if speed < 1e-9 {
                        return Vec3::ZERO;
                    }
                    let t = slide / speed;
                    // The other body brakes the same sliding from its side: the cap counts both
                    // mobilities, or the two would each stop it and reverse it (a stack of five
                    // boxes then shook at 1 cm/s).
                    let mut other = 0.0;
                    for (&kb, &w) in self.other[a..e].iter().zip(&self.weight[a..e]) {
                        let kb = kb as usize;
                        if kb >= first {
                            let j = kb - first;
                            other += w * mobility(&motion[body_of[j] as usize], lever[j], t);
                        }
                    }
                    let k = mobility(&motion[b], lever[s], t) + other / wsum;
                    let cap = if k > 0.0 {
                        speed / (self.per_body[b] as Real * k)
                    } else {
                        0.0
                    };
                    -t * budget[r].min(cap)
                })
                .collect();
            let mut any = false;
            for (r, j) in impulses.iter().enumerate() {
                if *j == Vec3::ZERO {
                    continue;
                }
                any = true;
                budget[r] -= j.length();
                let s = self.sample[r] as usize;
                let m = &motion[body_of[s] as usize];
                let b = &mut bodies[body_of[s] as usize];
                if b.kinematic {
                    continue;
                }
                b.velocity += *j * m.inv_mass;
                b.angular_velocity += m.inv_inertia * lever[s].cross(*j);
            }
            if !any {
                break;
            }
        }
    }
}
