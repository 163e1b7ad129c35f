//! XSPH velocity smoothing (Monaghan 1989): v_i ← v_i + c Σ_j (m_j/ρ_j)(v_j − v_i) W_ij.
//! Non-physical; damps particle noise. `c` per material (`xsph` in a material), typically
//! 0.01–0.05. A filter after the pressure solve, just before the positions move.

use rayon::prelude::*;

use crate::kernel::Kernel;
use crate::parallel::CHUNK;
use crate::particles::Particles;
use crate::stage::{Filter, Stage, StageRun, StepContext};
use crate::{Real, Vec3};

/// The filter of the materials with an XSPH coefficient.
#[derive(Default)]
pub struct Xsph {
    /// c per material.
    pub coefficients: Vec<Real>,
    /// The new field while it is computed.
    scratch: Vec<Vec3>,
}

impl Xsph {
    pub fn new(coefficients: Vec<Real>) -> Self {
        Self {
            coefficients,
            scratch: Vec::new(),
        }
    }
}

impl Stage for Xsph {
    fn name(&self) -> &'static str {
        "XSPH"
    }

    fn estimated_bytes(&self, p: &Particles, _: &crate::stage::Sizes) -> usize {
        p.len() * std::mem::size_of::<Vec3>()
    }
}

impl Filter for Xsph {
    fn filter(&mut self, ctx: &StepContext, p: &mut Particles, run: &mut StageRun) {
        let (c, scratch) = (&self.coefficients, &mut self.scratch);
        run.profile.time("integrate", || {
            crate::with_kernel!(ctx.kernel, ctx.support, |k| apply(k, c, ctx, p, scratch))
        });
    }
}

/// Smooth `p.v` in place with per-material coefficients `c`; `scratch` holds the new field.
fn apply<K: Kernel>(
    k: &K,
    c: &[Real],
    ctx: &StepContext,
    p: &mut Particles,
    scratch: &mut Vec<Vec3>,
) {
    if c.iter().all(|&c| c == 0.0) {
        return;
    }
    let (ff, per) = (ctx.neighbors, ctx.periodic);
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
