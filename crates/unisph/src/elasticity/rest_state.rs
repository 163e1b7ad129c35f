//! The rest state of the solid particles: rest positions, rest neighbours of the same body, rest
//! volumes and kernel-gradient corrections (METHODS.md §8.1, rest state 1–3), shared by every
//! method that deforms them (elasticity, and plasticity to come) and by the contact guard.
//!
//! Solid particles are ordinary dynamic particles (they take part in the pressure solve with
//! their material's rest density, which keeps their volume and resolves contact). Their rest state
//! is indexed by a solid index that never changes: particles are found again through their
//! creation id after every reorder (`locate`).
//!
//! Notation, per rest pair (s, j): X_sj = X_j − X_s, w_sj = V⁰_j ∇W(X_s − X_j), so that
//! ∇u_s = Σ_j (u_j − u_s) ⊗ L_s w_sj. With Q_s = ∂Ψ/∂F_s · (∂F_s/∂∇u) folded into one matrix per
//! particle, the force that is minus the gradient of the total strain energy is
//! f_s = V⁰_s Σ_j (Q_s + Q_j) w_sj for every model (derivation in `force`).

use rayon::prelude::*;

use super::algebra::{outer, regularised_inverse};
use crate::kernel::Kernel;
use crate::neighbors::{CellGrid, NeighborList};
use crate::parallel::CHUNK;
use crate::particles::Particles;
use crate::{Mat3, Mat3A, Quat, Real, SimError, Vec3, Vec3A};

/// One solid body to set up: the creation ids of its particles (all of one solid material)
/// and which of them are clamped in place.
#[derive(Clone, Debug, Default)]
pub struct ElasticBody {
    pub ids: Vec<u32>,
    pub fixed: Vec<bool>,
}

/// The solids of one material: a contiguous range of solid indices.
#[derive(Clone, Debug)]
pub struct Group {
    pub material: u16,
    /// The material's rest density ρ₀ (kg/m³).
    pub rest_density: Real,
    pub start: usize,
    pub end: usize,
}

impl Group {
    pub fn range(&self) -> std::ops::Range<usize> {
        self.start..self.end
    }
}

/// Rest state of every solid particle, in solid-index order (grouped by material, Z-ordered
/// within a group by rest position).
#[derive(Clone, Debug, Default)]
pub struct Solids {
    pub groups: Vec<Group>,
    /// Creation id of each solid's particle.
    pub id: Vec<u32>,
    pub body: Vec<u32>,
    pub fixed: Vec<bool>,
    pub mass: Vec<Real>,
    /// Rest position X (m).
    pub rest_x: Vec<Vec3>,
    /// Rest volume V⁰ = m / Σ_j m_j W(X_sj), self and same-body rest neighbours (m³).
    pub rest_volume: Vec<Real>,
    /// Kernel-gradient correction L (Bonet & Lok 1999), a regularised inverse.
    pub correction: Vec<Mat3>,
    /// B = (Σ_j X_sj ⊗ w_sj) Lᵀ: the identity where L is an exact inverse; the rest state's own
    /// deformation gradient where it is regularised, taken off so the rest state is unstrained.
    pub rest_gradient: Vec<Mat3>,
    /// Σ_j w_sj (1/m): the uncorrected gradient of 1, zero in the interior.
    pub gradient_sum: Vec<Vec3>,
    /// Rest neighbours (same body, within h at rest), as solid indices; fixed for the run.
    pub neighbors: NeighborList,
    /// w_sj = V⁰_j ∇W(X_s − X_j) per rest pair (1/m).
    pub pair_gradient: Vec<Vec3>,
    /// V⁰_j W(X_sj)/|X_sj|² per rest pair, the zero-energy-mode weight (1/m²).
    pub pair_weight: Vec<Real>,
    /// Solids whose correction was regularised (degenerate neighbourhoods: plates, edges).
    pub regularised: usize,
    /// The current particle index of each solid (`locate`).
    pub index: Vec<u32>,
}

impl Solids {
    /// The rest state as the last rebuild (`reshape`) left it, for checkpoints; which particle
    /// is which solid, and their groups, follow from the scene.
    pub fn state(
        &mut self,
        s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        let n = self.len();
        s.sized("solids/rest_x", &mut self.rest_x, n)?;
        s.sized("solids/rest_volume", &mut self.rest_volume, n)?;
        s.sized("solids/correction", &mut self.correction, n)?;
        s.sized("solids/rest_gradient", &mut self.rest_gradient, n)?;
        s.sized("solids/gradient_sum", &mut self.gradient_sum, n)?;
        s.value("solids/neighbors", &mut self.neighbors)?;
        let pairs = self.neighbors.indices.len();
        if self.neighbors.len() != n || self.neighbors.indices.iter().any(|&j| j as usize >= n) {
            return Err(crate::checkpoint::CheckpointError::Mismatch(
                "the solids' rest neighbours do not fit this world's solids".into(),
            ));
        }
        s.sized("solids/pair_gradient", &mut self.pair_gradient, pairs)?;
        s.sized("solids/pair_weight", &mut self.pair_weight, pairs)?;
        s.value("solids/regularised", &mut self.regularised)
    }

    pub fn len(&self) -> usize {
        self.id.len()
    }

    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    /// Set up the rest state of `bodies` from the particles' current positions, which become the
    /// rest positions. `solid[m]`: whether material m is a solid.
    pub fn new<K: Kernel>(
        k: &K,
        particles: &Particles,
        solid: &[bool],
        bodies: &[ElasticBody],
    ) -> Result<Self, SimError> {
        let inv = particles.index_of_id();
        // (material, body, id, fixed) per solid, checked.
        let mut members = Vec::new();
        let mut seen = vec![false; particles.len()];
        for (b, body) in bodies.iter().enumerate() {
            if body.fixed.len() != body.ids.len() {
                return Err(SimError::InvalidSetup(format!(
                    "elastic body {b}: {} fixed flags for {} particles",
                    body.fixed.len(),
                    body.ids.len()
                )));
            }
            for (&id, &fixed) in body.ids.iter().zip(&body.fixed) {
                let Some(&i) = inv.get(id as usize) else {
                    return Err(SimError::InvalidSetup(format!(
                        "elastic body {b}: no particle with id {id}"
                    )));
                };
                let i = i as usize;
                if std::mem::replace(&mut seen[i], true) {
                    return Err(SimError::InvalidSetup(format!(
                        "particle {id} belongs to two elastic bodies"
                    )));
                }
                let mat = particles.material[i];
                if !solid.get(mat as usize).copied().unwrap_or(false) {
                    return Err(SimError::InvalidSetup(format!(
                        "elastic body {b}: particle {id} is of material {mat}, which has no elasticity"
                    )));
                }
                members.push((mat, b as u32, id, fixed, i));
            }
        }
        if let Some(i) =
            (0..particles.len()).find(|&i| !seen[i] && solid[particles.material[i] as usize])
        {
            return Err(SimError::InvalidSetup(format!(
                "particle {} is of an elastic material but in no elastic body",
                particles.id[i]
            )));
        }
        // Group by material, Z-order within a group.
        members.sort_by_key(|m| m.0);
        let mut solids = Solids::default();
        let mut start = 0;
        while start < members.len() {
            let mat = members[start].0;
            let end = start + members[start..].iter().take_while(|m| m.0 == mat).count();
            let group: Vec<_> = members[start..end].to_vec();
            let pos: Vec<Vec3> = group.iter().map(|m| particles.x[m.4]).collect();
            for &o in &crate::neighbors::z_order(&pos, k.support()) {
                let (_, body, id, fixed, i) = group[o as usize];
                solids.id.push(id);
                solids.body.push(body);
                solids.fixed.push(fixed);
                solids.mass.push(particles.mass[i]);
                solids.rest_x.push(particles.x[i]);
            }
            solids.groups.push(Group {
                material: mat,
                rest_density: particles.rest_density[group[0].4],
                start,
                end,
            });
            start = end;
        }
        solids.rest_state(k);
        Ok(solids)
    }

    /// Rest neighbours, rest volumes, corrections and per-pair weights (METHODS.md §8.1, rest
    /// state 1–3).
    fn rest_state<K: Kernel>(&mut self, k: &K) {
        let n = self.len();
        let x0 = &self.rest_x;
        let grid = CellGrid::build(x0, k.support());
        let all = grid.neighbors(x0, k.support(), true);
        let mut nb = NeighborList::default();
        nb.offsets.push(0);
        for s in 0..n {
            let mut row: Vec<u32> = all
                .of(s)
                .iter()
                .copied()
                .filter(|&j| self.body[j as usize] == self.body[s])
                .collect();
            row.sort_unstable();
            nb.indices.extend_from_slice(&row);
            nb.offsets.push(nb.indices.len() as u32);
        }
        let (mass, body_nb) = (&self.mass, &nb);
        self.rest_volume = (0..n)
            .into_par_iter()
            .with_min_len(CHUNK)
            .map(|s| {
                let sum: Real = body_nb
                    .of(s)
                    .iter()
                    .map(|&j| mass[j as usize] * k.value(x0[s] - x0[j as usize]))
                    .sum();
                mass[s] / (mass[s] * k.w_zero() + sum)
            })
            .collect();
        let vol = &self.rest_volume;
        let pairs: Vec<(Vec3, Real)> = (0..n)
            .into_par_iter()
            .with_min_len(CHUNK)
            .flat_map_iter(|s| {
                body_nb.of(s).iter().map(move |&j| {
                    let j = j as usize;
                    let xsj = x0[j] - x0[s];
                    let r2 = xsj.length_squared();
                    (
                        k.grad(x0[s] - x0[j]) * vol[j],
                        vol[j] * k.value(xsj) / r2.max(1e-30),
                    )
                })
            })
            .collect();
        self.pair_gradient = pairs.iter().map(|p| p.0).collect();
        self.pair_weight = pairs.iter().map(|p| p.1).collect();
        let w = &self.pair_gradient;
        let rest: Vec<(Mat3, Mat3, Vec3, bool)> = (0..n)
            .into_par_iter()
            .with_min_len(CHUNK)
            .map(|s| {
                let range = body_nb.offsets[s] as usize..body_nb.offsets[s + 1] as usize;
                // M = Σ_j X_sj ⊗ w_sj is symmetric: w_sj is parallel to X_sj.
                let mut m = Mat3::ZERO;
                let mut sum = Vec3::ZERO;
                for (&j, &wsj) in body_nb.indices[range.clone()].iter().zip(&w[range]) {
                    m += outer(x0[j as usize] - x0[s], wsj);
                    sum += wsj;
                }
                let (l, clamped) = regularised_inverse(&m);
                (l, m * l.transpose(), sum, clamped)
            })
            .collect();
        self.correction = rest.iter().map(|r| r.0).collect();
        self.rest_gradient = rest.iter().map(|r| r.1).collect();
        self.gradient_sum = rest.iter().map(|r| r.2).collect();
        self.regularised = rest.iter().filter(|r| r.3).count();
        self.neighbors = nb;
    }

    /// Make `rest_x` (a position per solid) the rest positions of the solids of `bodies`, and
    /// rebuild the rest state (neighbours, volumes, corrections) from them. The other bodies'
    /// rest state comes out as it was: it is a function of their rest positions alone.
    pub fn reshape<K: Kernel>(&mut self, k: &K, bodies: &[u32], rest_x: &[Vec3]) {
        for ((x0, &x), b) in self.rest_x.iter_mut().zip(rest_x).zip(&self.body) {
            if bodies.contains(b) {
                *x0 = x;
            }
        }
        self.rest_state(k);
    }

    /// Find the solids' particles for this step (after any reorder): `index[s]` is solid s's
    /// particle.
    pub fn locate(&mut self, p: &Particles) {
        if self.is_empty() {
            return;
        }
        let inv = p.index_of_id();
        self.index.clear();
        self.index
            .extend(self.id.iter().map(|&id| inv[id as usize]));
    }

    /// Zero the velocities of the fixed solids (the particles are where `locate` found them).
    pub(crate) fn hold_fixed(&self, p: &mut Particles) {
        for (s, &i) in self.index.iter().enumerate() {
            if self.fixed[s] {
                p.v[i as usize] = Vec3::ZERO;
            }
        }
    }

    /// Bytes of the rest state, per solid and per rest pair.
    pub fn bytes(&self) -> usize {
        let (v, m, r) = (
            std::mem::size_of::<Vec3>(),
            std::mem::size_of::<Mat3>(),
            std::mem::size_of::<Real>(),
        );
        // id, body, fixed, mass, rest volume, X, L, B, Σ w, index
        let per_solid = 4 + 4 + 1 + 2 * r + v + 2 * m + v + 4;
        self.len() * per_solid + self.neighbors.indices.len() * (4 + v + r)
    }

    /// Range of solid `s`'s rest pairs.
    #[inline(always)]
    pub(crate) fn pairs(&self, s: usize) -> std::ops::Range<usize> {
        self.neighbors.offsets[s] as usize..self.neighbors.offsets[s + 1] as usize
    }

    /// F̂_s = (Σ_j (x_j − x_s) ⊗ w_sj) Lᵀ: the corrected deformation gradient, rotation included.
    #[inline(always)]
    pub(crate) fn full_gradient(&self, x: &[Vec3], s: usize) -> Mat3 {
        let xs = Vec3A::from(x[s]);
        let (mut d0, mut d1, mut d2) = (Vec3A::ZERO, Vec3A::ZERO, Vec3A::ZERO);
        let range = self.pairs(s);
        for (&j, &w) in self.neighbors.indices[range.clone()]
            .iter()
            .zip(&self.pair_gradient[range])
        {
            let dx = Vec3A::from(x[j as usize]) - xs;
            d0 += dx * w.x;
            d1 += dx * w.y;
            d2 += dx * w.z;
        }
        Mat3::from(Mat3A::from_cols(d0, d1, d2)) * self.correction[s].transpose()
    }

    /// The deformation gradient F̂_s + R_s (I − B_s) that maps solid `s`'s rest pairs onto its
    /// current ones (`x` in solid order; `rotation` its last extracted rotation R): F̂_s where
    /// the correction is exact, and never strained at rest or under rotation where it is
    /// regularised.
    pub fn deformation_gradient(&self, x: &[Vec3], s: usize, rotation: Quat) -> Mat3 {
        let r = Mat3::from_quat(rotation);
        self.full_gradient(x, s) + r * (Mat3::IDENTITY - self.rest_gradient[s])
    }

    /// Elastic forces f_s = V⁰_s Σ_j (Q_s + Q_j) w_sj of the solids `range`, from `q`.
    ///
    /// With the energy Σ_s V⁰_s Ψ(F_s) and F_s linear in the positions through
    /// Σ_j x_j ⊗ (C_s w_sj), minus its gradient with respect to x_k is
    /// V⁰_k Σ_j (Q_k + Q_j) w_kj with Q = (∂Ψ/∂F) C (rest neighbourhoods symmetric, w_jk =
    /// −(V⁰_k/V⁰_j) w_kj). Momentum is conserved exactly.
    pub(crate) fn force(&self, q: &[Mat3A], range: std::ops::Range<usize>, out: &mut [Vec3]) {
        let off = range.start;
        out[range.clone()]
            .par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(k, f)| {
                let s = off + k;
                let mut g = Vec3::ZERO;
                let pr = self.pairs(s);
                for (&j, &w) in self.neighbors.indices[pr.clone()]
                    .iter()
                    .zip(&self.pair_gradient[pr])
                {
                    g += Vec3::from((q[s] + q[j as usize]) * Vec3A::from(w));
                }
                *f = g * self.rest_volume[s];
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::elasticity::algebra::{symmetric_eigen, CORRECTION_CONDITION};

    /// Solids of one body on an nx × ny × nz lattice of spacing d, h = 2d.
    fn lattice(n: [usize; 3]) -> Solids {
        use crate::kernel::CubicSpline;
        let d = 0.1;
        let mut p = Particles::default();
        for i in 0..n[0] {
            for j in 0..n[1] {
                for k in 0..n[2] {
                    let x = Vec3::new(i as Real, j as Real, k as Real) * d;
                    p.push(x, Vec3::ZERO, 1.0, 1000.0, 0);
                }
            }
        }
        let body = ElasticBody {
            ids: (0..p.len() as u32).collect(),
            fixed: vec![false; p.len()],
        };
        Solids::new(&CubicSpline::new(2.0 * d), &p, &[true], &[body]).expect("valid")
    }

    #[test]
    fn lattice_blocks_need_no_regularisation_and_plates_do() {
        let block = lattice([6, 5, 4]);
        // Smallest eigenvalue ratio of L⁻¹ over the block: corners are the worst.
        let worst = block
            .correction
            .iter()
            .map(|l| {
                let (vals, _) = symmetric_eigen(&l.inverse());
                vals.min_element() / vals.max_element()
            })
            .fold(Real::INFINITY, Real::min);
        println!("smallest eigenvalue ratio in a lattice block: {worst:.3}");
        assert_eq!(block.regularised, 0);
        assert!(worst > 2.0 * CORRECTION_CONDITION, "{worst}");
        // A plate one particle thick has no gradient across it: every correction is regularised,
        // and the rest state is still unstrained (B L-consistent: F = I at rest).
        let plate = lattice([5, 5, 1]);
        assert_eq!(plate.regularised, plate.len());
        for s in 0..plate.len() {
            let f = plate.deformation_gradient(&plate.rest_x, s, Quat::IDENTITY);
            assert!(f.abs_diff_eq(Mat3::IDENTITY, 1e-5), "{f:?}");
        }
    }
}
