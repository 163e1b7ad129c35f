//! `import unisph`: scenes built, stepped and read from Python, particle data as numpy arrays.
//!
//! The Python-facing documentation is in the docstrings here and in `python/unisph/_unisph.pyi`.
//! Every per-particle array is in creation order (row k is the same particle in every call and
//! every exported frame), whatever order the solver keeps its particles in; arrays are copies.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use numpy::{PyArray1, PyArray2, PyArrayDescrMethods, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use unisph::parallel::{cores, max_threads};
use unisph::report::SolveReport;
use unisph::{Real, Vec3, World};
use unisph_io::Frame;
use unisph_scene::resume::Origin;
use unisph_scene::Built;

create_exception!(
    unisph,
    SceneError,
    PyException,
    "A scene was refused: the message names the file, the JSON path and what was expected."
);
create_exception!(
    unisph,
    SimulationError,
    PyException,
    "The simulation could not go on (it blew up, or its time step collapsed), or a frame could not be written."
);

fn scene_error(e: unisph_scene::SceneError) -> PyErr {
    SceneError::new_err(e.to_string())
}

fn simulation_error(e: unisph::SimError) -> PyErr {
    SimulationError::new_err(e.to_string())
}

/// Relative slack on landing exactly on a requested time (steps are f32 in the default build).
const LANDING: f64 = 1e-6;

/// A scene's world, stepped from Python.
#[pyclass(module = "unisph")]
struct Simulation {
    built: Built,
    /// The scene as built, for checkpoints.
    origin: Origin,
    /// Index of the next frame time (k / frame_rate) the run has not reached yet.
    next_frame: u64,
    /// A thread pool of this simulation's own (`threads=`), or rayon's global one.
    pool: Option<Arc<rayon::ThreadPool>>,
}

/// `max_memory=` in bytes: positive, or None for the memory available now.
fn memory_limit(max_memory: Option<i64>) -> PyResult<Option<u64>> {
    match max_memory {
        Some(b) if b <= 0 => Err(PyValueError::new_err(format!(
            "max_memory: expected a positive number of bytes, found {b}"
        ))),
        b => Ok(b.map(|b| b as u64)),
    }
}

impl Simulation {
    fn new(built: Built, origin: Origin, threads: Option<i64>) -> PyResult<Self> {
        let pool = match threads {
            None => None,
            Some(n) if n <= 0 => {
                return Err(PyValueError::new_err(format!(
                    "threads: expected a positive number of threads, found {n}"
                )))
            }
            Some(n) if n as usize > max_threads() => {
                return Err(PyValueError::new_err(format!(
                    "threads: expected at most {} (four per core of the {} here), found {n}",
                    max_threads(),
                    cores()
                )))
            }
            Some(n) => Some(Arc::new(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n as usize)
                    .build()
                    .map_err(|e| SimulationError::new_err(format!("threads: {e}")))?,
            )),
        };
        Ok(Self {
            built,
            origin,
            next_frame: 1,
            pool,
        })
    }

    /// Run `f` on this simulation's pool (or the global one), the GIL released.
    fn detached<R: Send>(
        py: Python<'_>,
        pool: &Option<Arc<rayon::ThreadPool>>,
        f: impl FnOnce() -> R + Send,
    ) -> R {
        py.detach(|| match pool {
            Some(p) => p.install(f),
            None => f(),
        })
    }

    fn world(&self) -> &World {
        &self.built.world
    }

    fn frame_interval(&self) -> f64 {
        1.0 / self.built.config.frame_rate
    }

    /// Step until `target` (absolute time), the GIL released.
    fn advance_to(&mut self, py: Python<'_>, target: f64) -> PyResult<()> {
        let world = &mut self.built.world;
        Self::detached(py, &self.pool, || {
            let slack = LANDING * target.abs().max(1e-3);
            while world.time < target - slack {
                world.step((target - world.time) as Real)?;
            }
            Ok::<(), unisph::SimError>(())
        })
        .map_err(simulation_error)
    }

    fn bodies(&self) -> Option<&unisph::rigid::RigidBodies> {
        self.world().stage::<unisph::rigid::RigidBodies>()
    }

    /// One row per rigid body, `row(b)` its values; shape (bodies, width).
    fn body_rows<'py>(
        &self,
        py: Python<'py>,
        row: impl Fn(&unisph::rigid::Body) -> Vec<Real>,
    ) -> Bound<'py, PyArray2<Real>> {
        let rows: Vec<Vec<Real>> = self
            .bodies()
            .map_or_else(Vec::new, |r| r.bodies.iter().map(&row).collect());
        let width = rows.first().map_or(3, |r| r.len());
        let n = rows.len();
        let flat: Vec<Real> = rows.into_iter().flatten().collect();
        // The shape matches the data by construction.
        PyArray1::from_vec(py, flat)
            .reshape([n, width])
            .unwrap_or_else(|_| PyArray2::zeros(py, [n, width], false))
    }

    /// Row k = the particle with id k.
    fn by_id<T: Copy>(&self, values: &[T]) -> Vec<T> {
        self.world()
            .particles
            .index_of_id()
            .iter()
            .map(|&i| values[i as usize])
            .collect()
    }

    fn vectors<'py>(&self, py: Python<'py>, v: &[Vec3]) -> Bound<'py, PyArray2<Real>> {
        let rows: Vec<[Real; 3]> = self.by_id(v).iter().map(|x| x.to_array()).collect();
        let n = rows.len();
        let flat: Vec<Real> = rows.into_iter().flatten().collect();
        // The shape matches the data by construction.
        PyArray1::from_vec(py, flat)
            .reshape([n, 3])
            .unwrap_or_else(|_| PyArray2::zeros(py, [n, 3], false))
    }

    /// Validate an (n, 3) float array and return its rows in creation order.
    fn read_vectors(&self, name: &str, array: &Bound<'_, PyAny>) -> PyResult<Vec<Vec3>> {
        let n = self.world().particles.len();
        let Ok(untyped) = array.cast::<numpy::PyUntypedArray>() else {
            return Err(PyTypeError::new_err(format!(
                "{name}: expected a numpy array of shape ({n}, 3) and a float dtype, found {}",
                array.get_type().name()?
            )));
        };
        let dtype = untyped.dtype();
        if !(dtype.is_equiv_to(&numpy::dtype::<f32>(array.py()))
            || dtype.is_equiv_to(&numpy::dtype::<f64>(array.py())))
        {
            return Err(PyTypeError::new_err(format!(
                "{name}: expected dtype float32 or float64, found {}",
                dtype.str()?
            )));
        }
        if untyped.shape() != [n, 3] {
            return Err(PyValueError::new_err(format!(
                "{name}: expected shape ({n}, 3) (one row per particle), found {:?}",
                untyped.shape()
            )));
        }
        let rows: Vec<[f64; 3]> = if let Ok(a) = array.cast::<PyArray2<f64>>() {
            let a = a.readonly();
            a.as_array()
                .rows()
                .into_iter()
                .map(|r| [r[0], r[1], r[2]])
                .collect()
        } else {
            let a = array.cast::<PyArray2<f32>>()?.readonly();
            a.as_array()
                .rows()
                .into_iter()
                .map(|r| [r[0] as f64, r[1] as f64, r[2] as f64])
                .collect()
        };
        if let Some(k) = rows.iter().position(|r| r.iter().any(|c| !c.is_finite())) {
            return Err(PyValueError::new_err(format!(
                "{name}: row {k} is not finite: {:?}",
                rows[k]
            )));
        }
        Ok(rows
            .into_iter()
            .map(|r| Vec3::new(r[0] as Real, r[1] as Real, r[2] as Real))
            .collect())
    }

    /// Scatter rows in creation order into the solver's order.
    fn scatter(
        &mut self,
        rows: Vec<Vec3>,
        field: impl Fn(&mut unisph::particles::Particles) -> &mut Vec<Vec3>,
    ) {
        let order = self.built.world.particles.index_of_id();
        let p = &mut self.built.world.particles;
        let target = field(p);
        for (k, r) in rows.into_iter().enumerate() {
            target[order[k] as usize] = r;
        }
    }
}

fn report_dict<'py>(py: Python<'py>, r: &Option<SolveReport>) -> PyResult<Bound<'py, PyAny>> {
    match r {
        None => Ok(py.None().into_bound(py)),
        Some(r) => {
            let d = PyDict::new(py);
            d.set_item("iterations", r.iterations)?;
            d.set_item("error", r.error)?;
            d.set_item("converged", r.converged)?;
            Ok(d.into_any())
        }
    }
}

#[pymethods]
impl Simulation {
    /// Load, validate and build a scene file. Raises SceneError naming the file and JSON path.
    /// `threads`: step on a pool of that many threads of this simulation's own (default: all
    /// cores, shared). Results do not depend on it. `max_memory` (bytes): refuse a scene whose
    /// objects, counted before they are sampled, would need more (default: the memory available).
    #[staticmethod]
    #[pyo3(signature = (path, threads=None, max_memory=None))]
    fn from_file(path: PathBuf, threads: Option<i64>, max_memory: Option<i64>) -> PyResult<Self> {
        let limit = memory_limit(max_memory)?;
        let file = path.display().to_string();
        let origin = Origin::of_file(&path).map_err(scene_error)?;
        let built = origin
            .build(limit)
            .map_err(|e| scene_error(e.in_file(&file)))?;
        Self::new(built, origin, threads)
    }

    /// A simulation that goes on from the checkpoint at `path` (written by `save` or by
    /// `unisph run --checkpoint-every`): its scene is built again and its state loaded, so that
    /// stepping it gives what the saved simulation would have, bit for bit. Meshes are read
    /// again from where the scene had them. A damaged or foreign file raises SceneError.
    #[staticmethod]
    #[pyo3(signature = (path, threads=None, max_memory=None))]
    fn load(
        py: Python<'_>,
        path: PathBuf,
        threads: Option<i64>,
        max_memory: Option<i64>,
    ) -> PyResult<Self> {
        let limit = memory_limit(max_memory)?;
        let file = path.display().to_string();
        let bytes = std::fs::read(&path)
            .map_err(|e| SceneError::new_err(format!("{file}: cannot read the checkpoint: {e}")))?;
        let (built, origin, extra) = py
            .detach(|| unisph_scene::resume::load(&bytes, &file, limit))
            .map_err(scene_error)?;
        let mut sim = Self::new(built, origin, threads)?;
        // The CLI's checkpoints count frames of their own; Python's next frame follows the clock.
        sim.next_frame = match extra.get("next_frame").and_then(|v| v.as_u64()) {
            Some(k) => k,
            None => {
                let t = sim.built.world.time * sim.built.config.frame_rate;
                (t * (1.0 + LANDING)).floor() as u64 + 1
            }
        };
        Ok(sim)
    }

    /// Write a checkpoint of the simulation as it stands to `path` (atomically): every particle
    /// field, the solvers' warm starts, each method's state, the clock and the scene.
    /// `Simulation.load(path)` goes on from it bit for bit.
    fn save(&mut self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let extra = serde_json::json!({ "next_frame": self.next_frame });
        let (world, origin) = (&mut self.built.world, &self.origin);
        let bytes = py.detach(|| unisph_scene::resume::save(world, origin, extra));
        unisph_io::write_atomic(&path, &bytes).map_err(|e| {
            SimulationError::new_err(format!(
                "{}: cannot write the checkpoint: {e}",
                path.display()
            ))
        })
    }

    /// Build a scene given as a dict with the layout of a scene file. Relative paths in it (meshes)
    /// are resolved against `base_dir` (default: the current directory); `name` names exports.
    #[staticmethod]
    #[pyo3(signature = (scene, base_dir=None, name="scene", threads=None, max_memory=None))]
    fn from_dict(
        py: Python<'_>,
        scene: &Bound<'_, PyAny>,
        base_dir: Option<PathBuf>,
        name: &str,
        threads: Option<i64>,
        max_memory: Option<i64>,
    ) -> PyResult<Self> {
        let limit = memory_limit(max_memory)?;
        if !scene.is_instance_of::<PyDict>() {
            return Err(PyTypeError::new_err(format!(
                "scene: expected a dict with the layout of a scene file, found {}",
                scene.get_type().name()?
            )));
        }
        let text: String = py
            .import("json")?
            .call_method1("dumps", (scene,))
            .and_then(|t| t.extract())
            .map_err(|e| SceneError::new_err(format!("<dict>: not expressible as JSON: {e}")))?;
        let dir = base_dir.unwrap_or_else(|| PathBuf::from("."));
        let origin = Origin::new(text, &dir, name);
        let built = origin
            .build(limit)
            .map_err(|e| scene_error(e.in_file("<dict>")))?;
        Self::new(built, origin, threads)
    }

    /// Threads of this simulation's own pool, or None for rayon's global pool (all cores).
    #[getter]
    fn threads(&self) -> Option<usize> {
        self.pool.as_ref().map(|p| p.current_num_threads())
    }

    /// Simulated time (s).
    #[getter]
    fn time(&self) -> f64 {
        self.world().time
    }

    /// The last step's Δt (s); 0 before the first step.
    #[getter]
    fn dt(&self) -> f64 {
        self.world().last_dt as f64
    }

    /// Steps taken so far.
    #[getter]
    fn step_count(&self) -> u64 {
        self.world().steps
    }

    /// The scene's end time (s), the default `until` of `run`.
    #[getter]
    fn end_time(&self) -> f64 {
        self.built.config.end_time
    }

    /// Frames per simulated second (the scene's `simulation.frame_rate`).
    #[getter]
    fn frame_rate(&self) -> f64 {
        self.built.config.frame_rate
    }

    /// Number of dynamic particles.
    #[getter]
    fn particle_count(&self) -> usize {
        self.world().particles.len()
    }

    /// Material names; `material[k]` indexes this list.
    #[getter]
    fn materials(&self) -> Vec<String> {
        self.world()
            .materials
            .iter()
            .map(|m| m.name.clone())
            .collect()
    }

    /// One adaptive step of at most `max_dt` seconds (default: as large as stability allows).
    /// Returns the Δt taken. Raises SimulationError if the simulation blows up.
    #[pyo3(signature = (max_dt=None))]
    fn step(&mut self, py: Python<'_>, max_dt: Option<f64>) -> PyResult<f64> {
        let max_dt = match max_dt {
            None => Real::INFINITY,
            Some(t) if t.is_finite() && t > 0.0 => t as Real,
            Some(t) => {
                return Err(PyValueError::new_err(format!(
                    "max_dt: expected a positive number of seconds, found {t}"
                )))
            }
        };
        let world = &mut self.built.world;
        Self::detached(py, &self.pool, || world.step(max_dt))
            .map(|dt| dt as f64)
            .map_err(simulation_error)
    }

    /// Advance by `duration` seconds, landing on time + duration exactly.
    fn advance(&mut self, py: Python<'_>, duration: f64) -> PyResult<()> {
        if !(duration.is_finite() && duration >= 0.0) {
            return Err(PyValueError::new_err(format!(
                "duration: expected a number of seconds ≥ 0, found {duration}"
            )));
        }
        let target = self.world().time + duration;
        self.advance_to(py, target)?;
        // Frames passed over are not reported by a later run.
        let interval = self.frame_interval();
        while (self.next_frame as f64) * interval <= self.world().time + LANDING * interval {
            self.next_frame += 1;
        }
        Ok(())
    }

    /// Run until `until` seconds (default: the scene's end time), calling `on_frame(sim, k)` each
    /// time the run reaches a frame time k / frame_rate (k ≥ 1; the initial state is frame 0 and
    /// is not reported). With `progress`, a one-line bar is written to sys.stderr. Returns the
    /// number of frames reported. Exceptions raised by `on_frame` stop the run and propagate.
    #[pyo3(signature = (until=None, on_frame=None, progress=false))]
    fn run(
        slf: &Bound<'_, Self>,
        until: Option<f64>,
        on_frame: Option<Bound<'_, PyAny>>,
        progress: bool,
    ) -> PyResult<u64> {
        let py = slf.py();
        let until = match until {
            None => slf.borrow().built.config.end_time,
            Some(t) if t.is_finite() => t,
            Some(t) => {
                return Err(PyValueError::new_err(format!(
                    "until: expected a finite time in seconds, found {t}"
                )))
            }
        };
        if let Some(f) = &on_frame {
            if !f.is_callable() {
                return Err(PyTypeError::new_err(format!(
                    "on_frame: expected a callable (sim, frame), found {}",
                    f.get_type().name()?
                )));
            }
        }
        let (stdout, stderr) = if progress {
            let sys = py.import("sys")?;
            (Some(sys.getattr("stdout")?), Some(sys.getattr("stderr")?))
        } else {
            (None, None)
        };
        let (interval, start) = {
            let s = slf.borrow();
            (s.frame_interval(), s.world().time)
        };
        let total = ((until - start) / interval + LANDING).floor().max(0.0) as u64;
        let mut reported = 0u64;
        let mut last_bar = 0usize;
        loop {
            let (frame, frame_time, now) = {
                let s = slf.borrow();
                (s.next_frame, s.next_frame as f64 * interval, s.world().time)
            };
            if now >= until - LANDING * until.abs().max(1e-3) {
                break;
            }
            let target = frame_time.min(until);
            slf.borrow_mut().advance_to(py, target)?;
            py.check_signals()?;
            let reached = slf.borrow().world().time >= frame_time - LANDING * interval;
            if !reached {
                continue;
            }
            slf.borrow_mut().next_frame = frame + 1;
            reported += 1;
            // The bar stays below whatever on_frame prints: cleared before the call, redrawn after.
            if let Some(err) = &stderr {
                err.call_method1("write", (format!("\r{}\r", " ".repeat(last_bar)),))?;
            }
            if let Some(f) = &on_frame {
                f.call1((slf, frame))?;
            }
            if let (Some(out), Some(err)) = (&stdout, &stderr) {
                // What on_frame printed comes first even where both streams share a pipe.
                out.call_method0("flush")?;
                let s = slf.borrow();
                let w = s.world();
                let done = reported.min(total.max(1));
                let width = 30usize;
                let filled = (width as u64 * done / total.max(1)) as usize;
                let bar = format!(
                    "[{}{}] frame {done}/{total}  t = {:.4} s, {} steps, dt {:.2e} s",
                    "#".repeat(filled),
                    "-".repeat(width - filled),
                    w.time,
                    w.steps,
                    w.last_dt
                );
                last_bar = bar.chars().count();
                err.call_method1("write", (format!("\r{bar}"),))?;
                err.call_method0("flush")?;
            }
        }
        if let Some(err) = &stderr {
            err.call_method1("write", ("\n",))?;
        }
        Ok(reported)
    }

    /// Positions (m), shape (n, 3), a copy in creation order. Assign an (n, 3) float array to move
    /// particles.
    #[getter]
    fn get_position<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<Real>> {
        self.vectors(py, &self.world().particles.x)
    }

    #[setter]
    fn set_position(&mut self, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let rows = self.read_vectors("position", value)?;
        self.scatter(rows, |p| &mut p.x);
        Ok(())
    }

    /// Velocities (m/s), shape (n, 3), a copy in creation order. Assignable like `position`.
    #[getter]
    fn get_velocity<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<Real>> {
        self.vectors(py, &self.world().particles.v)
    }

    #[setter]
    fn set_velocity(&mut self, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let rows = self.read_vectors("velocity", value)?;
        self.scatter(rows, |p| &mut p.v);
        Ok(())
    }

    /// Densities (kg/m³) of the last step, shape (n,), a copy in creation order.
    #[getter]
    fn density<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<Real>> {
        PyArray1::from_vec(py, self.by_id(&self.world().particles.density))
    }

    /// Pressures (Pa) that acted over the last step (DFSPH: both solves together), shape (n,), a
    /// copy in creation order.
    #[getter]
    fn pressure<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<Real>> {
        PyArray1::from_vec(py, self.by_id(&self.world().particles.pressure))
    }

    /// Material index of each particle (into `materials`), shape (n,), int32.
    #[getter]
    fn material<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i32>> {
        let m: Vec<i32> = self
            .by_id(&self.world().particles.material)
            .into_iter()
            .map(i32::from)
            .collect();
        PyArray1::from_vec(py, m)
    }

    /// Particle masses (kg), shape (n,), a copy in creation order.
    #[getter]
    fn mass<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<Real>> {
        PyArray1::from_vec(py, self.by_id(&self.world().particles.mass))
    }

    /// The last step's solver statistics: one entry per solve any method reports ("density",
    /// "divergence", "viscosity", "elasticity", ...: {...}, or None when this scene or this step
    /// has no such solve), one int per count ("contacts": pairs of different bodies the contact
    /// guard held apart), and "compression": float. A solve reports "iterations", "error"
    /// (mean compression as a fraction of rest density; per second for the divergence solve;
    /// the CG's ‖r‖/‖b‖ for the elastic and viscous solves) and "converged".
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = &self.world().stats;
        let d = PyDict::new(py);
        for spec in unisph::methods::reports() {
            d.set_item(spec.key, report_dict(py, &s.solve(spec.key))?)?;
        }
        for spec in unisph::methods::COUNTS {
            d.set_item(spec.key, s.counted(spec.key))?;
        }
        d.set_item("compression", s.compression)?;
        Ok(d)
    }

    /// The rigid bodies' names (their JSON paths, "objects[3]"), in the scene's order; row b of
    /// every body array below is body b.
    #[getter]
    fn body_names(&self) -> Vec<String> {
        self.bodies().map_or_else(Vec::new, |r| {
            r.bodies.iter().map(|b| b.name.clone()).collect()
        })
    }

    /// Centres of mass of the rigid bodies (m), shape (bodies, 3), a copy.
    #[getter]
    fn body_position<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<Real>> {
        self.body_rows(py, |b| b.position.to_array().to_vec())
    }

    /// Orientations of the rigid bodies as unit quaternions (x, y, z, w), shape (bodies, 4).
    #[getter]
    fn body_orientation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<Real>> {
        self.body_rows(py, |b| b.orientation.to_array().to_vec())
    }

    /// Velocities of the rigid bodies' centres (m/s), shape (bodies, 3).
    #[getter]
    fn body_velocity<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<Real>> {
        self.body_rows(py, |b| b.velocity.to_array().to_vec())
    }

    /// Angular velocities of the rigid bodies (rad/s, world frame), shape (bodies, 3).
    #[getter]
    fn body_angular_velocity<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<Real>> {
        self.body_rows(py, |b| b.angular_velocity.to_array().to_vec())
    }

    /// Script a kinematic rigid body (`"kinematic": true` in the scene): its velocity (m/s) and
    /// angular velocity (rad/s) from the next step on. Raises ValueError for a dynamic body, an
    /// index past the last body, or values that are not three finite numbers.
    #[pyo3(signature = (body, velocity, angular_velocity=None))]
    fn set_body_velocity(
        &mut self,
        body: usize,
        velocity: Vec<f64>,
        angular_velocity: Option<Vec<f64>>,
    ) -> PyResult<()> {
        let three = |name: &str, v: &[f64]| -> PyResult<Vec3> {
            if v.len() != 3 {
                return Err(PyValueError::new_err(format!(
                    "{name}: expected 3 numbers, found {}",
                    v.len()
                )));
            }
            Ok(Vec3::new(v[0] as Real, v[1] as Real, v[2] as Real))
        };
        let v = three("velocity", &velocity)?;
        let w = three(
            "angular_velocity",
            &angular_velocity.unwrap_or(vec![0.0; 3]),
        )?;
        let Some(rigid) = self.built.world.stage_mut::<unisph::rigid::RigidBodies>() else {
            return Err(PyValueError::new_err(
                "body: this scene has no rigid bodies",
            ));
        };
        rigid
            .set_kinematic_velocity(body, v, w)
            .map_err(PyValueError::new_err)
    }

    /// The names of the per-particle fields this simulation can give (`field`, `write_frame`):
    /// the particles' own and those of the scene's methods.
    #[getter]
    fn fields(&self) -> Vec<&'static str> {
        self.world().fields().iter().map(|f| f.name).collect()
    }

    /// The values of field `name` as a numpy copy in creation order: shape (n, 3) for a vector,
    /// (n,) otherwise. Raises ValueError naming the fields there are for an unknown name.
    fn field<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
        use unisph::field::FieldValues;
        let w = self.world();
        let known = w.fields().iter().any(|f| f.name == name);
        let values = known.then(|| w.field(name)).flatten().ok_or_else(|| {
            let names: Vec<&str> = w.fields().iter().map(|f| f.name).collect();
            PyValueError::new_err(format!(
                "name: unknown field {name:?}; expected one of {}",
                names.join(", ")
            ))
        })?;
        Ok(match values {
            FieldValues::Vector(v) => self.vectors(py, &v).into_any(),
            FieldValues::Scalar(v) => PyArray1::from_vec(py, self.by_id(&v)).into_any(),
            FieldValues::Integer(v) => PyArray1::from_vec(py, self.by_id(&v)).into_any(),
        })
    }

    /// Write the current state as one frame: `format` "vtu" or "ply" (default: from the file
    /// extension), with `attributes` from `fields` ("velocity", "density", "pressure",
    /// "material", "id" and the methods'; default: all). The file is replaced atomically. Raises ValueError for an unknown format or
    /// attribute, SimulationError if the file cannot be written.
    #[pyo3(signature = (path, format=None, attributes=None))]
    fn write_frame(
        &self,
        path: PathBuf,
        format: Option<String>,
        attributes: Option<Vec<String>>,
    ) -> PyResult<()> {
        let format = match format {
            Some(f) => f,
            None => extension(&path).ok_or_else(|| {
                PyValueError::new_err(format!(
                    "format: {} has no .vtu or .ply extension; pass format=\"vtu\" or \"ply\"",
                    path.display()
                ))
            })?,
        };
        let w = self.world();
        let frame = match attributes {
            None => Frame::all_fields(w),
            Some(names) => Frame::from_world(w, &names).map_err(|e| {
                PyValueError::new_err(format!(
                    "attributes: unknown attribute {:?}; expected some of {}",
                    e.name,
                    e.known.replace('`', "")
                ))
            })?,
        };
        let written = match format.as_str() {
            "vtu" => unisph_io::write_vtu(&path, &frame),
            "ply" => unisph_io::write_ply(&path, &frame),
            other => {
                return Err(PyValueError::new_err(format!(
                    "format: expected \"vtu\" or \"ply\", found {other:?}"
                )))
            }
        };
        written.map_err(|e| SimulationError::new_err(format!("{}: {e}", path.display())))
    }

    /// A PNG image of the particles as they are now (bytes), written to `path` too when given:
    /// each particle a shaded sphere of the particle radius, coloured by `attribute` (a vector
    /// by its length, "material" by material, None: one colour) over its present range, with a
    /// colour bar, the time and the box containers' edges; `size` (width, height) in pixels;
    /// the camera frames the particles unless `camera_position` / `camera_target` (x, y, z in
    /// m) or `fov` (degrees) say otherwise. Raises ValueError for an unknown attribute or a bad
    /// size, SimulationError if the file cannot be written.
    #[pyo3(signature = (path=None, attribute=Some("velocity".to_string()), size=(640, 360), camera_position=None, camera_target=None, fov=None))]
    #[allow(clippy::too_many_arguments)]
    fn render<'py>(
        &self,
        py: Python<'py>,
        path: Option<PathBuf>,
        attribute: Option<String>,
        size: (u32, u32),
        camera_position: Option<[f32; 3]>,
        camera_target: Option<[f32; 3]>,
        fov: Option<f32>,
    ) -> PyResult<Bound<'py, PyBytes>> {
        use unisph_io::render::{
            box_edges, framing_camera, points_of, render_world, to_f32, world_coloring,
        };
        let (w, h) = size;
        if !((16..=8192).contains(&w) && (16..=8192).contains(&h)) {
            return Err(PyValueError::new_err(format!(
                "size: expected (width, height) of 16 to 8192 pixels each, found ({w}, {h})"
            )));
        }
        if let Some(f) = fov.filter(|f| !(*f > 1.0 && *f < 170.0)) {
            return Err(PyValueError::new_err(format!(
                "fov: expected 1 to 170 degrees, found {f}"
            )));
        }
        let world = self.world();
        let coloring = world_coloring(world, attribute.as_deref(), None).map_err(|known| {
            PyValueError::new_err(format!(
                "attribute: unknown attribute {:?}; expected one of {}",
                attribute.unwrap_or_default(),
                known.join(", ")
            ))
        })?;
        let points = points_of(&world.particles.x);
        let radius = to_f32(world.settings.particle_radius);
        let lines: Vec<_> = unisph_scene::box_containers(&self.origin.scene)
            .into_iter()
            .flat_map(|(lo, hi)| box_edges(lo, hi))
            .collect();
        let mut camera = framing_camera(&points, radius, &lines, w as f32 / h as f32);
        if let Some(c) = self.built.config.camera {
            (camera.position, camera.target, camera.fov) = c;
        }
        if let Some(p) = camera_position {
            camera.position = p;
        }
        if let Some(t) = camera_target {
            camera.target = t;
        }
        if let Some(f) = fov {
            camera.fov = f;
        }
        let png = Self::detached(py, &self.pool, || {
            render_world(world, &coloring, &camera, (w, h), &lines).png()
        });
        if let Some(path) = path {
            unisph_io::write_atomic(&path, &png)
                .map_err(|e| SimulationError::new_err(format!("{}: {e}", path.display())))?;
        }
        Ok(PyBytes::new(py, &png))
    }

    /// The image Jupyter and IPython show for a simulation: `render()` at its defaults.
    fn _repr_png_<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        self.render(
            py,
            None,
            Some("velocity".into()),
            (640, 360),
            None,
            None,
            None,
        )
    }

    fn __repr__(&self) -> String {
        let w = self.world();
        format!(
            "<unisph.Simulation {:?}: {} particles, t = {:.4} s, {} steps>",
            self.built.config.name,
            w.particles.len(),
            w.time,
            w.steps
        )
    }
}

fn extension(path: &Path) -> Option<String> {
    let e = path.extension()?.to_str()?.to_ascii_lowercase();
    (e == "vtu" || e == "ply").then_some(e)
}

/// The JSON Schema of scene files (a string), as `unisph schema` prints it.
#[pyfunction]
fn scene_schema() -> String {
    unisph_scene::json_schema()
}

#[pymodule]
fn _unisph(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Simulation>()?;
    m.add("SceneError", m.py().get_type::<SceneError>())?;
    m.add("SimulationError", m.py().get_type::<SimulationError>())?;
    m.add_function(wrap_pyfunction!(scene_schema, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
