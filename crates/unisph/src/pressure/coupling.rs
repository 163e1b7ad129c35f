//! Phases that take part in the pressure iteration with rows of their own.
//!
//! The fluid rows of the constant-density solve are the dynamic particles (`system.rs`). A phase
//! that must be pushed back by the fluid and push it in the same iteration (walls that carry a
//! pressure of their own; rigid bodies, Gissler et al. 2019) adds rows through
//! [`PressureCoupling`]: it builds them once per step from the fluid–boundary pairs, sets their
//! source and diagonal when a solve begins, writes its unknowns into the boundary samples that
//! carry them (the fluid feels them through G, `system.rs`), updates them after every fluid
//! Jacobi sweep from the fluid's pressure accelerations and reports its own error, and may
//! receive the forces the fluid exerts on its samples when the solve ends. The solve converges
//! when the fluid and every coupled phase are within tolerance.
//!
//! A phase whose samples move (rigid bodies) also answers each iterate: after the fluid's G q
//! and before its sweep, [`PressureCoupling::respond`] turns the fluid's unknowns into the motion
//! of its samples (`BoundaryPressure::v`), which the fluid rows then see in their residual:
//! the bodies' velocities are unknowns of the same iteration (Gissler et al. 2019). When the
//! step's velocities are final, [`PressureCoupling::advance`] moves what the phase owns.

use crate::boundary::BoundarySet;
use crate::neighbors::NeighborList;
use crate::particles::Particles;
use crate::periodic::Periodic;
use crate::pressure::jacobi::JacobiSettings;
use crate::pressure::system::BoundaryPressure;
use crate::stage::{Stage, StageRun, StepContext};
use crate::{Real, Vec3, Vec3A};

/// The coupled phases of a world.
pub type Couplings = Vec<Box<dyn PressureCoupling>>;

/// What a coupled phase reads when it builds its rows for a step.
pub struct CouplingBuild<'a> {
    pub ctx: &'a StepContext<'a>,
    pub particles: &'a Particles,
    /// w'(r)/r per fluid–boundary pair, aligned with `ctx.boundary_neighbors`.
    pub pair_dw: &'a [Real],
}

/// The fluid side of an iteration: the positions the pair terms were evaluated at, and a velocity
/// field (the predicted velocities when a solve begins, the pressure accelerations G q after a
/// sweep).
pub struct FluidView<'a> {
    pub x: &'a [Vec3A],
    pub v: FluidVelocity<'a>,
    pub periodic: &'a Periodic,
}

/// The velocity field of a [`FluidView`]: the particles' own, or the solver's G q.
#[derive(Clone, Copy)]
pub enum FluidVelocity<'a> {
    Particles(&'a [Vec3]),
    Solver(&'a [Vec3A]),
}

/// What a coupled phase reads when the step ends.
#[derive(Clone, Copy, Debug)]
pub struct Advance {
    pub dt: Real,
    pub gravity: Vec3,
    pub kernel: crate::kernel::KernelKind,
    pub support: Real,
}

/// Which solve a phase is asked to take part in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Solve {
    /// The constant-density solve on the predicted velocities.
    Density,
    /// DFSPH's divergence-free solve on the current velocities.
    Divergence,
}

/// A phase with rows of its own in the pressure iteration.
pub trait PressureCoupling: Stage {
    /// This step's rows, after the fluid rows are built.
    fn build(&mut self, b: &CouplingBuild);

    /// Add to `diagonal` (one entry per fluid row, zero on entry) what this phase's response
    /// adds to the fluid rows' relaxed-Jacobi diagonal. A phase whose samples move with the
    /// fluid's unknowns couples every fluid row next to one body: the rows all push it at once,
    /// so a Jacobi step that counts only its own row overshoots that body's motion. Called after
    /// `build`; phases whose samples do not move add nothing.
    fn fluid_diagonal(&self, _b: &CouplingBuild, _diagonal: &mut [Real]) {}

    /// Start solve `solve` of a step of `dt` (0 in the divergence solve, which runs before Δt is
    /// chosen): its rows' sources from `fluid.v`, their unknowns from `warm` × the last solution
    /// (q = p Δt²), written into `samples.q` per boundary sample. A phase whose samples move
    /// writes their velocities into `samples.v` (m/s) and sets `samples.moving`: the fluid's
    /// source sees them. Whether it has rows in this solve.
    fn begin(
        &mut self,
        solve: Solve,
        fluid: &FluidView,
        dt: Real,
        warm: Real,
        samples: &mut BoundaryPressure,
    ) -> bool;

    /// After the fluid's G q of an iterate (in `fluid.v`), before the fluid sweep: a phase whose
    /// samples move sets their displacement under this iterate (the fluid's unknowns `q` and its
    /// own) into `samples.v`, in the units of G q.
    fn respond(&mut self, _fluid: &FluidView, _q: &[Real], _samples: &mut BoundaryPressure) {}

    /// After a fluid sweep, with the fluid's G q in `fluid.v`: the residual and relaxed update of
    /// its rows into their next unknowns; returns its error in the units of `js.tolerance`
    /// (the solve converges when every error is within it).
    fn update(&mut self, fluid: &FluidView, js: &JacobiSettings) -> Real;

    /// Take the updated unknowns for the next sweep (write them into `samples.q`).
    fn accept(&mut self, samples: &mut BoundaryPressure);

    /// The solve ended, after `iterations` sweeps: keep the solution for the next warm start and
    /// clear what it wrote into `samples`.
    fn end(&mut self, dt: Real, iterations: u32, samples: &mut BoundaryPressure);

    /// After the pressure solve and the filters, before positions move: act on the fluid's
    /// velocities and positions directly (the rigid bodies put back the particles that crossed
    /// their sample layer).
    fn guard(&mut self, _ctx: &StepContext, _p: &mut Particles, _run: &mut StageRun) {}

    /// Whether it wants the forces the fluid exerts on the boundary samples (a moving body).
    fn takes_forces(&self) -> bool {
        false
    }

    /// The force on each boundary sample from the fluid's pressure over the solve (N).
    fn receive(&mut self, _forces: &[Vec3], _boundary_neighbors: &NeighborList) {}

    /// The step's velocities are final and the particles have moved by `dt`: move what the
    /// phase owns, its boundary samples included, and report its part of the step.
    fn advance(&mut self, _step: &Advance, _boundary: &mut BoundarySet, _run: &mut StageRun) {}

    /// Its rows as a linear block of the pressure system, if they are one: constraints whose
    /// forces are the transpose of their gradients, so that the whole system stays symmetric in
    /// the volume-weighted inner product (`krylov.rs`). A phase without (rigid bodies, whose
    /// contacts and friction are not linear) makes the solve fall back to Jacobi.
    fn linear_rows(&mut self) -> Option<&mut dyn LinearRows> {
        None
    }
}

/// A coupled phase's rows as the Krylov solver sees them, between `begin` and `end`.
pub trait LinearRows {
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Their unknowns: the warm start after `begin`.
    fn unknown(&self) -> &[Real];
    /// Take the solution (read by `end` and the reactions).
    fn set_unknown(&mut self, q: &[Real]);
    /// s_r, as `begin` set it.
    fn source(&self) -> &[Real];
    /// 1/|L_rr|, 0 for a row out of the solve.
    fn inv_diag(&self) -> &[Real];
    /// The rest volume of each row's sample: its weight in the inner product.
    fn weight(&self) -> &[Real];
    /// Write unknowns `q` (one per row) into the samples they act through.
    fn scatter(&self, q: &[Real], sample_q: &mut [Real]);
    /// D_r(fluid.v) per row: the rate of change of each row's ρ̃ under the fluid velocities.
    fn apply(&self, fluid: &FluidView, out: &mut [Real]);
}
