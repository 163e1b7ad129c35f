//! Gravity: the first force of every step, which sets the accelerations the other forces add to.

use rayon::prelude::*;

use crate::parallel::CHUNK;
use crate::particles::Particles;
use crate::stage::{Force, Stage, StageRun, StepContext};

/// a_i = g for every particle.
pub struct Gravity;

impl Stage for Gravity {
    fn name(&self) -> &'static str {
        "gravity"
    }
}

impl Force for Gravity {
    fn accelerate(&mut self, ctx: &StepContext, p: &mut Particles, _: &mut StageRun) {
        let g = ctx.gravity;
        p.a.par_iter_mut().with_min_len(CHUNK).for_each(|a| *a = g);
    }
}
