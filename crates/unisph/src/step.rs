//! One time step: the pipeline of DESIGN.md, nothing else. It names no method: every method is a
//! stage of the world's pipeline (`stage.rs`), put in place by its registration (`methods.rs`).
//!
//! 1. Neighbour search (with a periodic Z-order reorder that every stage's state follows).
//! 2. Densities; the pressure solver's factors, with the coupled phases' rows.
//! 3. The divergence-free solve (DFSPH), on the current velocities.
//! 4. Explicit forces: gravity, explicit viscosity, surface tension, ...
//! 5. Δt from the CFL condition and every stage's own limit.
//! 6. Velocity solves over Δt: implicit viscosity; elasticity with its zero-energy-mode
//!    correction.
//! 7. The pressure solve over every phase: the step's velocities.
//! 8. Filters: clamped solids, the contact guard, XSPH.
//! 9. Positions, the coupled phases' (rigid bodies) included; the blow-up check.

use rayon::prelude::*;

use crate::kernel::Kernel;
use crate::neighbors::z_order;
use crate::parallel::{self, CHUNK};
use crate::particles::Particles;
use crate::profile::Profile;
use crate::stage::{LimitContext, StageRun, StepContext};
use crate::timestep::{tightest, Limit};
use crate::world::{Pipeline, World};
use crate::{Real, SimError, Vec3};

impl World {
    /// Advance by one adaptive step of at most `max_dt` seconds; returns the step taken.
    pub fn step(&mut self, max_dt: Real) -> Result<Real, SimError> {
        // The step runs on a worker of the thread pool: a parallel loop started from a thread
        // outside the pool hands its work over and sleeps until it is done, and a step has
        // about a hundred such loops. On a worker, a loop too short to split runs in place, and
        // the other workers take their share without the caller waking up. One hand-over per step
        // instead of one per loop: 1.50 → 1.04 ms per step on the 956-particle coiling bench.
        rayon::scope(|_| self.step_on_pool(max_dt))
    }

    fn step_on_pool(&mut self, max_dt: Real) -> Result<Real, SimError> {
        let h = self.settings.support_radius;
        let interval = self.settings.reorder_interval;
        if interval > 0 && self.steps.is_multiple_of(interval) {
            let perm = self
                .profile
                .time("reorder", || z_order(&self.particles.x, h));
            self.permute(&perm);
        }
        self.solids.locate(&self.particles);
        let mut prof = std::mem::take(&mut self.profile);
        let result = self.stages(max_dt, &mut prof);
        self.profile = prof;
        let dt = result?;
        self.time += dt as f64;
        self.steps += 1;
        self.last_dt = dt;
        self.check_finite()?;
        self.reshape_solids();
        Ok(dt)
    }

    /// Reorder the particles by `perm` (`perm[new] = old`, a permutation of 0..n), and every
    /// stage's state with them.
    pub fn permute(&mut self, perm: &[u32]) {
        self.particles.permute(perm);
        for s in self.pipeline.stages_mut() {
            s.permute(perm, &self.particles);
        }
    }

    /// Rebuild the rest state of the bodies that stages asked for, and tell every stage.
    fn reshape_solids(&mut self) {
        let requests: Vec<_> = self
            .pipeline
            .stages_mut()
            .filter_map(|s| s.reshape())
            .collect();
        if requests.is_empty() {
            return;
        }
        let h = self.settings.support_radius;
        let mut bodies = Vec::new();
        for r in &requests {
            crate::with_kernel!(self.settings.kernel, h, |k| self
                .solids
                .reshape(k, &r.bodies, &r.rest_x));
            bodies.extend_from_slice(&r.bodies);
        }
        for s in self.pipeline.stages_mut() {
            s.solids_reshaped(&self.solids, &bodies);
        }
    }

    /// The Δt the first step will take (before any pressure has built up).
    pub fn initial_time_step(&self) -> Result<Real, SimError> {
        let g = self.settings.gravity;
        let a_max = if self.particles.is_empty() {
            0.0
        } else {
            g.length()
        };
        let v_max = parallel::max(self.particles.len(), |i| self.particles.v[i].length());
        self.time_step(v_max, a_max, Real::INFINITY).map(|t| t.0)
    }

    /// The pipeline of DESIGN.md, each stage timed.
    fn stages(&mut self, max_dt: Real, prof: &mut Profile) -> Result<Real, SimError> {
        let mut stats = std::mem::take(&mut self.stats);
        stats.solves.clear();
        stats.counts.clear();
        self.search(prof);
        prof.time("density", || self.compute_density());
        let p = &self.particles;
        stats.compression = (parallel::sum(p.len(), |i| {
            (p.density[i] / p.rest_density[i] - 1.0).max(0.0) as f64
        }) / p.len().max(1) as f64) as Real;
        if let Some(bound) = self.pipeline.pressure.compression_bound() {
            if stats.compression > bound {
                let e = SimError::Overcompressed {
                    step: self.steps,
                    time: self.time,
                    percent: 100.0 * stats.compression,
                    bound: 100.0 * bound,
                };
                self.stats = stats;
                return Err(e);
            }
        }
        // Before Δt: the pressure solver's factors and divergence solve, the explicit forces.
        {
            let (ctx, p, pl) = self.parts(0.0);
            let mut run = StageRun {
                profile: prof,
                stats: &mut stats,
            };
            pl.pressure.prepare(&ctx, p, &mut pl.couplings, &mut run);
            pl.pressure
                .correct_divergence(&ctx, p, &mut pl.couplings, &mut run);
            let start = std::time::Instant::now();
            for f in &mut pl.forces {
                f.accelerate(&ctx, p, &mut run);
            }
            run.profile.add("non-pressure forces", start.elapsed());
        }
        let dt = prof.time("time step", || {
            let p = &self.particles;
            let v_max = parallel::max(p.len(), |i| p.v[i].length());
            let a_max = parallel::max(p.len(), |i| p.a[i].length());
            self.last_v_max = v_max;
            self.time_step(v_max, a_max, max_dt)
        });
        let (dt, limit) = match dt {
            Ok(x) => x,
            Err(e) => {
                self.stats = stats;
                return Err(e);
            }
        };
        self.last_limit = limit.dt;
        self.last_limit_reason = limit.reason.into();
        // Over Δt: the velocity solves, the pressure solve, the filters, the positions.
        {
            let (ctx, p, pl) = self.parts(dt);
            let mut run = StageRun {
                profile: prof,
                stats: &mut stats,
            };
            for s in &mut pl.solves {
                s.solve(&ctx, p, &mut run);
            }
            pl.pressure.advance(&ctx, p, &mut pl.couplings, &mut run);
            for s in &mut pl.solves {
                s.after_pressure(&ctx, p, &mut run);
            }
            for f in &mut pl.filters {
                f.filter(&ctx, p, &mut run);
            }
            for c in &mut pl.couplings {
                c.guard(&ctx, p, &mut run);
            }
            let per = ctx.periodic;
            run.profile.time("integrate", || {
                p.x.par_iter_mut()
                    .with_min_len(CHUNK)
                    .zip(p.v.par_iter())
                    .for_each(|(x, v)| *x = per.wrap(*x + *v * dt));
            });
        }
        // The coupled phases move what they own (rigid bodies and their samples).
        {
            let mut run = StageRun {
                profile: prof,
                stats: &mut stats,
            };
            let s = &self.settings;
            let step = crate::pressure::coupling::Advance {
                dt,
                gravity: s.gravity,
                kernel: s.kernel,
                support: s.support_radius,
            };
            for c in self.pipeline.couplings.iter_mut() {
                c.advance(&step, &mut self.boundary, &mut run);
            }
        }
        self.stats = stats;
        Ok(dt)
    }

    /// The world taken apart for a step of `dt`: the context every stage reads, and the
    /// particles and the pipeline the stages change.
    fn parts(&mut self, dt: Real) -> (StepContext<'_>, &mut Particles, &mut Pipeline) {
        let World {
            settings,
            materials,
            particles,
            boundary,
            solids,
            neighbors,
            pipeline,
            time,
            ..
        } = self;
        let ctx = StepContext {
            kernel: settings.kernel,
            support: settings.support_radius,
            spacing: 2.0 * settings.particle_radius,
            gravity: settings.gravity,
            periodic: &settings.periodic,
            neighbors: &neighbors.fluid,
            boundary,
            boundary_neighbors: &neighbors.boundary,
            solids,
            materials,
            dt,
            time: *time,
        };
        (ctx, particles, pipeline)
    }

    pub(crate) fn search(&mut self, prof: &mut Profile) {
        use crate::boundary::BoundaryModel;
        let h = self.settings.support_radius;
        let nb = &mut self.neighbors;
        let x = &self.particles.x;
        let per = self.settings.periodic;
        prof.time("neighbour search/grid", || {
            nb.grid.rebuild_periodic(x, h, per)
        });
        prof.time("neighbour search/fluid", || {
            nb.grid.neighbors_into(x, h, true, &mut nb.fluid)
        });
        prof.time("neighbour search/boundary", || {
            self.boundary.update(x, h, &per, &mut nb.boundary)
        });
    }

    /// ρ_i = ρ₀_i (V_i W(0) + Σ_j V_j W_ij + Σ_b V_b W_ib): the volume form, robust to density ratios.
    pub(crate) fn compute_density(&mut self) {
        crate::with_kernel!(self.settings.kernel, self.settings.support_radius, |k| self
            .density_with(k))
    }

    fn density_with<K: Kernel>(&mut self, k: &K) {
        let p = &mut self.particles;
        let (x, vol, rho0) = (&p.x, &p.rest_volume, &p.rest_density);
        let (ff, fb, b, per) = (
            &self.neighbors.fluid,
            &self.neighbors.boundary,
            &self.boundary,
            &self.settings.periodic,
        );
        p.density
            .par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(i, rho)| {
                let mut s = vol[i] * k.w_zero();
                for &j in ff.of(i) {
                    s += vol[j as usize] * k.value(per.delta(x[i], x[j as usize]));
                }
                for &bj in fb.of(i) {
                    s += b.volume[bj as usize] * k.value(per.delta(x[i], b.x[bj as usize]));
                }
                *rho = rho0[i] * s;
            });
    }

    /// The tightest stability limit (METHODS.md §3) of the CFL condition, the force limit and
    /// every stage's own, at most `max_dt`.
    ///
    /// A step that would stop just short of `max_dt` (the next frame) is evened out: between one
    /// and two stability limits away, the frame is reached in two equal steps, so no step is
    /// tiny (an implicit solver corrects the density error of a tiny step with huge velocities).
    /// Returns the step and the stability limit, which bounds the next step's growth.
    fn time_step(&self, v_max: Real, a_max: Real, max_dt: Real) -> Result<(Real, Limit), SimError> {
        let s = &self.settings;
        let ts = &s.time_step;
        let (d, h) = (self.spacing(), s.support_radius);
        let mut limits = Vec::with_capacity(8);
        if self.steps == 0 {
            limits.push(Limit {
                dt: ts.initial,
                reason: "initial step",
            });
        } else if self.last_limit > 0.0 {
            limits.push(Limit {
                dt: ts.growth * self.last_limit,
                reason: "step growth",
            });
        }
        if v_max > 0.0 {
            limits.push(Limit {
                dt: ts.cfl * d / v_max,
                reason: "advection CFL",
            });
        }
        if a_max > 0.0 {
            limits.push(Limit {
                dt: 0.25 * (0.5 * h / a_max).sqrt(),
                reason: "force limit",
            });
        }
        let ctx = LimitContext {
            cfl: ts.cfl,
            spacing: d,
            support: h,
            v_max,
            a_max,
            gravity: s.gravity.length(),
        };
        limits.extend(
            self.pipeline
                .stages()
                .filter_map(|stage| stage.time_step_limit(&ctx)),
        );
        let lim = tightest(&limits, ts.max);
        if lim.dt < ts.min || lim.dt.is_nan() {
            return Err(SimError::TimeStepCollapse {
                step: self.steps,
                time: self.time,
                dt: lim.dt,
                min: ts.min,
                reason: lim.reason,
            });
        }
        let max_dt = max_dt.max(0.0);
        let dt = if max_dt <= lim.dt {
            max_dt
        } else if max_dt < 2.0 * lim.dt {
            0.5 * max_dt
        } else {
            lim.dt
        };
        Ok((dt, lim))
    }

    /// Stop on a rigid body whose state is not finite or runs away, naming the body.
    fn check_bodies(&self) -> Result<(), SimError> {
        let Some(rigid) = self.stage::<crate::rigid::RigidBodies>() else {
            return Ok(());
        };
        let max_speed = self.settings.max_speed;
        let fmt = |v: Vec3| format!("({}, {}, {})", v.x, v.y, v.z);
        for b in &rigid.bodies {
            let bad = if !b.position.is_finite() {
                Some(("position", fmt(b.position)))
            } else if !b.velocity.is_finite() || !b.angular_velocity.is_finite() {
                Some(("velocity", fmt(b.velocity)))
            } else if b.velocity.length() > max_speed {
                Some((
                    "speed",
                    format!("{} m/s (limit {max_speed} m/s)", b.velocity.length()),
                ))
            } else {
                None
            };
            if let Some((field, value)) = bad {
                return Err(SimError::BodyBlowUp {
                    step: self.steps,
                    time: self.time,
                    body: b.name.clone(),
                    field,
                    value,
                });
            }
        }
        Ok(())
    }

    /// Stop on the first non-finite or runaway value, naming the particle by its creation index.
    fn check_finite(&self) -> Result<(), SimError> {
        let p = &self.particles;
        let max_speed = self.settings.max_speed;
        let bad = (0..p.len())
            .into_par_iter()
            .with_min_len(CHUNK)
            .find_first(|&i| {
                !p.x[i].is_finite()
                    || !p.v[i].is_finite()
                    || p.v[i].length() > max_speed
                    || !p.density[i].is_finite()
            });
        let Some(i) = bad else {
            return self.check_bodies();
        };
        let fmt = |v: Vec3| format!("({}, {}, {})", v.x, v.y, v.z);
        let (field, value) = if !p.x[i].is_finite() {
            ("position", fmt(p.x[i]))
        } else if !p.v[i].is_finite() {
            ("velocity", fmt(p.v[i]))
        } else if !p.density[i].is_finite() {
            ("density", p.density[i].to_string())
        } else {
            (
                "speed",
                format!("{} m/s (limit {max_speed} m/s)", p.v[i].length()),
            )
        };
        Err(SimError::BlowUp {
            step: self.steps,
            time: self.time,
            particle: p.id[i],
            field,
            value,
        })
    }
}
