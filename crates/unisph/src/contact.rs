//! A minimum-distance guard between bodies: the last line of contact handling, after the pressure
//! solve.
//!
//! The shared pressure solve keeps every neighbourhood at its rest density, which is what makes
//! bodies collide with each other and with fluids (DESIGN.md, step 6). It constrains neighbourhood
//! sums, not pair distances, so two particles of different bodies can still come close: water
//! flowing round the lower edge of a sinking cube reached 0.455 d of the cube's corner particles
//! with both at their rest densities (for scale, two water particles in the same run came to
//! 0.165 d), and under IISPH two cube corners, whose neighbourhoods are a quarter empty and so
//! below the density constraint, met at 0.459 d. A particle that far into another body's layer is
//! interpenetration.
//!
//! This guard acts on the velocities the pressure solve left, before positions move. Every pair
//! (i, j) of neighbours of different bodies (a fluid counts as one body, walls are not included)
//! whose distance at the end of the step, to first order r + Δt (v_i − v_j)·n, would fall below
//! the contact distance r_c gets the normal impulse that brings it to r_c: an inelastic,
//! momentum-conserving collision of the two particles, shared by inverse mass (clamped particles
//! have none to share). Since |x_ij + Δt v_ij| ≥ r + Δt v_ij·n, a pair that satisfies the linear
//! condition is at least r_c apart after the step. The pairs are swept Gauss–Seidel in a fixed
//! order until none is violated (or the sweep limit), so the result does not depend on the thread
//! count. Pairs closer than r_c at the start are pushed out over one step.
//!
//! The guard is inactive while the pressure solve keeps bodies apart (interfaces sit near one
//! spacing); it corrects the rare pairs that slip through. `StepStats::contacts` counts them.

use rayon::prelude::*;

use crate::elasticity::Solids;
use crate::neighbors::NeighborList;
use crate::particles::Particles;
use crate::periodic::Periodic;
use crate::report::CountSpec;
use crate::stage::{Filter, Stage, StageRun, StepContext};
use crate::{Real, Vec3};

/// What the guard reports each step.
pub const CONTACTS: CountSpec = CountSpec {
    key: "contacts",
    label: "contact guard",
    noun: "pairs of different bodies held apart",
};

/// Settings of the guard.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactGuard {
    /// Contact distance r_c over the particle spacing d; 0 switches the guard off.
    pub distance: Real,
    /// Most Gauss–Seidel sweeps over the violated pairs per step.
    pub sweeps: u32,
}

impl Default for ContactGuard {
    fn default() -> Self {
        Self {
            distance: 0.55,
            sweeps: 20,
        }
    }
}

/// One candidate pair: particle indices, the unit normal from j to i, the distance.
#[derive(Clone, Copy)]
struct Pair {
    i: u32,
    j: u32,
    n: Vec3,
    r: Real,
}

/// The step a sweep is for: periodic axes, Δt (s) and the particle spacing d (m).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Pairing {
    pub periodic: Periodic,
    pub dt: Real,
    pub spacing: Real,
}

/// Reused arrays.
#[derive(Clone, Debug, Default)]
pub(crate) struct ContactScratch {
    /// Body of each particle (`u32::MAX` for fluid).
    label: Vec<u32>,
    /// Inverse mass of each particle (0 for clamped solids).
    inv_mass: Vec<Real>,
}

impl ContactGuard {
    /// Apply the guard to `p.v` for a step of `step.dt` (positions are those the step will move
    /// from); returns the number of pairs it corrected.
    pub(crate) fn apply(
        &self,
        solids: &Solids,
        p: &mut Particles,
        nb: &NeighborList,
        step: Pairing,
        scratch: &mut ContactScratch,
    ) -> u32 {
        let (per, dt, spacing) = (&step.periodic, step.dt, step.spacing);
        let one_body = solids.len() == p.len() && solids.body.iter().all(|&b| b == solids.body[0]);
        if self.distance <= 0.0 || solids.is_empty() || dt <= 0.0 || one_body {
            return 0;
        }
        let r_c = self.distance * spacing;
        let n = p.len();
        let (label, inv_mass) = (&mut scratch.label, &mut scratch.inv_mass);
        label.clear();
        label.resize(n, u32::MAX);
        inv_mass.clear();
        inv_mass.extend(p.mass.iter().map(|&m| 1.0 / m));
        // The solids' particle indices this step (found by `Solids::gather` after the reorder).
        let solid_index = &solids.index;
        for (s, &i) in solid_index.iter().enumerate() {
            label[i as usize] = solids.body[s];
            if solids.fixed[s] {
                inv_mass[i as usize] = 0.0;
            }
        }
        // Every cross-body pair has a solid in it: collect from the solids' neighbour lists, a
        // solid–solid pair once (from its lower index), in solid order. Only pairs that could end
        // the step closer than r_c (r − Δt |v_ij| < r_c) are candidates.
        let (x, v, label) = (&p.x, &p.v, &*label);
        let pairs: Vec<Pair> = solid_index
            .par_iter()
            .with_min_len(crate::parallel::CHUNK)
            .flat_map_iter(|&i| {
                let i = i as usize;
                let (xi, vi, b) = (x[i], v[i], label[i]);
                nb.of(i).iter().filter_map(move |&j| {
                    let j = j as usize;
                    let lj = label[j];
                    if lj == b || (lj != u32::MAX && j < i) {
                        return None;
                    }
                    let d = per.delta(xi, x[j]);
                    let r = d.length();
                    (r > 0.0 && r - dt * (vi - v[j]).length() < r_c).then(|| Pair {
                        i: i as u32,
                        j: j as u32,
                        n: d / r,
                        r,
                    })
                })
            })
            .collect();
        let mut corrected = vec![false; pairs.len()];
        let v = &mut p.v;
        for _ in 0..self.sweeps {
            let mut violated = false;
            for (k, c) in pairs.iter().enumerate() {
                let (i, j) = (c.i as usize, c.j as usize);
                let (wi, wj) = (inv_mass[i], inv_mass[j]);
                if wi + wj == 0.0 {
                    continue;
                }
                // Closing speed the pair may have and still end at r_c.
                let allowed = (r_c - c.r) / dt;
                let u = (v[i] - v[j]).dot(c.n);
                // A relative tolerance, so a pair brought to r_c is not swept again for rounding.
                if u < allowed - 1e-6 * allowed.abs().max(u.abs()) {
                    let impulse = (allowed - u) / (wi + wj);
                    v[i] += c.n * (impulse * wi);
                    v[j] -= c.n * (impulse * wj);
                    corrected[k] = true;
                    violated = true;
                }
            }
            if !violated {
                break;
            }
        }
        corrected.iter().filter(|&&c| c).count() as u32
    }
}

/// After the pressure solve: the clamped solids held still, then the contact guard.
#[derive(Default)]
pub struct SolidGuard {
    pub guard: ContactGuard,
    scratch: ContactScratch,
}

impl SolidGuard {
    pub fn new(guard: ContactGuard) -> Self {
        Self {
            guard,
            scratch: ContactScratch::default(),
        }
    }
}

impl Stage for SolidGuard {
    fn name(&self) -> &'static str {
        "contact guard"
    }

    fn counts(&self) -> &'static [CountSpec] {
        &[CONTACTS]
    }

    fn estimated_bytes(&self, p: &Particles, _: &crate::stage::Sizes) -> usize {
        // A body label and an inverse mass per particle.
        p.len() * (4 + std::mem::size_of::<Real>())
    }
}

impl Filter for SolidGuard {
    fn filter(&mut self, ctx: &StepContext, p: &mut Particles, run: &mut StageRun) {
        let solids = ctx.solids;
        solids.hold_fixed(p);
        if solids.is_empty() {
            return;
        }
        let step = Pairing {
            periodic: *ctx.periodic,
            dt: ctx.dt,
            spacing: ctx.spacing,
        };
        let (guard, scratch) = (&self.guard, &mut self.scratch);
        let n = run.profile.time("contact guard", || {
            guard.apply(solids, p, ctx.neighbors, step, scratch)
        });
        run.stats.count(&CONTACTS, n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Particles at `x` with velocities `v` and masses `m`; the first `solids` are solids of body
    /// 0 (the first of them clamped when `clamp`), the rest fluid; all are neighbours of all.
    fn setup(
        x: &[Vec3],
        v: &[Vec3],
        m: &[Real],
        solids: usize,
        clamp: bool,
    ) -> (Solids, Particles, NeighborList) {
        let mut p = Particles::default();
        for k in 0..x.len() {
            p.push(x[k], v[k], m[k], 1000.0, 0);
        }
        let mut s = Solids::default();
        for k in 0..solids {
            s.id.push(k as u32);
            s.body.push(0);
            s.fixed.push(clamp && k == 0);
            s.index.push(k as u32);
        }
        let n = x.len() as u32;
        let mut nb = NeighborList {
            offsets: vec![0],
            indices: vec![],
        };
        for i in 0..n {
            nb.indices.extend((0..n).filter(|&j| j != i));
            nb.offsets.push(nb.indices.len() as u32);
        }
        (s, p, nb)
    }

    fn pairing(dt: Real, spacing: Real) -> Pairing {
        Pairing {
            periodic: Periodic::none(),
            dt,
            spacing,
        }
    }

    fn momentum(p: &Particles) -> Vec3 {
        (0..p.len()).map(|i| p.v[i] * p.mass[i]).sum()
    }

    #[test]
    fn a_head_on_pair_ends_the_step_at_the_contact_distance_with_its_momentum() {
        // A solid (2 kg) and a fluid particle (1 kg) 0.6 d apart closing at 3 m/s; d = 0.1 m,
        // Δt = 0.01 s: unguarded they would end 0.3 d apart.
        let d = 0.1;
        let x = [Vec3::ZERO, Vec3::new(0.06, 0.0, 0.0)];
        let v = [Vec3::new(1.0, 0.5, 0.0), Vec3::new(-2.0, 0.0, 0.0)];
        let (s, mut p, nb) = setup(&x, &v, &[2.0, 1.0], 1, false);
        let before = momentum(&p);
        let guard = ContactGuard::default();
        let dt = 0.01;
        let n = guard.apply(
            &s,
            &mut p,
            &nb,
            pairing(dt, d),
            &mut ContactScratch::default(),
        );
        assert_eq!(n, 1);
        // Along the normal (the tangential slip adds a little to the distance).
        let end = (x[1] + p.v[1] * dt - x[0] - p.v[0] * dt).x;
        assert!((end - 0.55 * d).abs() < 1e-5, "ends {end} m apart along x");
        assert!((momentum(&p) - before).length() < 1e-5);
        // The tangential velocity is untouched.
        assert!((p.v[0].y - 0.5).abs() < 1e-6);
    }

    #[test]
    fn pairs_far_enough_apart_or_of_one_body_are_left_alone() {
        let d = 0.1;
        let dt = 0.01;
        let guard = ContactGuard::default();
        // Closing at 1 m/s from 0.8 d: 0.7 d after the step.
        let x = [Vec3::ZERO, Vec3::new(0.08, 0.0, 0.0)];
        let v = [Vec3::new(0.5, 0.0, 0.0), Vec3::new(-0.5, 0.0, 0.0)];
        let (s, mut p, nb) = setup(&x, &v, &[1.0, 1.0], 1, false);
        assert_eq!(
            guard.apply(
                &s,
                &mut p,
                &nb,
                pairing(dt, d),
                &mut ContactScratch::default()
            ),
            0
        );
        assert_eq!(p.v, v);
        // Two particles of one body closing fast: the elastic forces' business, not contact.
        let v = [Vec3::new(5.0, 0.0, 0.0), Vec3::new(-5.0, 0.0, 0.0)];
        let (s, mut p, nb) = setup(&x, &v, &[1.0, 1.0], 2, false);
        assert_eq!(
            guard.apply(
                &s,
                &mut p,
                &nb,
                pairing(dt, d),
                &mut ContactScratch::default()
            ),
            0
        );
        assert_eq!(p.v, v);
    }

    #[test]
    fn a_clamped_solid_stops_a_crowd_that_converges_on_it() {
        // A clamped solid at the origin, four fluid particles converging on it from 0.6 d along
        // ±x and ±y at 4 m/s, which also close on each other: every pair of different bodies
        // ends the step at least 0.55 d apart, and the clamped particle does not move.
        let d = 0.1;
        let dt = 0.01;
        let dirs = [Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y];
        let mut x = vec![Vec3::ZERO];
        let mut v = vec![Vec3::ZERO];
        for dir in dirs {
            x.push(dir * 0.06);
            v.push(-dir * 4.0);
        }
        let (s, mut p, nb) = setup(&x, &v, &[1.0; 5], 1, true);
        let n = ContactGuard::default().apply(
            &s,
            &mut p,
            &nb,
            pairing(dt, d),
            &mut ContactScratch::default(),
        );
        assert_eq!(n, 4);
        assert_eq!(p.v[0], Vec3::ZERO);
        for (k, (xk, vk)) in x.iter().zip(&p.v).enumerate().skip(1) {
            let end = (*xk + *vk * dt).length();
            assert!(
                end >= 0.55 * d * (1.0 - 1e-5),
                "particle {k} ends {end} m from the solid"
            );
        }
    }
}
