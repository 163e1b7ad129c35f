//! XSPH velocity smoothing (Monaghan 1989): v_i ← v_i + c Σ_j (m_j/ρ_j)(v_j − v_i) W_ij.
//! Non-physical; damps particle noise. `c` per material, typically 0.01–0.05.

use rayon::prelude::*;

use crate::kernel::Kernel;
use crate::neighbors::NeighborList;
use crate::parallel::CHUNK;
use crate::particles::Particles;
use crate::periodic::Periodic;
use crate::{Real, Vec3};

/// Smooth `p.v` in place with per-material coefficients `c`; `scratch` holds the new field.
pub fn apply<K: Kernel>(
    k: &K,
    c: &[Real],
    p: &mut Particles,
    ff: &NeighborList,
    per: &Periodic,
    scratch: &mut Vec<Vec3>,
) {
    if c.iter().all(|&c| c == 0.0) {
        return;
    }
    let (x, v, m, rho, mat) = (&p.x, &p.v, &p.mass, &p.density, &p.material);
    scratch.clear();
    scratch.par_extend((0..p.x.len()).into_par_iter().with_min_len(CHUNK).map(|i| {
        let ci = c[mat[i] as usize];
        if ci == 0.0 {
            return v[i];
        }
        let mut dv = Vec3::ZERO;
        for &j in ff.of(i) {
            let j = j as usize;
            dv += (v[j] - v[i]) * (m[j] / rho[j] * k.value(per.delta(x[i], x[j])));
        }
        v[i] + dv * ci
    }));
    std::mem::swap(&mut p.v, scratch);
}
