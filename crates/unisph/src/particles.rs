//! Struct-of-arrays storage of the dynamic particles of every phase.

use crate::neighbors::permute;
use crate::{Real, Vec3};

/// Dynamic particles: what every particle has, whatever its methods. Every field is one value per
/// particle, and `for_each_field!` lists them all, so that `permute`, `retain` and the memory
/// count cannot miss one. A method's own per-particle state lives in its stage.
#[derive(Default, Clone, Debug)]
pub struct Particles {
    /// Position x (m).
    pub x: Vec<Vec3>,
    /// Velocity v (m/s).
    pub v: Vec<Vec3>,
    /// Acceleration a (m/s²) accumulated during a step.
    pub a: Vec<Vec3>,
    /// Density ρ (kg/m³).
    pub density: Vec<Real>,
    /// Pressure p (Pa) that acted over the last step: what is exported and what the Python API
    /// returns. Under DFSPH it is the density solve's pressure plus the divergence solve's impulse
    /// over Δt (the two together give the step's pressure velocity change).
    pub pressure: Vec<Real>,
    /// Mass m (kg).
    pub mass: Vec<Real>,
    /// Rest density ρ₀ of the particle's material (kg/m³).
    pub rest_density: Vec<Real>,
    /// Rest volume V⁰ = m/ρ₀ (m³).
    pub rest_volume: Vec<Real>,
    /// Index into the world's materials.
    pub material: Vec<u16>,
    /// The particle's index at creation; stays with the particle through reorders.
    pub id: Vec<u32>,
}

macro_rules! for_each_field {
    ($self:ident, $f:ident, $($arg:expr),*) => {
        $f(&mut $self.x $(, $arg)*);
        $f(&mut $self.v $(, $arg)*);
        $f(&mut $self.a $(, $arg)*);
        $f(&mut $self.density $(, $arg)*);
        $f(&mut $self.pressure $(, $arg)*);
        $f(&mut $self.mass $(, $arg)*);
        $f(&mut $self.rest_density $(, $arg)*);
        $f(&mut $self.rest_volume $(, $arg)*);
        $f(&mut $self.material $(, $arg)*);
        $f(&mut $self.id $(, $arg)*);
    };
}

impl Particles {
    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Add a particle at rest state (density ρ₀, zero pressure).
    pub fn push(&mut self, x: Vec3, v: Vec3, mass: Real, rest_density: Real, material: u16) {
        self.id.push(self.x.len() as u32);
        self.x.push(x);
        self.v.push(v);
        self.a.push(Vec3::ZERO);
        self.density.push(rest_density);
        self.pressure.push(0.0);
        self.mass.push(mass);
        self.rest_density.push(rest_density);
        self.rest_volume.push(mass / rest_density);
        self.material.push(material);
    }

    /// Reorder every per-particle array by `perm` (`perm[new] = old`).
    pub fn permute(&mut self, perm: &[u32]) {
        for_each_field!(self, permute, perm);
    }

    /// Keep the particles with `keep[i]`, in their order; ids are renumbered 0..n in the order of
    /// the old ids, so creation order survives.
    pub fn retain(&mut self, keep: &[bool]) {
        assert_eq!(keep.len(), self.len(), "one flag per particle");
        let mut kept_ids: Vec<u32> = (0..self.len())
            .filter(|&i| keep[i])
            .map(|i| self.id[i])
            .collect();
        kept_ids.sort_unstable();
        let mut rank = vec![u32::MAX; self.len()];
        for (r, &id) in kept_ids.iter().enumerate() {
            rank[id as usize] = r as u32;
        }
        for_each_field!(self, retain_where, keep);
        for id in &mut self.id {
            *id = rank[*id as usize];
        }
    }

    /// Bytes held per particle by these arrays (the element sizes of every field).
    pub fn bytes_per_particle() -> usize {
        fn size<T>(_: &mut Vec<T>, total: &mut usize) {
            *total += std::mem::size_of::<T>();
        }
        let mut total = 0;
        let mut probe = Particles::default();
        for_each_field!(probe, size, &mut total);
        total
    }

    /// `order[id] = current index`, to present particles in creation order.
    pub fn index_of_id(&self) -> Vec<u32> {
        let mut inv = vec![0u32; self.len()];
        for (i, &id) in self.id.iter().enumerate() {
            inv[id as usize] = i as u32;
        }
        inv
    }
}

fn retain_where<T: Copy>(data: &mut Vec<T>, keep: &[bool]) {
    let mut flags = keep.iter();
    data.retain(|_| *flags.next().unwrap_or(&false));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retain_keeps_fields_together_and_creation_order() {
        let mut p = Particles::default();
        for i in 0..5 {
            p.push(
                Vec3::splat(i as Real),
                Vec3::ZERO,
                1.0 + i as Real,
                1000.0,
                i as u16,
            );
        }
        p.permute(&[4, 2, 0, 3, 1]);
        // Leave out the particles created second and fifth (ids 1 and 4).
        let keep: Vec<bool> = p.id.iter().map(|&id| id != 1 && id != 4).collect();
        p.retain(&keep);
        assert_eq!(p.len(), 3);
        assert_eq!(p.density.len(), 3);
        assert_eq!(p.pressure.len(), 3);
        for i in 0..3 {
            // Each kept particle keeps its own fields: created k-th at x = k, mass 1 + k.
            let k = p.x[i].x;
            assert_eq!(p.mass[i], 1.0 + k);
            assert_eq!(p.material[i] as Real, k);
        }
        // Old ids 0, 2, 3 become 0, 1, 2.
        let by_id: Vec<Real> = p.index_of_id().iter().map(|&i| p.x[i as usize].x).collect();
        assert_eq!(by_id, vec![0.0, 2.0, 3.0]);
    }

    #[test]
    fn permute_moves_every_field_together() {
        let mut p = Particles::default();
        for i in 0..5 {
            let f = i as Real;
            p.push(
                Vec3::splat(f),
                Vec3::splat(10.0 + f),
                1.0 + f,
                1000.0 + f,
                i as u16,
            );
            p.a[i] = Vec3::splat(20.0 + f);
            p.density[i] = 30.0 + f;
            p.pressure[i] = 40.0 + f;
        }
        p.permute(&[3, 0, 4, 1, 2]);
        for (new, old) in [3usize, 0, 4, 1, 2].into_iter().enumerate() {
            let f = old as Real;
            assert_eq!(p.x[new], Vec3::splat(f));
            assert_eq!(p.v[new], Vec3::splat(10.0 + f));
            assert_eq!(p.a[new], Vec3::splat(20.0 + f));
            assert_eq!(p.density[new], 30.0 + f);
            assert_eq!(p.pressure[new], 40.0 + f);
            assert_eq!(p.mass[new], 1.0 + f);
            assert_eq!(p.rest_density[new], 1000.0 + f);
            assert_eq!(p.rest_volume[new], (1.0 + f) / (1000.0 + f));
            assert_eq!(p.material[new], old as u16);
            assert_eq!(p.id[new], old as u32);
        }
        assert_eq!(p.index_of_id(), vec![1, 3, 4, 0, 2]);
    }

    #[test]
    fn the_memory_count_follows_the_fields() {
        // x, v, a (3 vectors), density, pressure, mass, rest density, rest volume (5 reals),
        // material (u16), id (u32).
        let expected = 3 * std::mem::size_of::<Vec3>() + 5 * std::mem::size_of::<Real>() + 2 + 4;
        assert_eq!(Particles::bytes_per_particle(), expected);
    }
}
