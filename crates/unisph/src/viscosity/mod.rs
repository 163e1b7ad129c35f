//! Viscosity and velocity filters. Every viscosity is dynamic (Pa·s) in scenes.
//!
//! The methods of the `viscosity` slot of a material: `standard` and `muller2003` (explicit,
//! `standard.rs`), `weiler2018`, `takahashi2015` and `peer2015` (implicit velocity solves, one
//! file each). XSPH (`xsph.rs`) is a velocity filter every material may ask for.

pub mod peer2015;
pub mod standard;
pub mod takahashi2015;
pub mod weiler2018;
pub mod xsph;

pub use peer2015::Peer2015;
pub use takahashi2015::Takahashi2015;
pub use weiler2018::Weiler2018;

use crate::kernel::Kernel;
use crate::linsolve::CgSettings;
use crate::neighbors::NeighborList;
use crate::params::{Param, Range};
use crate::particles::Particles;
use crate::report::{ErrorKind, ReportSpec, SolveReport};
use crate::stage::{ByMaterial, SlotSpec, StageRun};
use crate::{Real, Vec3};

/// The `viscosity` slot of a material.
pub const SLOT: SlotSpec = SlotSpec {
    key: "viscosity",
    doc: "Viscosity model, picked by `method`. Default none.",
    solid: false,
};

/// The implicit methods' solve, one report for all of them.
pub const REPORT: ReportSpec = ReportSpec {
    key: "viscosity",
    label: "viscosity solve (CG)",
    short: "viscous CG",
    error: ErrorKind::Residual,
};

/// The CG stopping rule every implicit method declares.
pub(crate) const TOLERANCE: Param = Param::real(
    "tolerance",
    "1",
    Range::TOLERANCE,
    "CG stops when the residual is below this fraction of the right-hand side M v*.",
)
.default(1e-3);
pub(crate) const MAX_ITERATIONS: Param =
    Param::count("max_iterations", 100, 1, "Most CG iterations per step.");

/// The particles of the materials a method serves, in particle order, and each particle's index
/// among them (`u32::MAX` for the others).
#[derive(Default, Clone, Debug)]
pub(crate) struct Members {
    pub members: Vec<u32>,
    pub local: Vec<u32>,
}

impl Members {
    /// Collect the particles whose material uses the method of `table`; false if there are none.
    pub fn collect<T: Copy>(&mut self, material: &[u16], table: &ByMaterial<T>) -> bool {
        self.members.clear();
        self.members
            .extend((0..material.len() as u32).filter(|&i| table.uses(material[i as usize])));
        self.local.clear();
        self.local.resize(material.len(), u32::MAX);
        for (l, &i) in self.members.iter().enumerate() {
            self.local[i as usize] = l as u32;
        }
        !self.members.is_empty()
    }

    pub fn len(&self) -> usize {
        self.members.len()
    }

    /// The members as the last step collected them (a reorder maps the state kept per member
    /// through them), for checkpoints.
    pub fn state(
        &mut self,
        s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        s.value("members", &mut self.members)?;
        s.value("local", &mut self.local)?;
        let n = self.members.len();
        let fits = self
            .members
            .iter()
            .all(|&i| self.local.get(i as usize).is_some())
            && self
                .local
                .iter()
                .all(|&l| l == u32::MAX || (l as usize) < n);
        if fits {
            Ok(())
        } else {
            Err(crate::checkpoint::CheckpointError::Mismatch(
                "a method's member list does not fit its particles".into(),
            ))
        }
    }
}

/// A value kept per member (a warm start, a stress: particles of other materials pay nothing for
/// it), which follows the particles through reorders.
#[derive(Clone, Debug)]
pub(crate) struct MemberState<V = Vec3> {
    pub values: Vec<V>,
}

impl<V> Default for MemberState<V> {
    fn default() -> Self {
        Self { values: Vec::new() }
    }
}

impl<V: crate::checkpoint::Value> MemberState<V> {
    /// The values, for checkpoints.
    pub fn state(
        &mut self,
        s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        s.value("values", &mut self.values)
    }
}

impl<V: Copy + Default> MemberState<V> {
    /// After the particles were reordered by `perm` (`p` reordered): the values in the new
    /// member order, and `members` rebuilt for it.
    pub fn permute<T: Copy>(
        &mut self,
        members: &mut Members,
        perm: &[u32],
        p: &Particles,
        table: &ByMaterial<T>,
    ) {
        if self.values.is_empty() || members.local.len() != perm.len() {
            return;
        }
        let old_local = std::mem::take(&mut members.local);
        let old: Vec<V> = std::mem::take(&mut self.values);
        members.collect(&p.material, table);
        self.values = members
            .members
            .iter()
            .map(|&i| old[old_local[perm[i as usize] as usize] as usize])
            .collect();
    }

    /// After the particles with `keep[i]` were kept: the values of the kept members.
    pub fn retain<T: Copy>(
        &mut self,
        members: &mut Members,
        keep: &[bool],
        p: &Particles,
        table: &ByMaterial<T>,
    ) {
        if self.values.is_empty() || members.local.len() != keep.len() {
            return;
        }
        let old = std::mem::take(&mut self.values);
        self.values = (0..keep.len())
            .filter(|&i| keep[i] && members.local[i] != u32::MAX)
            .map(|i| old[members.local[i] as usize])
            .collect();
        members.collect(&p.material, table);
    }

    /// One value per member, the default (zero) for new ones.
    pub fn fit(&mut self, n: usize) {
        self.values.resize(n, V::default());
    }
}

/// The same-material neighbour pairs of `members` as compressed rows: `offsets` (one more than
/// members) and `pairs[offsets[l]..offsets[l + 1]]` = `pair(i, j)` for member l = particle i and
/// each neighbour j of its material, in neighbour-list order. Each row is written by one task
/// into its own slots (no per-pair iterator chains).
pub(crate) fn same_material_pairs<T: Copy + Default + Send + Sync>(
    members: &[u32],
    material: &[u16],
    ff: &NeighborList,
    offsets: &mut Vec<u32>,
    pairs: &mut Vec<T>,
    pair: impl Fn(usize, usize) -> T + Sync,
) {
    use rayon::prelude::*;
    offsets.clear();
    offsets.push(0);
    let mut total = 0u32;
    for &i in members {
        let i = i as usize;
        let mi = material[i];
        total += ff
            .of(i)
            .iter()
            .filter(|&&j| material[j as usize] == mi)
            .count() as u32;
        offsets.push(total);
    }
    pairs.clear();
    crate::parallel::resize_with_headroom(pairs, total as usize, T::default());
    let out = crate::parallel::SharedMut::new(pairs);
    let offsets = &*offsets;
    members
        .par_iter()
        .enumerate()
        .with_min_len(crate::parallel::CHUNK)
        .for_each(|(l, &i)| {
            let i = i as usize;
            let mi = material[i];
            let mut slot = offsets[l] as usize;
            for &j in ff.of(i) {
                let j = j as usize;
                if material[j] == mi {
                    // SAFETY: row l's slots offsets[l]..offsets[l + 1] are written by this task
                    // only, and the filter is the one that counted them.
                    unsafe { out.write(slot, pair(i, j)) };
                    slot += 1;
                }
            }
        });
}

/// One CG stopping rule for the materials of a method: the tightest tolerance and the most
/// iterations any of them asks for (`stop` gives a material's pair).
pub(crate) fn cg_settings<T: Copy>(
    by_material: &ByMaterial<T>,
    stop: impl Fn(&T) -> (Real, u32),
) -> CgSettings {
    let (mut tolerance, mut max_iterations) = (Real::INFINITY, 0);
    for (t, m) in by_material.iter().map(|(_, t)| stop(&t)) {
        tolerance = tolerance.min(t);
        max_iterations = max_iterations.max(m);
    }
    CgSettings {
        tolerance,
        max_iterations,
    }
}

/// An implicit method's solve, timed, its report added to the step's.
pub(crate) fn timed(run: &mut StageRun, solve: impl FnOnce() -> Option<SolveReport>) {
    if let Some(r) = run.profile.time("viscosity (implicit)", solve) {
        run.stats.add(&REPORT, r);
    }
}

/// The constant C of the Morris-type Laplacian a_i = C ν Σ_j V_j (v_ij·x_ij)/(|x_ij|² + 0.01h²)
/// ∇W_ij used by `standard` and `weiler2018`, for kernel `k` at particle spacing `d`.
///
/// In the continuum C = 2(d+2) = 10 in 3D (Monaghan; Weiler et al. 2018). At the usual support
/// h = 2d the sum sees only the nearest layers of particles, and with C = 10 it gives 0.78 of
/// ν∇²u for a shear flow u_x(y) (0.90 at h = 2.5d, 0.95 at 3d and above, where the 0.01h² term
/// costs the rest): a Poiseuille channel at 10 Pa·s flowed like one at 7.8 Pa·s
/// (tests/channel.rs). C is therefore the value that makes the sum exact for u_x = y² over
/// particles in layers of spacing d across the flow, spread evenly along it (a sheared fluid:
/// neighbouring layers slide past each other, so their offsets average out):
///
///   C = 2 / Σ_{m≠0} d ∫∫ (md)² x² (−w′(r))/(r (r² + 0.01h²)) dx dz, r² = x² + (md)² + z².
///
/// It is 12.87 for the cubic spline at h = 2d and tends to 10.4 as h/d grows. On the unsheared
/// lattice (all layers aligned) the sum is 10 % stiffer than this, which a channel flow sees only
/// before its layers have slid a spacing. The viscosity a scene states in Pa·s is then the one
/// its shear flows see.
pub fn laplacian_coefficient<K: Kernel>(k: &K, d: Real) -> Real {
    let h = k.support() as f64;
    let d = d as f64;
    let eps = 0.01 * h * h;
    let layers = (h / d).ceil() as i32;
    // Midpoint rule over the disc of each layer, 32 points per spacing.
    let per = 32;
    let cells = (h / d * per as f64).ceil() as i32;
    let step = d / per as f64;
    let mut sum = 0.0f64;
    for m in (-layers..=layers).filter(|&m| m != 0) {
        let y = m as f64 * d;
        for a in -cells..cells {
            let x = (a as f64 + 0.5) * step;
            for b in -cells..cells {
                let z = (b as f64 + 0.5) * step;
                let r2 = x * x + y * y + z * z;
                if r2 >= h * h {
                    continue;
                }
                let r = r2.sqrt();
                let f = -(k.dw(r as Real) as f64) / (r * (r2 + eps));
                sum += y * y * x * x * f;
            }
        }
    }
    let lambda = sum * step * step * d;
    if lambda > 0.0 {
        (2.0 / lambda) as Real
    } else {
        10.0
    }
}

/// A jittered block of fluid for the implicit methods' unit tests.
#[cfg(test)]
pub(crate) mod testing {
    use crate::boundary::BoundarySet;
    use crate::elasticity::Solids;
    use crate::kernel::{CubicSpline, Kernel, KernelKind};
    use crate::neighbors::{CellGrid, NeighborList};
    use crate::params::{Args, RawValue};
    use crate::particles::Particles;
    use crate::periodic::Periodic;
    use crate::profile::Profile;
    use crate::report::StepStats;
    use crate::stage::{
        Material, MaterialInfo, MaterialMethod, PipelineBuilder, Setup, StageRun, StepContext,
    };
    use crate::{Mat3, Real, Vec3};

    /// A jittered 6³ lattice of fluid (d = 0.1 m, 1000 kg/m³) with a shearing, spinning velocity
    /// field, no walls: one implicit step of `method` with `params` over `dt`. Returns the
    /// particles before, and after with v = v + Δt a.
    pub(crate) fn step(
        method: &MaterialMethod,
        params: &[(&str, f64)],
        dt: Real,
    ) -> (Particles, Particles) {
        let d = 0.1;
        let k = CubicSpline::new(2.0 * d);
        let mut p = Particles::default();
        let mut seed = 7u64;
        let mut jitter = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 33) % 1000) as Real / 1000.0 - 0.5
        };
        for i in 0..6 {
            for j in 0..6 {
                for l in 0..6 {
                    let x = Vec3::new(i as Real, j as Real, l as Real) * d
                        + Vec3::new(jitter(), jitter(), jitter()) * (0.1 * d);
                    let v = Vec3::new(x.y * 2.0, -x.x + 0.3 * x.z, x.y * x.y);
                    p.push(x, v, 1000.0 * d * d * d, 1000.0, 0);
                }
            }
        }
        let grid = CellGrid::build(&p.x, k.support());
        let ff = grid.neighbors(&p.x, k.support(), true);
        for i in 0..p.len() {
            let s: Real = ff
                .of(i)
                .iter()
                .map(|&j| p.rest_volume[j as usize] * k.value(p.x[i] - p.x[j as usize]))
                .sum();
            p.density[i] = 1000.0 * (p.rest_volume[i] * k.w_zero() + s);
        }
        let before = p.clone();
        let fb = NeighborList {
            offsets: vec![0; p.len() + 1],
            indices: vec![],
        };
        let raw: Vec<(String, RawValue)> = params
            .iter()
            .map(|(k, v)| (k.to_string(), RawValue::Number(*v)))
            .collect();
        let args = Args::check(method.spec, &raw).expect("valid parameters");
        let info = MaterialInfo {
            name: "fluid",
            density: 1000.0,
            methods: &[],
        };
        let install = (method.configure)(&args, &info).expect("valid parameters");
        let materials = [Material {
            name: "fluid".into(),
            density: 1000.0,
            xsph: 0.0,
            solid: false,
        }];
        let (b, per, solids) = (BoundarySet::default(), Periodic::none(), Solids::default());
        let setup = Setup {
            kernel: KernelKind::CubicSpline,
            support: k.support(),
            spacing: d,
            gravity: Vec3::ZERO,
            periodic: &per,
            materials: &materials,
        };
        let mut builder = PipelineBuilder::default();
        install(&mut builder, &setup, 0);
        let mut solves = builder.finish().solves;
        let ctx = StepContext {
            kernel: KernelKind::CubicSpline,
            support: k.support(),
            spacing: d,
            gravity: Vec3::ZERO,
            periodic: &per,
            neighbors: &ff,
            boundary: &b,
            boundary_neighbors: &fb,
            solids: &solids,
            materials: &materials,
            dt,
            time: 0.0,
        };
        let (mut profile, mut stats) = (Profile::default(), StepStats::default());
        let mut run = StageRun {
            profile: &mut profile,
            stats: &mut stats,
        };
        for s in &mut solves {
            s.solve(&ctx, &mut p, &mut run);
        }
        let report = stats.solve("viscosity").expect("an implicit material");
        assert!(report.converged, "{report:?}");
        let mut after = p.clone();
        for i in 0..after.len() {
            after.v[i] = before.v[i] + p.a[i] * dt;
        }
        (before, after)
    }

    /// Linear momentum, angular momentum about the origin, kinetic energy.
    pub(crate) fn momenta(p: &Particles) -> (Vec3, Vec3, Real) {
        let mut lin = Vec3::ZERO;
        let mut ang = Vec3::ZERO;
        let mut kin = 0.0;
        for i in 0..p.len() {
            lin += p.v[i] * p.mass[i];
            ang += p.x[i].cross(p.v[i]) * p.mass[i];
            kin += 0.5 * p.mass[i] * p.v[i].length_squared();
        }
        (lin, ang, kin)
    }

    /// Mean squared deviation of the velocities from their least-squares rigid motion.
    pub(crate) fn non_rigid(p: &Particles) -> Real {
        let n = p.len() as Real;
        let c = p.x.iter().copied().sum::<Vec3>() / n;
        let vmean = p.v.iter().copied().sum::<Vec3>() / n;
        let (mut inertia, mut moment) = (Mat3::ZERO, Vec3::ZERO);
        for i in 0..p.len() {
            let r = p.x[i] - c;
            inertia += Mat3::from_diagonal(Vec3::splat(r.length_squared()))
                - crate::elasticity::outer(r, r);
            moment += r.cross(p.v[i] - vmean);
        }
        let omega = inertia.inverse() * moment;
        (0..p.len())
            .map(|i| (p.v[i] - vmean - omega.cross(p.x[i] - c)).length_squared())
            .sum::<Real>()
            / n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::{CubicSpline, Kernel};

    #[test]
    fn the_lattice_coefficient_tends_to_the_continuum_one() {
        // Continuum: Λ = ∫ x² y² (−w')/(r (r² + ε)) dV = (4π/15) ∫₀ʰ r⁵ (−w')/(r² + ε) dr and
        // C = 2/Λ (10 without ε). At h = 8d the layered sum is within 1 % of it.
        let d = 0.01;
        let k = CubicSpline::new(8.0 * d);
        let (h, eps) = (k.support() as f64, 0.01 * (k.support() as f64).powi(2));
        let n = 20_000;
        let lambda: f64 = (0..n)
            .map(|s| {
                let r = (s as f64 + 0.5) * h / n as f64;
                r.powi(5) * -(k.dw(r as Real) as f64) / (r * r + eps) * h / n as f64
            })
            .sum::<f64>()
            * 4.0
            * std::f64::consts::PI
            / 15.0;
        let continuum = 2.0 / lambda;
        let c = laplacian_coefficient(&k, d) as f64;
        assert!(
            (c / continuum - 1.0).abs() < 0.01,
            "C = {c}, continuum {continuum}"
        );
        assert!(
            continuum > 10.0 && continuum < 10.6,
            "continuum {continuum}"
        );
        // At the usual h = 2d the sum sees only the nearest layers and C is a quarter larger.
        let c2 = laplacian_coefficient(&CubicSpline::new(2.0 * d), d);
        assert!(c2 > 12.0 && c2 < 13.5, "C(h = 2d) = {c2}");
    }
}
