//! Fluid that a scene places too close to a wall or to other fluid. A particle that starts
//! compressed is pushed out within the first step by the implicit solvers, and the velocity that
//! takes stays in the fluid: a water block filling an OBJ box at a gap of d from its one-layer
//! Akinci walls reads 6.4 % compressed along them, rose at 4 m/s in the first millisecond and
//! moved at 450 m/s by step 4. Such particles are better left out before the run starts.

use std::collections::BinaryHeap;

use crate::boundary::akinci2012::lattice_volume;
use crate::kernel::Kernel;
use crate::profile::Profile;
use crate::world::World;
use crate::Real;

impl World {
    /// Which fluid particles to leave out so that none starts compressed by more than
    /// `tolerance` (a fraction: 0.01 = 1 %) beyond the density of a full lattice neighbourhood
    /// (1 under the cubic spline at h = 2d, 1.034 under Wendland C2). The most compressed
    /// particle is marked and its share taken off its neighbours' densities, and again, until none
    /// is above the limit. Sequential, ties broken by index, so the result does not depend on the
    /// number of threads. `true` = leave out. Particles already marked in `given` (fluid placed
    /// inside a rigid body) are out from the start.
    pub fn start_overlaps(&mut self, tolerance: Real, given: &[bool]) -> Vec<bool> {
        let h = self.settings.support_radius;
        crate::with_kernel!(self.settings.kernel, h, |k| {
            self.start_overlaps_with(k, tolerance, given)
        })
    }

    fn start_overlaps_with<K: Kernel>(
        &mut self,
        k: &K,
        tolerance: Real,
        given: &[bool],
    ) -> Vec<bool> {
        let n = self.particles.len();
        if n == 0 {
            return Vec::new();
        }
        self.search(&mut Profile::default());
        self.compute_density();
        let d = self.spacing();
        let limit = d * d * d / lattice_volume(k, d) * (1.0 + tolerance);
        let (p, per) = (&self.particles, &self.settings.periodic);
        let mut rho: Vec<Real> = (0..n).map(|i| p.density[i] / p.rest_density[i]).collect();
        let ff = &self.neighbors.fluid;
        let mut out = vec![false; n];
        for i in (0..n).filter(|&i| given.get(i).copied().unwrap_or(false)) {
            out[i] = true;
            for &j in ff.of(i) {
                let j = j as usize;
                rho[j] -= p.rest_volume[i] * k.value(per.delta(p.x[j], p.x[i]));
            }
        }
        // Always the most compressed next (a max-heap with lazy updates: an entry whose density
        // has changed since it was pushed is skipped). Taking them in their starting order instead
        // emptied holes: with two copies of a block, both twins of a pair could go, since a
        // particle read compressed from its doubled neighbours long after its twin had left.
        let key = |r: Real, i: usize| (r.to_bits(), std::cmp::Reverse(i));
        let mut heap: BinaryHeap<_> = (0..n)
            .filter(|&i| !out[i] && rho[i] > limit)
            .map(|i| key(rho[i], i))
            .collect();
        while let Some((bits, std::cmp::Reverse(i))) = heap.pop() {
            if out[i] || bits != rho[i].to_bits() {
                continue;
            }
            out[i] = true;
            for &j in ff.of(i) {
                let j = j as usize;
                if out[j] {
                    continue;
                }
                rho[j] -= p.rest_volume[i] * k.value(per.delta(p.x[j], p.x[i]));
                if rho[j] > limit {
                    heap.push(key(rho[j], j));
                }
            }
        }
        out
    }

    /// Remove the particles flagged in `out` (as `start_overlaps` returns them) before the first
    /// step; the others keep their order and their creation order.
    pub fn leave_out(&mut self, out: &[bool]) {
        let keep: Vec<bool> = out.iter().map(|&o| !o).collect();
        self.particles.retain(&keep);
        for s in self.pipeline.stages_mut() {
            s.retain(&keep, &self.particles);
        }
        self.neighbors = Default::default();
    }
}
