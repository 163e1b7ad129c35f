//! One time step: the pipeline of DESIGN.md, nothing else.
//!
//! Neighbour search (with a periodic Z-order reorder); densities; explicit non-pressure
//! accelerations; adaptive Δt; pressure; velocity update, filters and position update; blow-up
//! check.

use rayon::prelude::*;

use crate::kernel::{CubicSpline, Kernel, KernelKind, WendlandC2};
use crate::neighbors::z_order;
use crate::parallel::{self, CHUNK};
use crate::pressure::{PressureMethod, SolveReport, StepStats};
use crate::profile::Profile;
use crate::timestep::{tightest, Limit};
use crate::viscosity::{standard, xsph, ViscosityMethod};
use crate::world::World;
use crate::{Real, SimError, Vec3};

impl World {
    /// Advance by one adaptive step of at most `max_dt` seconds; returns the step taken.
    pub fn step(&mut self, max_dt: Real) -> Result<Real, SimError> {
        let h = self.settings.support_radius;
        match self.settings.kernel {
            KernelKind::CubicSpline => self.step_with(&CubicSpline::new(h), max_dt),
            KernelKind::WendlandC2 => self.step_with(&WendlandC2::new(h), max_dt),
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

    fn step_with<K: Kernel>(&mut self, k: &K, max_dt: Real) -> Result<Real, SimError> {
        let h = k.support();
        let interval = self.settings.reorder_interval;
        if interval > 0 && self.steps.is_multiple_of(interval) {
            let perm = self
                .profile
                .time("reorder", || z_order(&self.particles.x, h));
            self.particles.permute(&perm);
        }
        let mut prof = std::mem::take(&mut self.profile);
        let result = self.stages(k, max_dt, &mut prof);
        self.profile = prof;
        let dt = result?;
        self.time += dt as f64;
        self.steps += 1;
        self.last_dt = dt;
        self.check_finite()?;
        Ok(dt)
    }

    /// The pipeline of DESIGN.md for the scene's pressure method, each stage timed.
    fn stages<K: Kernel>(
        &mut self,
        k: &K,
        max_dt: Real,
        prof: &mut Profile,
    ) -> Result<Real, SimError> {
        self.stats = StepStats::default();
        self.search(k.support(), prof);
        prof.time("density", || self.compute_density(k));
        let p = &self.particles;
        self.stats.compression = (parallel::sum(p.len(), |i| {
            (p.density[i] / p.rest_density[i] - 1.0).max(0.0) as f64
        }) / p.len().max(1) as f64) as Real;
        let implicit = self.settings.pressure.is_implicit();
        if implicit {
            prof.time("pressure/factors", || {
                let nb = &self.neighbors;
                self.pressure_system.build(
                    k,
                    &self.particles,
                    &nb.fluid,
                    &nb.boundary,
                    &self.boundary,
                    &self.settings.periodic,
                )
            });
        }
        if let PressureMethod::Dfsph(d) = &self.settings.pressure {
            if d.divergence_solve {
                let report = prof.time("pressure/divergence solve", || {
                    d.correct_divergence(
                        &mut self.pressure_system,
                        &mut self.particles,
                        &self.neighbors.fluid,
                        &self.neighbors.boundary,
                        self.materials.len(),
                    )
                });
                self.stats.divergence = Some(report);
            }
        }
        prof.time("non-pressure forces", || self.non_pressure_accelerations(k));
        let dt = prof.time("time step", || {
            let v_max = parallel::max(self.particles.len(), |i| self.particles.v[i].length());
            let a_max = parallel::max(self.particles.len(), |i| self.particles.a[i].length());
            self.last_v_max = v_max;
            self.time_step(v_max, a_max, max_dt)
        })?;
        let (dt, limit) = dt;
        self.last_limit = limit.dt;
        self.last_limit_reason = limit.reason;
        if self.materials.iter().any(|m| m.viscosity.is_implicit()) {
            let methods: Vec<_> = self.materials.iter().map(|m| m.viscosity).collect();
            let c = self.laplacian;
            self.stats.viscosity = prof.time("viscosity (implicit)", || {
                crate::viscosity::solve_implicit(
                    k,
                    &methods,
                    &mut self.particles,
                    &self.neighbors.fluid,
                    &self.neighbors.boundary,
                    &self.boundary,
                    &self.settings.periodic,
                    c,
                    dt,
                    &mut self.viscosity_systems,
                )
            });
        }
        if !self.solids.is_empty() {
            self.stats.elasticity = self.elastic_accelerations(dt, prof);
        }
        if implicit {
            prof.time("integrate", || self.advance_velocity(dt));
            self.stats.density = prof.time("pressure/density solve", || self.density_solve(dt));
        } else {
            prof.time("pressure/state equation and force", || {
                self.pressure_accelerations(k)
            });
            prof.time("integrate", || self.advance_velocity(dt));
        }
        self.solids.hold_fixed(&mut self.particles);
        if !self.solids.is_empty() {
            let spacing = self.spacing();
            self.stats.contacts = prof.time("contact guard", || {
                self.settings.contact.apply(
                    &self.solids,
                    &mut self.particles,
                    &self.neighbors.fluid,
                    &self.settings.periodic,
                    dt,
                    spacing,
                    &mut self.contact_scratch,
                )
            });
        }
        prof.time("integrate", || self.advance_position(k, dt));
        Ok(dt)
    }

    pub(crate) fn search(&mut self, h: Real, prof: &mut Profile) {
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
            self.boundary
                .grid
                .neighbors_into(x, h, false, &mut nb.boundary)
        });
    }

    /// ρ_i = ρ₀_i (V_i W(0) + Σ_j V_j W_ij + Σ_b V_b W_ib): the volume form, robust to density ratios.
    pub(crate) fn compute_density<K: Kernel>(&mut self, k: &K) {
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

    fn non_pressure_accelerations<K: Kernel>(&mut self, k: &K) {
        let g = self.settings.gravity;
        self.particles
            .a
            .par_iter_mut()
            .with_min_len(CHUNK)
            .for_each(|a| *a = g);
        let methods: Vec<_> = self.materials.iter().map(|m| m.viscosity).collect();
        let nb = &self.neighbors;
        standard::accelerate(
            k,
            &methods,
            &mut self.particles,
            &nb.fluid,
            &nb.boundary,
            &self.boundary,
            &self.settings.periodic,
            self.laplacian,
        );
    }

    /// Elastic accelerations of the solids (Peer 2018 implicit, Solenthaler 2007 explicit), which
    /// replace or add to the other non-pressure accelerations of their particles.
    fn elastic_accelerations(&mut self, dt: Real, prof: &mut Profile) -> Option<SolveReport> {
        use crate::elasticity::{merge, ElasticityMethod};
        let solids = &mut self.solids;
        prof.time("elasticity/gather", || solids.gather(&mut self.particles));
        let mut report = None;
        for g in 0..solids.groups.len() {
            match solids.groups[g].method {
                ElasticityMethod::Peer2018(m) => {
                    report = merge(report, solids.peer2018_step(g, &m, dt, prof));
                }
                ElasticityMethod::Solenthaler2007(m) => {
                    prof.time("elasticity/explicit", || solids.solenthaler2007_step(g, &m))
                }
            }
        }
        prof.time("elasticity/gather", || solids.scatter(&mut self.particles));
        report
    }

    /// The constant-density solve of an implicit method on the predicted velocities in `v`.
    fn density_solve(&mut self, dt: Real) -> Option<SolveReport> {
        let nmat = self.materials.len();
        let (sys, p, ff, fb) = (
            &mut self.pressure_system,
            &mut self.particles,
            &self.neighbors.fluid,
            &self.neighbors.boundary,
        );
        match &self.settings.pressure {
            PressureMethod::Dfsph(d) => Some(d.correct_density(sys, p, ff, fb, nmat, dt)),
            PressureMethod::Iisph(i) => Some(i.solve(sys, p, ff, fb, nmat, dt)),
            PressureMethod::Wcsph(_) => None,
        }
    }

    /// WCSPH: pressure from the state equation, its force added to the accelerations.
    fn pressure_accelerations<K: Kernel>(&mut self, k: &K) {
        let nb = &self.neighbors;
        if let PressureMethod::Wcsph(w) = &self.settings.pressure {
            w.update_pressure(&mut self.particles);
            w.accelerate(
                k,
                &mut self.particles,
                &nb.fluid,
                &nb.boundary,
                &self.boundary,
                self.settings.gravity,
                &self.settings.periodic,
            );
        }
    }

    /// Symplectic Euler, velocity half: v += Δt a.
    fn advance_velocity(&mut self, dt: Real) {
        let p = &mut self.particles;
        p.v.par_iter_mut()
            .with_min_len(CHUNK)
            .zip(p.a.par_iter())
            .for_each(|(v, a)| *v += *a * dt);
    }

    /// XSPH filter, then x += Δt v.
    fn advance_position<K: Kernel>(&mut self, k: &K, dt: Real) {
        let p = &mut self.particles;
        let c: Vec<Real> = self.materials.iter().map(|m| m.xsph).collect();
        let per = self.settings.periodic;
        xsph::apply(k, &c, p, &self.neighbors.fluid, &per, &mut self.scratch);
        p.x.par_iter_mut()
            .with_min_len(CHUNK)
            .zip(p.v.par_iter())
            .for_each(|(x, v)| *x = per.wrap(*x + *v * dt));
    }

    /// The tightest stability limit (METHODS.md §3), at most `max_dt`.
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
        // The standard Laplacian's lattice coefficient C (10 in the continuum) scales its
        // stiffness, and so the step it allows.
        let c = self.laplacian;
        let nu = self
            .materials
            .iter()
            .map(|m| match m.viscosity {
                ViscosityMethod::Standard { .. } => m.viscosity.max_nu() * c / 10.0,
                v => v.max_nu(),
            })
            .fold(0.0, Real::max);
        if nu > 0.0 {
            limits.push(Limit {
                dt: 0.125 * (0.5 * h).powi(2) / nu,
                reason: "explicit viscosity",
            });
        }
        if let PressureMethod::Wcsph(w) = &s.pressure {
            limits.push(w.time_step_limit(ts.cfl, h, v_max));
        }
        let elastic = self.solids.explicit_time_step(ts.cfl, d);
        if elastic.is_finite() {
            limits.push(Limit {
                dt: elastic,
                reason: "explicit elasticity",
            });
        }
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
        let Some(i) = bad else { return Ok(()) };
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
