//! Rigid bodies inside the pressure solve: Gissler et al. 2019, "Interlinked SPH pressure solvers
//! for strong fluid-rigid coupling" (METHODS.md §11).
//!
//! A body is a mass, an inertia tensor about its centre of mass (both from its solid volume, not
//! from its samples), a pose (centre and unit quaternion) and a velocity, and one layer of
//! surface samples with Akinci volumes counted over its own samples (`boundary::akinci2012`),
//! scaled so that the layer reads like a lattice wall ([`layer_correction`]). The samples are
//! moving boundary samples of the world: the fluid sees them as walls that move.
//!
//! The bodies are the second phase coupled into the pressure iteration (`pressure::coupling`).
//! Their velocities are unknowns of the same iteration as the fluid's pressures:
//! - each iterate of the fluid's unknowns pushes every sample next to fluid (the transpose of the
//!   fluid's pressure force on it); the impulses sum to a linear and an angular velocity change
//!   of each body (Newton–Euler), and the fluid's next residual sees the samples moving with them;
//! - bodies in contact with each other or with walls carry one more unknown per contact sample,
//!   the pressure of Gissler's rigid–rigid density constraint on ρ̃_r = 1 + Σ_k V_k W_rk over the
//!   samples k of other bodies and of the walls (at most its value where surfaces touch, see
//!   `contact.rs`, where the PR asks ρ̃_r ≤ 1); its impulses are the transpose of the
//!   constraint's gradient, so contact and fluid push conserve momentum and cannot pump energy.
//!   Each contact row is relaxed by ω/n_c (n_c the body's contact samples: they all move the same
//!   body) and clamped at zero;
//! - both solves of DFSPH take part (the divergence solve on the current velocities, the density
//!   solve on the velocities predicted with gravity), and IISPH's; the solve converges when the
//!   fluid and the contacts are within tolerance (contacts: mean compression ≤ 0.1 %).
//!
//! After the density solve, Coulomb friction acts at each contact sample from its normal impulse,
//! capped so that it cannot reverse the sliding in one step; then the bodies move (semi-implicit
//! Euler, the orientation by the quaternion rate ½ ω q, normalised). Before positions move, fluid
//! particles that crossed a body's sample layer are put back in front of it
//! (`PressureCoupling::guard`).
//!
//! Two defects of SPlisHSPlasH's PR #285 are avoided (METHODS.md §11): the friction cap's lever
//! arm is x_r − c, not x_r; and the fluid's own pressure acceleration is not counted again in the
//! boundary term of its source (the body's velocity is an unknown instead).
//!
//! What is left out: the viscous drag of the fluid on a body (the viscosity methods see the moving
//! samples' velocities, as walls, but their reaction is not given to the body); under WCSPH the
//! coupling is explicit (the bodies take the pressure force of the step, then their contacts are
//! solved alone).

mod contact;

use rayon::prelude::*;

use crate::boundary::BoundarySet;
use crate::kernel::Kernel;
use crate::kernel::KernelKind;
use crate::pressure::coupling::{Advance, CouplingBuild, FluidView, PressureCoupling, Solve};
use crate::pressure::jacobi::JacobiSettings;
use crate::pressure::system::BoundaryPressure;
use crate::report::{CountSpec, ErrorKind, ReportSpec, SolveReport};
use crate::stage::{Stage, StageRun};
use crate::timestep::Limit;
use crate::{Mat3, Quat, Real, Vec3};

pub use contact::Contacts;

/// The contact solve's report: iterations (shared with the fluid's density solve), error.
pub const RIGID_REPORT: ReportSpec = ReportSpec {
    key: "rigid",
    label: "rigid contact solve",
    short: "rigid",
    error: ErrorKind::Compression,
};

/// Samples of rigid bodies in contact with another body or a wall.
pub const RIGID_CONTACTS: CountSpec = CountSpec {
    key: "rigid_contacts",
    label: "rigid contacts",
    noun: "body samples touching another body or a wall",
};

/// Fluid particles found inside a body and put back out (`PressureCoupling::guard`).
pub const RIGID_PUT_BACK: CountSpec = CountSpec {
    key: "rigid_put_back",
    label: "rigid penetration guard",
    noun: "fluid particles put back out of bodies",
};

/// How far behind the face of its nearest sample (in spacings) a fluid particle counts as inside
/// the body. Under pressure a particle sits in the gap between four samples of a face, at the
/// face's level (0.01 d behind it where a box of density 10000 pressed water against the floor);
/// one that has crossed the layer is further in.
const INSIDE_DEPTH: Real = 0.25;

/// Largest mean compression of the contact rows after the density solve (METHODS.md §11: η_R,
/// SPlisHSPlasH PR #285's `maxDensityDeviation`).
pub const CONTACT_TOLERANCE: Real = 1e-3;
/// Relaxation of a contact row before the division by the body's contact samples.
const CONTACT_OMEGA: Real = 0.5;
/// Most contact iterations when the bodies are solved alone (under WCSPH).
const ALONE_MAX_ITERATIONS: u32 = 100;

/// A rigid body as a scene describes it, in world coordinates at the start.
#[derive(Clone, Debug)]
pub struct RigidBody {
    /// A name for messages ("objects[3]").
    pub name: String,
    /// Surface samples (m), one layer at spacing ≈ d, and their outward unit normals.
    pub samples: Vec<Vec3>,
    pub normals: Vec<Vec3>,
    /// Mass (kg), centre of mass (m) and inertia tensor about it (kg m², world axes at the
    /// start), from the solid volume.
    pub mass: Real,
    pub center: Vec3,
    pub inertia: Mat3,
    /// Orientation at the start, from the body's own frame (the CSV and Python report it).
    pub orientation: Quat,
    /// Initial velocity of the centre (m/s) and angular velocity (rad/s).
    pub velocity: Vec3,
    pub angular_velocity: Vec3,
    /// Coulomb friction coefficient against other bodies and walls (dimensionless).
    pub friction: Real,
    /// Moved by its velocity only: pushes, is not pushed (a scripted paddle, a moving lid).
    pub kinematic: bool,
}

/// The state of one body.
#[derive(Clone, Debug)]
pub struct Body {
    pub name: String,
    pub mass: Real,
    /// Inertia about the centre of mass in the body's own frame.
    pub inertia: Mat3,
    inv_inertia: Mat3,
    /// Centre of mass (m), orientation, velocity (m/s), angular velocity (rad/s, world frame).
    pub position: Vec3,
    pub orientation: Quat,
    pub velocity: Vec3,
    pub angular_velocity: Vec3,
    pub friction: Real,
    pub kinematic: bool,
    /// Its samples, as a range of the bodies' sample arrays.
    pub samples: std::ops::Range<usize>,
}

impl Body {
    fn inv_mass(&self) -> Real {
        if self.kinematic {
            0.0
        } else {
            1.0 / self.mass
        }
    }

    /// World inverse inertia R I⁻¹ Rᵀ (zero for a kinematic body).
    fn inv_inertia_world(&self) -> Mat3 {
        if self.kinematic {
            return Mat3::ZERO;
        }
        let r = Mat3::from_quat(self.orientation);
        r * self.inv_inertia * r.transpose()
    }

    /// World inertia R I Rᵀ.
    pub fn inertia_world(&self) -> Mat3 {
        let r = Mat3::from_quat(self.orientation);
        r * self.inertia * r.transpose()
    }

    /// Kinetic energy ½ M v² + ½ ωᵀ I ω (J).
    pub fn kinetic_energy(&self) -> Real {
        0.5 * self.mass * self.velocity.length_squared()
            + 0.5
                * self
                    .angular_velocity
                    .dot(self.inertia_world() * self.angular_velocity)
    }
}

/// The factor on Akinci's volumes 1/Σ_k W_bk that makes one layer of samples at spacing `d` read,
/// from a particle a spacing away, what the lattice of a wall that continues the fluid reads
/// (`boundary::akinci2012::lattice_volume`): Σ_b V_b W over a plane of Akinci samples is 0.214 at
/// d under the cubic spline at h = 2d, over the lattice's layers 0.150, so the factor is 0.70.
/// Without it the fluid rested about a quarter spacing further from a body than from a wall: a
/// sunken sphere of radius 4d raised a pool by 1.20× its volume, and floating boxes rode
/// 0.15–0.35 d high.
pub fn layer_correction<K: Kernel>(k: &K, d: Real) -> Real {
    let reach = (k.support() / d).ceil() as i32 + 1;
    let at = |i: i32, l: i32, j: i32| k.value(Vec3::new(i as Real, l as Real, j as Real) * d);
    let (mut own, mut plane, mut lattice) = (0.0, 0.0, 0.0);
    for i in -reach..=reach {
        for j in -reach..=reach {
            own += at(i, 0, j);
            plane += at(i, 1, j);
            for l in 1..=reach {
                lattice += at(i, l, j);
            }
        }
    }
    let lattice = lattice * crate::boundary::akinci2012::lattice_volume(k, d);
    lattice / (plane / own)
}

/// Per-body quantities of a step.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Motion {
    inv_mass: Real,
    inv_inertia: Mat3,
    /// Velocities the solve starts from (with gravity in the density solve).
    v: Vec3,
    w: Vec3,
    /// Linear and angular displacement under the current iterate (units of the fluid's G q).
    du: Vec3,
    dw: Vec3,
}

/// Every rigid body of a world: the coupled phase.
#[derive(Clone, Default)]
pub struct RigidBodies {
    pub bodies: Vec<Body>,
    /// Per sample (all bodies, in body order): body, offset from the centre in the body frame,
    /// outward normal in the body frame, Akinci volume.
    body_of: Vec<u32>,
    local: Vec<Vec3>,
    local_normal: Vec<Vec3>,
    volume: Vec<Real>,
    /// Index of the first sample in the world's boundary set.
    first: usize,
    /// This step: lever arm x_r − c (world), sample position.
    lever: Vec<Vec3>,
    x: Vec<Vec3>,
    /// Fluid neighbours of each sample (CSR) and V_f V_r w'(r)/r per entry.
    fluid_offsets: Vec<u32>,
    fluid: Vec<u32>,
    fluid_grad: Vec<Real>,
    motion: Vec<Motion>,
    contacts: Contacts,
    /// Which solve is running, and its Δt.
    solve: Option<Solve>,
    dt: Real,
    /// Whether a solve moved the bodies this step (else `advance` integrates them alone).
    solved: bool,
    /// The density solve's report of this step.
    report: Option<SolveReport>,
    /// Gravity (m/s²), from the step.
    gravity: Vec3,
    /// The last density solve's Δt (s), for the divergence solve's tolerance.
    last_dt: Real,
    /// Coupled explicitly (WCSPH): the fluid's pressure force per sample of the step (N).
    explicit: bool,
    fluid_force: Vec<Vec3>,
}

impl RigidBodies {
    /// The bodies `bodies`, sampled at spacing ≈ `d`; their samples' volumes are Akinci's from
    /// their own samples under `k`, scaled by [`layer_correction`].
    pub fn new<K: Kernel>(k: &K, d: Real, bodies: Vec<RigidBody>) -> Self {
        let mut out = Self::default();
        let correction = layer_correction(k, d);
        for b in bodies {
            let start = out.local.len();
            let grid = crate::neighbors::CellGrid::build(&b.samples, k.support());
            let nbrs = grid.neighbors(&b.samples, k.support(), true);
            let turn = b.orientation.normalize();
            let back = turn.inverse();
            for (s, (&x, &n)) in b.samples.iter().zip(&b.normals).enumerate() {
                let sum: Real = k.w_zero()
                    + nbrs
                        .of(s)
                        .iter()
                        .map(|&j| k.value(x - b.samples[j as usize]))
                        .sum::<Real>();
                out.volume.push(correction / sum);
                out.local.push(back * (x - b.center));
                out.local_normal.push(back * n);
                out.body_of.push(out.bodies.len() as u32);
            }
            // The inertia in the body's frame: Rᵀ I R.
            let r = Mat3::from_quat(turn);
            let inertia = r.transpose() * b.inertia * r;
            let inv_inertia = if b.kinematic {
                Mat3::ZERO
            } else {
                inertia.inverse()
            };
            out.bodies.push(Body {
                name: b.name,
                mass: b.mass,
                inertia,
                inv_inertia,
                position: b.center,
                orientation: turn,
                velocity: b.velocity,
                angular_velocity: b.angular_velocity,
                friction: b.friction,
                kinematic: b.kinematic,
                samples: start..out.local.len(),
            });
        }
        out
    }

    /// The samples' world positions and volumes, to append to the boundary set.
    pub fn sample_positions(&self) -> Vec<Vec3> {
        (0..self.local.len()).map(|s| self.position_of(s)).collect()
    }

    pub fn sample_volumes(&self) -> &[Real] {
        &self.volume
    }

    /// Couple explicitly: take the fluid's pressure forces (an explicit pressure solver).
    pub fn set_explicit(&mut self, explicit: bool) {
        self.explicit = explicit;
    }

    /// Where the samples start in the boundary set.
    pub fn set_first(&mut self, first: usize) {
        self.first = first;
    }

    pub fn first_sample(&self) -> usize {
        self.first
    }

    /// Outward unit normal of each sample, in the world frame now.
    pub fn sample_normals(&self) -> Vec<Vec3> {
        (0..self.local.len())
            .map(|s| self.bodies[self.body_of[s] as usize].orientation * self.local_normal[s])
            .collect()
    }

    /// Body of each sample.
    pub fn sample_bodies(&self) -> &[u32] {
        &self.body_of
    }

    pub fn sample_count(&self) -> usize {
        self.local.len()
    }

    fn position_of(&self, s: usize) -> Vec3 {
        let b = &self.bodies[self.body_of[s] as usize];
        b.position + b.orientation * self.local[s]
    }

    fn velocity_of(&self, s: usize) -> Vec3 {
        let b = &self.bodies[self.body_of[s] as usize];
        b.velocity + b.angular_velocity.cross(b.orientation * self.local[s])
    }

    /// Put every sample where its body is, with its velocity.
    pub fn place_samples(&self, boundary: &mut BoundarySet) {
        for s in 0..self.local.len() {
            boundary.set_moving(self.first + s, self.position_of(s), self.velocity_of(s));
        }
    }

    /// Script kinematic body `index`: its velocity (m/s) and angular velocity (rad/s) from now
    /// on. A dynamic body's velocity comes from the solve and is refused, as is an index past the
    /// last body.
    pub fn set_kinematic_velocity(
        &mut self,
        index: usize,
        velocity: Vec3,
        angular_velocity: Vec3,
    ) -> Result<(), String> {
        let n = self.bodies.len();
        let Some(b) = self.bodies.get_mut(index) else {
            return Err(format!(
                "body {index} does not exist (there are {n} bodies)"
            ));
        };
        if !b.kinematic {
            return Err(format!(
                "body {index} ({}) is dynamic: its velocity comes from the solve; give it \"kinematic\": true to script it",
                b.name
            ));
        }
        if !(velocity.is_finite() && angular_velocity.is_finite()) {
            return Err(format!("body {index}: velocities must be finite"));
        }
        b.velocity = velocity;
        b.angular_velocity = angular_velocity;
        Ok(())
    }

    /// Total linear momentum Σ M v (kg m/s) of the dynamic bodies.
    pub fn momentum(&self) -> Vec3 {
        self.bodies
            .iter()
            .filter(|b| !b.kinematic)
            .map(|b| b.velocity * b.mass)
            .sum()
    }

    /// Transpose the fluid–boundary pairs of this step onto the bodies' samples (sequential:
    /// deterministic), V_f V_r w'(r)/r per entry.
    fn transpose_fluid(&mut self, b: &CouplingBuild) {
        let (fb, p) = (b.ctx.boundary_neighbors, b.particles);
        let n = self.local.len();
        let (first, end) = (self.first as u32, (self.first + n) as u32);
        let mut count = vec![0u32; n + 1];
        for &bj in &fb.indices {
            if bj >= first && bj < end {
                count[(bj - first) as usize + 1] += 1;
            }
        }
        for s in 0..n {
            count[s + 1] += count[s];
        }
        self.fluid_offsets.clone_from(&count);
        let total = count[n] as usize;
        self.fluid.resize(total, 0);
        self.fluid_grad.resize(total, 0.0);
        let mut next = count;
        for i in 0..p.len() {
            let s0 = fb.offsets[i] as usize;
            for (slot, &bj) in fb.of(i).iter().enumerate() {
                if bj >= first && bj < end {
                    let s = (bj - first) as usize;
                    let e = next[s] as usize;
                    next[s] += 1;
                    self.fluid[e] = i as u32;
                    self.fluid_grad[e] = p.rest_volume[i] * self.volume[s] * b.pair_dw[s0 + slot];
                }
            }
        }
    }

    /// The impulse (kg m, in the units of the fluid's q) the fluid's unknowns `q` give each
    /// sample: Σ_f q_f V_f V_r ∇W_fr, the reaction of the fluid's pressure force on it.
    fn fluid_impulse(&self, fluid: &FluidView, q: &[Real], s: usize) -> Vec3 {
        let (a, e) = (
            self.fluid_offsets[s] as usize,
            self.fluid_offsets[s + 1] as usize,
        );
        let xs = self.x[s];
        let mut j = Vec3::ZERO;
        for (&g, &f) in self.fluid_grad[a..e].iter().zip(&self.fluid[a..e]) {
            let f = f as usize;
            j += fluid.periodic.delta(Vec3::from(fluid.x[f]), xs) * (q[f] * g);
        }
        j
    }

    /// Each body's displacement under impulses `impulse` on its samples (in `motion`), and each
    /// sample's into `out` (global boundary indices).
    fn displace(&mut self, impulse: &[Vec3], out: &mut [Vec3]) {
        let (lever, bodies) = (&self.lever, &self.bodies);
        let moved: Vec<(Vec3, Vec3)> = bodies
            .par_iter()
            .zip(self.motion.par_iter())
            .map(|(b, m)| {
                let (mut j, mut t) = (Vec3::ZERO, Vec3::ZERO);
                for s in b.samples.clone() {
                    j += impulse[s];
                    t += lever[s].cross(impulse[s]);
                }
                (j * m.inv_mass, m.inv_inertia * t)
            })
            .collect();
        for (m, (du, dw)) in self.motion.iter_mut().zip(moved) {
            m.du = du;
            m.dw = dw;
        }
        let first = self.first;
        let (motion, body_of) = (&self.motion, &self.body_of);
        out[first..first + lever.len()]
            .par_iter_mut()
            .enumerate()
            .for_each(|(s, o)| {
                let m = &motion[body_of[s] as usize];
                *o = m.du + m.dw.cross(lever[s]);
            });
    }
}

impl RigidBodies {
    /// This step's geometry: lever arms, positions, mobilities and contact rows.
    fn prepare(
        &mut self,
        kernel: KernelKind,
        support: Real,
        gravity: Vec3,
        boundary: &BoundarySet,
    ) {
        let n = self.local.len();
        self.gravity = gravity;
        self.lever.clear();
        self.x.clear();
        for s in 0..n {
            let body = &self.bodies[self.body_of[s] as usize];
            self.lever.push(body.orientation * self.local[s]);
            self.x.push(boundary.x[self.first + s]);
        }
        self.motion.clear();
        self.motion.extend(self.bodies.iter().map(|body| Motion {
            inv_mass: body.inv_mass(),
            inv_inertia: body.inv_inertia_world(),
            ..Motion::default()
        }));
        crate::with_kernel!(kernel, support, |k| {
            self.contacts.build(
                k,
                boundary,
                self.first,
                &self.x,
                &self.lever,
                &self.volume,
                &self.body_of,
                &self.bodies,
                &self.motion,
            )
        });
        self.solved = false;
        self.report = None;
    }

    /// Under an explicit pressure solver (WCSPH): the bodies take the fluid's pressure force of
    /// the step (`receive`) with gravity, then their contacts are solved alone, with the same rows
    /// and relaxation as inside the implicit solves.
    fn solve_alone(&mut self, dt: Real, boundary_len: usize) {
        let mut v = vec![Vec3::ZERO; boundary_len];
        let first = self.first;
        let (mut force, mut torque) = (
            vec![Vec3::ZERO; self.bodies.len()],
            vec![Vec3::ZERO; self.bodies.len()],
        );
        for (s, f) in self.fluid_force.iter().enumerate() {
            let b = self.body_of[s] as usize;
            force[b] += *f;
            torque[b] += self.lever[s].cross(*f);
        }
        for (i, (b, m)) in self.bodies.iter().zip(self.motion.iter_mut()).enumerate() {
            m.v = b.velocity;
            m.w = b.angular_velocity;
            if !b.kinematic {
                m.v += (self.gravity + force[i] / b.mass) * dt;
                let iw = b.inertia_world() * b.angular_velocity;
                m.w += m.inv_inertia * (torque[i] - b.angular_velocity.cross(iw)) * dt;
            }
        }
        for s in 0..self.local.len() {
            let m = &self.motion[self.body_of[s] as usize];
            v[first + s] = m.v + m.w.cross(self.lever[s]);
        }
        self.solve = Some(Solve::Density);
        self.contacts
            .begin(Solve::Density, dt, self.last_dt.max(1e-6), 0.5, first, &v);
        let mut iterations = 0;
        loop {
            let mut impulse = vec![Vec3::ZERO; self.local.len()];
            self.contacts.add_impulses(&mut impulse);
            self.displace(&impulse, &mut v);
            self.contacts.relax(&v, first, &self.body_of);
            let done = self.contacts.error() <= CONTACT_TOLERANCE && iterations >= 1;
            if done || iterations >= ALONE_MAX_ITERATIONS {
                break;
            }
            self.contacts.accept();
            iterations += 1;
        }
        self.finish(dt, iterations);
    }

    /// The bodies take the velocities of the last iterate; after the density solve, friction.
    fn finish(&mut self, dt: Real, iterations: u32) {
        let solve = self.solve.take();
        // Displacements are Δt Δv in the density solve (q = p Δt²), Δv in the divergence solve.
        let scale = if solve == Some(Solve::Density) {
            1.0 / dt
        } else {
            1.0
        };
        for (b, m) in self.bodies.iter_mut().zip(&self.motion) {
            if b.kinematic {
                continue;
            }
            b.velocity = m.v + m.du * scale;
            b.angular_velocity = m.w + m.dw * scale;
        }
        self.contacts.end(solve == Some(Solve::Density), dt);
        if solve == Some(Solve::Density) {
            self.contacts.friction(
                dt,
                self.first,
                &self.lever,
                &mut self.bodies,
                &self.motion,
                &self.body_of,
            );
            self.solved = true;
            self.last_dt = dt;
            let error = self.contacts.error();
            self.report = Some(SolveReport {
                iterations,
                error,
                converged: error <= CONTACT_TOLERANCE,
            });
        }
    }
}

impl Stage for RigidBodies {
    fn name(&self) -> &'static str {
        "rigid bodies"
    }

    fn state(
        &mut self,
        s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        s.each("position", &mut self.bodies, |b| &mut b.position)?;
        s.each("orientation", &mut self.bodies, |b| &mut b.orientation)?;
        s.each("velocity", &mut self.bodies, |b| &mut b.velocity)?;
        s.each("angular_velocity", &mut self.bodies, |b| {
            &mut b.angular_velocity
        })?;
        s.value("lever", &mut self.lever)?;
        s.value("x", &mut self.x)?;
        s.value("last_dt", &mut self.last_dt)?;
        self.contacts.state(s)
    }

    fn estimated_bytes(
        &self,
        _: &crate::particles::Particles,
        sizes: &crate::stage::Sizes,
    ) -> usize {
        let (v, r) = (std::mem::size_of::<Vec3>(), std::mem::size_of::<Real>());
        // Per sample: local offset, normal, lever, position, volume, body, ≈ 30 contact entries
        // and ≈ 15 fluid entries (index and scalar); the fluid side's copy of the fluid–boundary
        // pair lists.
        self.local.len() * (4 * v + r + 4 + 45 * (4 + 2 * r) + 6 * r) + sizes.boundary_pairs * 4
    }

    fn reports(&self) -> &'static [ReportSpec] {
        &[RIGID_REPORT]
    }

    fn counts(&self) -> &'static [CountSpec] {
        &[RIGID_CONTACTS, RIGID_PUT_BACK]
    }

    /// No sample moves by more than the CFL fraction of a spacing per step (thin walls of one
    /// sample layer let faster bodies tunnel).
    fn time_step_limit(&self, ctx: &crate::stage::LimitContext) -> Option<Limit> {
        let speed = (0..self.local.len())
            .map(|s| self.velocity_of(s).length())
            .fold(0.0, Real::max);
        (speed > 0.0).then(|| Limit {
            dt: ctx.cfl * ctx.spacing / speed,
            reason: "rigid-body CFL",
        })
    }
}

impl PressureCoupling for RigidBodies {
    fn build(&mut self, b: &CouplingBuild) {
        self.prepare(b.ctx.kernel, b.ctx.support, b.ctx.gravity, b.ctx.boundary);
        self.transpose_fluid(b);
    }

    /// Fluid row i moves body B through u_iB = Σ_b V_b ∇W_ib and c_iB = Σ_b (x_b − c) × V_b ∇W_ib
    /// over B's samples, and B's motion changes row f's residual by
    /// A_fi = V_i (u_f·u_i / M + c_f·I⁻¹ c_i). Every row next to B pushes it, so the Jacobi
    /// diagonal gets this block's absolute row sum Σ_i |A_fi| (L1 Jacobi), bounded per axis of
    /// the body frame: Σ_k |u_fk| Σ_i V_i |u_ik| / M + Σ_kl |c_fk| |I⁻¹|_kl Σ_i V_i |c_il|. It
    /// cannot overshoot the body then (L1 ⪰ A): rows between a body and a wall, whose own
    /// diagonal is near zero, would otherwise each push the body with the full correction.
    fn fluid_diagonal(&self, b: &CouplingBuild, diagonal: &mut [Real]) {
        let (fb, p, per) = (b.ctx.boundary_neighbors, b.particles, b.ctx.periodic);
        let n = self.local.len();
        if n == 0 {
            return;
        }
        let (first, end) = (self.first as u32, (self.first + n) as u32);
        let frames: Vec<Mat3> = self
            .bodies
            .iter()
            .map(|body| Mat3::from_quat(body.orientation.conjugate()))
            .collect();
        // Per fluid row next to a body: the body, |u| and |c| in its frame (the rows of one
        // particle come in body order, so a particle next to two bodies gives two entries).
        let entries: Vec<(u32, u32, Vec3, Vec3)> = (0..p.len())
            .into_par_iter()
            .with_min_len(crate::parallel::CHUNK)
            .flat_map_iter(|i| {
                let s0 = fb.offsets[i] as usize;
                let mut out: Vec<(u32, u32, Vec3, Vec3)> = Vec::new();
                for (slot, &bj) in fb.of(i).iter().enumerate() {
                    if bj < first || bj >= end {
                        continue;
                    }
                    let s = (bj - first) as usize;
                    let body = self.body_of[s];
                    if self.motion[body as usize].inv_mass == 0.0 {
                        continue;
                    }
                    let g = per.delta(p.x[i], self.x[s]) * (self.volume[s] * b.pair_dw[s0 + slot]);
                    let (u, c) = (g, self.lever[s].cross(g));
                    match out.iter_mut().find(|e| e.1 == body) {
                        Some(e) => {
                            e.2 += u;
                            e.3 += c;
                        }
                        None => out.push((i as u32, body, u, c)),
                    }
                }
                out.into_iter().map(|(i, body, u, c)| {
                    let r = frames[body as usize];
                    (i, body, (r * u).abs(), (r * c).abs())
                })
            })
            .collect();
        let mut sums = vec![(Vec3::ZERO, Vec3::ZERO); self.bodies.len()];
        for &(i, body, u, c) in &entries {
            let v = p.rest_volume[i as usize];
            sums[body as usize].0 += u * v;
            sums[body as usize].1 += c * v;
        }
        for &(i, body, u, c) in &entries {
            let (su, sc) = sums[body as usize];
            let bd = &self.bodies[body as usize];
            let inv_i = Mat3::from_cols(
                bd.inv_inertia.x_axis.abs(),
                bd.inv_inertia.y_axis.abs(),
                bd.inv_inertia.z_axis.abs(),
            );
            diagonal[i as usize] += u.dot(su) / bd.mass + c.dot(inv_i * sc);
        }
    }

    /// The bodies' velocities at the start of the solve (with gravity over Δt in the density
    /// solve; gyroscopic ω × I ω too), the samples' velocities for the fluid's source, the
    /// contact rows' sources and warm starts.
    fn begin(
        &mut self,
        solve: Solve,
        _fluid: &FluidView,
        dt: Real,
        warm: Real,
        samples: &mut BoundaryPressure,
    ) -> bool {
        if self.bodies.is_empty() {
            return false;
        }
        self.solve = Some(solve);
        self.dt = dt;
        for (b, m) in self.bodies.iter().zip(self.motion.iter_mut()) {
            m.v = b.velocity;
            m.w = b.angular_velocity;
            if solve == Solve::Density && !b.kinematic {
                m.v += self.gravity * dt;
                let iw = b.inertia_world() * b.angular_velocity;
                m.w -= m.inv_inertia * b.angular_velocity.cross(iw) * dt;
            }
            m.du = Vec3::ZERO;
            m.dw = Vec3::ZERO;
        }
        let first = self.first;
        for s in 0..self.local.len() {
            let m = &self.motion[self.body_of[s] as usize];
            samples.v[first + s] = m.v + m.w.cross(self.lever[s]);
        }
        samples.moving = true;
        self.contacts
            .begin(solve, dt, self.last_dt.max(1e-6), warm, first, &samples.v);
        true
    }

    fn respond(&mut self, fluid: &FluidView, q: &[Real], samples: &mut BoundaryPressure) {
        let n = self.local.len();
        let this = &*self;
        let mut impulse: Vec<Vec3> = (0..n)
            .into_par_iter()
            .map(|s| this.fluid_impulse(fluid, q, s))
            .collect();
        self.contacts.add_impulses(&mut impulse);
        self.displace(&impulse, &mut samples.v);
        self.contacts.relax(&samples.v, self.first, &self.body_of);
    }

    fn update(&mut self, _fluid: &FluidView, js: &JacobiSettings) -> Real {
        let e = self.contacts.error();
        // Divergence solve: a compression rate, within the tolerance over the last step.
        let tolerance = match self.solve {
            Some(Solve::Density) => CONTACT_TOLERANCE,
            _ => CONTACT_TOLERANCE / self.last_dt.max(1e-6),
        };
        e * js.tolerance / tolerance
    }

    fn accept(&mut self, _samples: &mut BoundaryPressure) {
        self.contacts.accept();
    }

    fn end(&mut self, dt: Real, iterations: u32, _samples: &mut BoundaryPressure) {
        self.finish(dt, iterations);
    }

    /// A body's one layer of samples holds the fluid out by pressure alone, so a particle
    /// pressed hard into a gap of the layer goes through, and inside nothing acts on it. A
    /// fluid particle more than [`INSIDE_DEPTH`] spacings behind the face of its nearest sample
    /// of a body, now or at the end of the step to first order in Δt, is put back half a
    /// spacing in front of that face, with the body's normal velocity there if it was moving
    /// further in (inelastic); the body takes the opposite impulse, so momentum is kept. The
    /// corrections are computed per particle and applied to the bodies in particle order: the
    /// result does not depend on the threads.
    fn guard(
        &mut self,
        ctx: &crate::stage::StepContext,
        p: &mut crate::particles::Particles,
        run: &mut StageRun,
    ) {
        let n = self.local.len();
        if n == 0 {
            return;
        }
        let (fb, d) = (ctx.boundary_neighbors, ctx.spacing);
        let (first, end) = (self.first as u32, (self.first + n) as u32);
        let this = &*self;
        // Per particle put back: (particle, body, its new position, its new velocity).
        let moves: Vec<(u32, u32, Vec3, Vec3)> = (0..p.len())
            .into_par_iter()
            .with_min_len(crate::parallel::CHUNK)
            .filter_map(|i| {
                let x = p.x[i];
                let nearest = fb
                    .of(i)
                    .iter()
                    .filter(|&&bj| bj >= first && bj < end)
                    .map(|&bj| {
                        let s = (bj - first) as usize;
                        (s, this.position_of(s))
                    })
                    .min_by(|a, b| {
                        (x - a.1)
                            .length_squared()
                            .total_cmp(&(x - b.1).length_squared())
                    })?;
                let (s, xs) = nearest;
                let body = &this.bodies[this.body_of[s] as usize];
                let normal = body.orientation * this.local_normal[s];
                let depth = -(x - xs).dot(normal);
                let velocity_at =
                    |y: Vec3| body.velocity + body.angular_velocity.cross(y - body.position);
                // Its depth now, and at the end of the step to first order in Δt.
                let ahead = depth - ctx.dt * (p.v[i] - velocity_at(x)).dot(normal);
                if depth.max(ahead) <= INSIDE_DEPTH * d {
                    return None;
                }
                let to = x + normal * (depth + 0.5 * d);
                let into = (p.v[i] - velocity_at(to)).dot(normal).min(0.0);
                Some((i as u32, this.body_of[s], to, p.v[i] - normal * into))
            })
            .collect();
        for &(i, b, to, v) in &moves {
            let i = i as usize;
            let body = &mut self.bodies[b as usize];
            if !body.kinematic {
                let impulse = (v - p.v[i]) * p.mass[i];
                let lever = to - body.position;
                let inv_inertia = body.inv_inertia_world();
                body.velocity -= impulse / body.mass;
                body.angular_velocity -= inv_inertia * lever.cross(impulse);
            }
            p.x[i] = to;
            p.v[i] = v;
        }
        run.stats.count(&RIGID_PUT_BACK, moves.len() as u32);
    }

    /// Under an explicit pressure solver the bodies take the fluid's pressure force on their
    /// samples.
    fn takes_forces(&self) -> bool {
        self.explicit
    }

    fn receive(&mut self, forces: &[Vec3], _: &crate::neighbors::NeighborList) {
        let n = self.local.len();
        self.fluid_force.clear();
        self.fluid_force
            .extend_from_slice(&forces[self.first..self.first + n]);
    }

    fn advance(&mut self, step: &Advance, boundary: &mut BoundarySet, run: &mut StageRun) {
        if !self.solved {
            // No implicit solve moved the bodies (an explicit pressure solver).
            self.prepare(step.kernel, step.support, step.gravity, boundary);
            self.fluid_force.resize(self.local.len(), Vec3::ZERO);
            self.solve_alone(step.dt, boundary.len());
            self.fluid_force.iter_mut().for_each(|f| *f = Vec3::ZERO);
        }
        let dt = step.dt;
        for b in self.bodies.iter_mut() {
            b.position += b.velocity * dt;
            let w = b.angular_velocity * (0.5 * dt);
            let dq = Quat::from_xyzw(w.x, w.y, w.z, 0.0) * b.orientation;
            b.orientation = (b.orientation + dq).normalize();
        }
        self.place_samples(boundary);
        if let Some(r) = self.report.take() {
            run.stats.add(&RIGID_REPORT, r);
        }
        run.stats
            .count(&RIGID_CONTACTS, self.contacts.rows() as u32);
        // The next step's solves (if any) set it again.
        self.solved = false;
    }
}
