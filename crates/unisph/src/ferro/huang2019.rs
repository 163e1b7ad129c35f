//! Huang, Hädrich & Michels 2019, "On the accurate large-scale simulation of ferrofluids"
//! (METHODS.md §12): a magnetisable fluid, linear or saturating, in an applied field, as an
//! explicit force.
//!
//! Every step, at the positions the step starts from:
//! 1. the applied field H_ext(x_i, t) = s(t) [H₀ + H_dip(x_i − x_m)], with a uniform H₀, a point
//!    magnet of moment μ at x_m, H_dip(r) = (3 r̂ (r̂·μ) − μ)/(4π r³), and the ramp
//!    s(t) = min(t/t_ramp, 1);
//! 2. the moments m_i of the magnetic particles (the module [`super`]: CG on
//!    m/Γ − K m = H_ext, warm-started from the last step's moments), the smooth magnets of
//!    smoothing length h̃ = d and volume V_i = m_i/ρ₀. With a saturation magnetisation M_s the
//!    material follows Langevin's law M = M_s L(3χ|H|/M_s) (L(ξ) = coth ξ − 1/ξ, slope χ at
//!    H = 0), solved with the secant susceptibility χ_i = M_s L(ξ_i)/|H_i| of the field H_i
//!    the particle had in the last step: one linear solve per step, and at a steady field its
//!    fixed point is the Langevin magnetisation;
//! 3. the force F_i = μ₀ (m_i·∇) H_ext(x_i) + Σ_j T(x_i − x_j; m_j) m_i ([`super::kelvin`]), the
//!    first term from the magnet (a uniform field pulls on nothing), the second between the
//!    particles, both sums by the octree ([`super::tree`]) or directly; a_i += F_i/m_i.
//!
//! In a periodic domain the sums also run over `periodic_images` copies of the domain on each
//! side along each periodic axis, as sources: the dipole sum over a periodic layer converges only
//! as 1/distance, so the copies stand for the layer's far parts (a point magnet, which would need
//! images of its own, is refused there). A scene whose fields are all zero skips the stage: its
//! particles move as if the block were absent.

use glam::DVec3;
use rayon::prelude::*;

use super::kelvin::MU0;
use super::{tree, Magnetisation, Settings, Sums};
use crate::field::{FieldKind, FieldSpec, FieldValues};
use crate::params::{Args, MethodSpec, Param, ParamError, Range};
use crate::particles::Particles;
use crate::periodic::Periodic;
use crate::report::{ErrorKind, ReportSpec, SolveReport};
use crate::stage::{
    ByMaterial, Force, Install, MaterialInfo, MaterialMethod, Refusal, SlotSpec, Stage, StageRun,
    StepContext,
};
use crate::{Real, Vec3};

/// The `magnetic` slot of a material.
pub const SLOT: SlotSpec = SlotSpec {
    key: "magnetic",
    doc: "Makes the material magnetic: a magnetisable fluid (a ferrofluid), linear or saturating, in an applied field, picked by `method`. Default none.",
    solid: false,
};

pub const SPEC: MethodSpec = MethodSpec {
    name: "huang2019",
    doc: "Huang, Hädrich & Michels 2019: each particle a smooth magnet, the moments solved by CG every step, the Kelvin force between them and from the applied field; sums by an octree.",
    params: &[
        Param::real(
            "susceptibility",
            "1",
            Range::POSITIVE,
            "Magnetic susceptibility χ of the linear material, M = χ H (ferrofluids 0.5–3).",
        )
        .noun("a susceptibility"),
        Param::vector(
            "applied_field",
            "A/m",
            "Uniform applied field H₀ (B₀/μ₀; 10 mT is 7958 A/m).",
        )
        .default_vector([0.0; 3]),
        Param::vector(
            "magnet_moment",
            "A·m²",
            "Moment of a point magnet (a dipole) added to the uniform field; 0 = none. A 1 cm NdFeB cube is about 1 A·m².",
        )
        .default_vector([0.0; 3]),
        Param::vector(
            "magnet_position",
            "m",
            "Where the point magnet is; outside the fluid, at least two particle spacings from it.",
        )
        .default_vector([0.0; 3]),
        Param::real(
            "saturation",
            "A/m",
            Range::NON_NEGATIVE,
            "Saturation magnetisation M_s: M = M_s L(3χ|H|/M_s) (Langevin), which levels off at M_s where a linear material would grow on (ferrofluids 10–50 kA/m); 0 = linear, M = χ H.",
        )
        .default(0.0),
        Param::real(
            "ramp_time",
            "s",
            Range::NON_NEGATIVE,
            "The applied fields grow linearly from zero to full strength over this time; 0 = on at once.",
        )
        .default(0.0),
        Param::real(
            "opening",
            "1",
            Range::closed(0.0, 1.0),
            "Opening parameter θ of the octree (smaller is more accurate and slower; 0.6 gives about 0.1 % in the field, 0.4 % in the force); 0 = the direct O(N²) sums.",
        )
        .default(tree::DEFAULT_OPENING),
        Param::real(
            "tolerance",
            "1",
            Range::TOLERANCE,
            "The magnetisation CG stops at this residual relative to |H_ext|.",
        )
        .default(1e-4),
        Param::count(
            "max_iterations",
            100,
            1,
            "Most CG iterations of the magnetisation solve per step.",
        ),
        Param::count(
            "periodic_images",
            2,
            1,
            "In a periodic domain, copies of the domain summed on each side along each periodic axis.",
        ),
    ],
};

/// The magnetisation of each particle.
pub const MAGNETISATION: FieldSpec = FieldSpec {
    name: "magnetisation",
    unit: "A/m",
    doc: "Magnetisation M_i = m_i/V_i of the magnetic particles (zero for the others).",
    kind: FieldKind::Vector,
    ply_prefix: "M",
};

/// The field strength at each particle.
pub const FIELD: FieldSpec = FieldSpec {
    name: "magnetic_field",
    unit: "A/m",
    doc: "Magnetic field strength H at each particle (applied and induced, B/μ₀ − M); zero where no solve ran.",
    kind: FieldKind::Vector,
    ply_prefix: "H",
};

pub const SOLVE: ReportSpec = ReportSpec {
    key: "magnetisation",
    label: "magnetisation solve",
    short: "M",
    error: ErrorKind::Residual,
};

/// The registration of Huang 2019.
pub const METHOD: MaterialMethod = MaterialMethod {
    slot: &SLOT,
    spec: &SPEC,
    reports: &[SOLVE],
    fields: &[MAGNETISATION, FIELD],
    configure,
};

/// One material's magnetism and the fields applied to it.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Coefficients {
    chi: f64,
    saturation: f64,
    uniform: DVec3,
    magnet: DVec3,
    at: DVec3,
    ramp: f64,
}

impl Coefficients {
    /// s(t), the ramp.
    fn strength(&self, t: f64) -> f64 {
        if self.ramp > 0.0 {
            (t / self.ramp).min(1.0)
        } else {
            1.0
        }
    }

    /// The secant susceptibility |M|/|H| at a field of strength `h` (A/m): χ for a linear
    /// material, 3χ L(ξ)/ξ with ξ = 3χ h/M_s for a Langevin one.
    fn secant(&self, h: f64) -> f64 {
        if self.saturation <= 0.0 {
            return self.chi;
        }
        self.chi * 3.0 * langevin_over(3.0 * self.chi * h / self.saturation)
    }

    fn has_field(&self) -> bool {
        self.uniform != DVec3::ZERO || self.magnet != DVec3::ZERO
    }

    /// H_ext(x) at full strength (A/m).
    fn applied(&self, x: DVec3) -> DVec3 {
        self.uniform + dipole_field(x - self.at, self.magnet)
    }
}

/// L(ξ)/ξ = (coth ξ − 1/ξ)/ξ, by its series 1/3 − ξ²/45 near 0 where the difference cancels.
fn langevin_over(xi: f64) -> f64 {
    let xi = xi.abs();
    if xi < 1e-2 {
        1.0 / 3.0 - xi * xi / 45.0
    } else {
        (1.0 / xi.tanh() - 1.0 / xi) / xi
    }
}

/// H_dip(r) = (3 r̂ (r̂·μ) − μ)/(4π r³) of a point magnet of moment μ (A/m).
pub fn dipole_field(r: DVec3, mu: DVec3) -> DVec3 {
    let len2 = r.length_squared();
    if mu == DVec3::ZERO || len2 == 0.0 {
        return DVec3::ZERO;
    }
    let len = len2.sqrt();
    let u = r / len;
    (u * (3.0 * u.dot(mu)) - mu) / (4.0 * std::f64::consts::PI * len2 * len)
}

/// (t·∇) H_dip(r) = 3/(4π r⁴) [(μ·r̂) t + (t·r̂) μ + (μ·t) r̂ − 5 (μ·r̂)(t·r̂) r̂] (A/m²): the
/// applied force on a moment t is μ₀ times this.
pub fn dipole_gradient(r: DVec3, mu: DVec3, t: DVec3) -> DVec3 {
    let len2 = r.length_squared();
    if mu == DVec3::ZERO || len2 == 0.0 {
        return DVec3::ZERO;
    }
    let u = r / len2.sqrt();
    let (mu_r, t_r) = (mu.dot(u), t.dot(u));
    (t * mu_r + mu * t_r + u * (mu.dot(t) - 5.0 * mu_r * t_r))
        * (3.0 / (4.0 * std::f64::consts::PI * len2 * len2))
}

fn configure(a: &Args, _: &MaterialInfo) -> Result<Install, ParamError> {
    let v = |key: &str| DVec3::from_array(a.vector(key));
    let coef = Coefficients {
        chi: a.real("susceptibility"),
        saturation: a.real("saturation"),
        uniform: v("applied_field"),
        magnet: v("magnet_moment"),
        at: v("magnet_position"),
        ramp: a.real("ramp_time"),
    };
    let (opening, tolerance, max_iterations, images) = (
        a.real("opening"),
        a.real("tolerance"),
        a.count("max_iterations"),
        a.count("periodic_images"),
    );
    Ok(Box::new(move |b, setup, index| {
        let stage = b.force(|| Magnetism {
            opening,
            tolerance,
            max_iterations,
            images,
            periodic: *setup.periodic,
            ..Default::default()
        });
        stage.by_material.set(index, setup.materials.len(), coef);
        // One solve for every magnetic material: the most accurate settings any asks for.
        stage.opening = stage.opening.min(opening);
        stage.tolerance = stage.tolerance.min(tolerance);
        stage.max_iterations = stage.max_iterations.max(max_iterations);
        stage.images = stage.images.max(images);
    }))
}

/// The magnetic fluids of a world.
#[derive(Default)]
pub struct Magnetism {
    by_material: ByMaterial<Coefficients>,
    opening: f64,
    tolerance: f64,
    max_iterations: u32,
    images: u32,
    periodic: Periodic,
    /// m_i of the last solve per particle (A·m²): the next solve's warm start.
    moment: Vec<DVec3>,
    /// M_i and H_i of the last solve per particle, for the frames.
    magnetisation: Vec<Vec3>,
    field: Vec<Vec3>,
}

fn real3(v: DVec3) -> Vec3 {
    Vec3::new(v.x as Real, v.y as Real, v.z as Real)
}

fn dvec(v: Vec3) -> DVec3 {
    DVec3::new(v.x as f64, v.y as f64, v.z as f64)
}

impl Stage for Magnetism {
    fn name(&self) -> &'static str {
        "magnetism"
    }

    fn state(
        &mut self,
        s: &mut crate::checkpoint::State,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        s.value("moment", &mut self.moment)?;
        // The next step's secant susceptibilities come from these.
        s.value("field", &mut self.field)
    }

    fn permute(&mut self, perm: &[u32], _: &Particles) {
        for v in [&mut self.magnetisation, &mut self.field] {
            if v.len() == perm.len() {
                crate::neighbors::permute(v, perm);
            }
        }
        if self.moment.len() == perm.len() {
            crate::neighbors::permute(&mut self.moment, perm);
        }
    }

    fn retain(&mut self, keep: &[bool], _: &Particles) {
        fn keep_of<T>(v: &mut Vec<T>, keep: &[bool]) {
            if v.len() == keep.len() {
                let mut flags = keep.iter();
                v.retain(|_| *flags.next().unwrap_or(&false));
            }
        }
        keep_of(&mut self.moment, keep);
        keep_of(&mut self.magnetisation, keep);
        keep_of(&mut self.field, keep);
    }

    fn check(&self, p: &Particles, spacing: Real) -> Result<(), Refusal> {
        let refuse = |m: u16, key: Option<&str>, message: String| Refusal {
            material: m,
            slot: SLOT.key,
            error: match key {
                Some(k) => ParamError::at(k, message),
                None => ParamError::block(message),
            },
        };
        if let Some((m, _)) = self
            .by_material
            .iter()
            .find(|(_, c)| self.periodic.any() && c.magnet != DVec3::ZERO)
        {
            return Err(refuse(
                m,
                Some("magnet_moment"),
                "expected no point magnet in a periodic domain (it would need periodic images of its own): use applied_field, or remove simulation.periodic".into(),
            ));
        }
        // A point magnet within the support 2h̃ = 2d of a magnetic particle: its field there is
        // not the field of a magnet outside the fluid, and at the magnet it is infinite.
        let reach = 2.0 * spacing as f64;
        for (m, c) in self.by_material.iter() {
            if c.magnet == DVec3::ZERO {
                continue;
            }
            let closest = (0..p.len())
                .filter(|&i| self.by_material.uses(p.material[i]))
                .map(|i| (dvec(p.x[i]) - c.at).length())
                .fold(f64::INFINITY, f64::min);
            if let Some(i) = (0..p.len()).find(|&i| {
                self.by_material.uses(p.material[i])
                    && !dipole_field(dvec(p.x[i]) - c.at, c.magnet).is_finite()
            }) {
                return Err(refuse(
                    m,
                    Some("magnet_moment"),
                    format!(
                        "expected a moment whose field is finite at the fluid; it overflows at particle {i}"
                    ),
                ));
            }
            if closest < reach {
                return Err(refuse(
                    m,
                    Some("magnet_position"),
                    format!(
                        "expected a point outside the magnetic fluid, at least two particle spacings ({reach} m) from it; the closest particle is {closest:.3e} m away"
                    ),
                ));
            }
        }
        Ok(())
    }

    fn estimated_bytes(&self, p: &Particles, _: &crate::stage::Sizes) -> usize {
        // Kept: m (24 B), M and H (2 × 12 B) per particle. While a step solves, per magnetic
        // particle: position, volume, χ, H_ext, warm start, the CG's seven vectors and two
        // diagonals, the forces (about 250 B); per source (the particle and each periodic
        // copy): its position twice, its moment and its share of the octree's nodes (about
        // 150 B).
        let members = self.by_material.members(&p.material);
        let copies: usize = (0..3)
            .map(|a| {
                if self.periodic.is_periodic(a) {
                    2 * self.images as usize + 1
                } else {
                    1
                }
            })
            .product();
        p.len() * 48 + members * (250 + 150 * copies)
    }

    fn reports(&self) -> &'static [ReportSpec] {
        &[SOLVE]
    }

    fn fields(&self) -> &'static [FieldSpec] {
        &[MAGNETISATION, FIELD]
    }

    fn field(&self, name: &str, p: &Particles) -> Option<FieldValues> {
        let of = |v: &Vec<Vec3>| {
            let mut v = v.clone();
            v.resize(p.len(), Vec3::ZERO);
            FieldValues::Vector(v)
        };
        match name {
            n if n == MAGNETISATION.name => Some(of(&self.magnetisation)),
            n if n == FIELD.name => Some(of(&self.field)),
            _ => None,
        }
    }
}

impl Force for Magnetism {
    fn accelerate(&mut self, ctx: &StepContext, p: &mut Particles, run: &mut StageRun) {
        let t = ctx.time;
        let active = self
            .by_material
            .iter()
            .any(|(_, c)| c.has_field() && c.strength(t) > 0.0);
        if !active {
            return;
        }
        let of = |i: usize| self.by_material.get(p.material[i]);
        let members: Vec<usize> = (0..p.len()).filter(|&i| of(i).is_some()).collect();
        let x: Vec<DVec3> = members.iter().map(|&i| dvec(p.x[i])).collect();
        let volume: Vec<f64> = members.iter().map(|&i| p.rest_volume[i] as f64).collect();
        let applied: Vec<DVec3> = members
            .par_iter()
            .zip(&x)
            .map(|(&i, &xi)| of(i).map_or(DVec3::ZERO, |c| c.applied(xi) * c.strength(t)))
            .collect();
        // The field each particle had in the last step, or at the first the applied one.
        let fresh = self.field.len() == p.len();
        let chi: Vec<f64> = members
            .iter()
            .zip(&applied)
            .map(|(&i, h)| {
                let h = if fresh { dvec(self.field[i]) } else { *h };
                of(i).map_or(0.0, |c| c.secant(h.length()))
            })
            .collect();
        let warm: Option<Vec<DVec3>> = (self.moment.len() == p.len())
            .then(|| members.iter().map(|&i| self.moment[i]).collect());
        let ht = ctx.spacing as f64;
        let sources = self.with_images(&x);
        let tree = (self.opening > 0.0).then(|| {
            run.profile.time("non-pressure forces/magnetism/tree", || {
                tree::Tree::new(&sources, ht)
            })
        });
        let n = x.len();
        let sums = match &tree {
            Some(t) => Sums::Tree(t, self.opening, n),
            None => Sums::Direct(&sources, n),
        };
        let settings = Settings {
            smoothing: ht,
            tolerance: self.tolerance,
            max_iterations: self.max_iterations,
            opening: None,
        };
        let mag: Magnetisation = run
            .profile
            .time("non-pressure forces/magnetism/magnetisation solve", || {
                super::solve(&sums, &volume, &chi, &applied, warm.as_deref(), settings)
            });
        run.stats.add(
            &SOLVE,
            SolveReport {
                iterations: mag.iterations,
                error: mag.residual as Real,
                converged: mag.residual <= self.tolerance,
            },
        );
        let forces = run
            .profile
            .time("non-pressure forces/magnetism/Kelvin force", || {
                let mut f = sums.forces(&mag.moment, ht);
                f.par_iter_mut()
                    .zip(&members)
                    .zip(&x)
                    .zip(&mag.moment)
                    .for_each(|(((f, &i), &xi), &mi)| {
                        if let Some(c) = of(i) {
                            *f += dipole_gradient(xi - c.at, c.magnet, mi) * (MU0 * c.strength(t));
                        }
                    });
                f
            });
        let h = mag.field(&volume);
        self.moment.clear();
        self.moment.resize(p.len(), DVec3::ZERO);
        self.magnetisation.clear();
        self.magnetisation.resize(p.len(), Vec3::ZERO);
        self.field.clear();
        self.field.resize(p.len(), Vec3::ZERO);
        for (k, &i) in members.iter().enumerate() {
            self.moment[i] = mag.moment[k];
            self.magnetisation[i] = real3(mag.moment[k] / volume[k]);
            self.field[i] = real3(h[k]);
            p.a[i] += real3(forces[k] / p.mass[i] as f64);
        }
    }
}

impl Magnetism {
    /// `x` followed by its copies shifted by whole periods, up to `images` on each side along
    /// each periodic axis (copy after copy).
    fn with_images(&self, x: &[DVec3]) -> Vec<DVec3> {
        let per = &self.periodic;
        let k = self.images as i32;
        let range = |a: usize| if per.is_periodic(a) { -k..=k } else { 0..=0 };
        let period = DVec3::new(
            per.length(0) as f64,
            per.length(1) as f64,
            per.length(2) as f64,
        );
        let mut shifts = vec![DVec3::ZERO];
        for i in range(0) {
            for j in range(1) {
                for l in range(2) {
                    if (i, j, l) != (0, 0, 0) {
                        shifts.push(DVec3::new(i as f64, j as f64, l as f64) * period);
                    }
                }
            }
        }
        shifts
            .iter()
            .flat_map(|&s| x.iter().map(move |&p| p + s))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // The applied force of a point magnet on a moment t is the far-field Kelvin force of two
    // point dipoles (kelvin.rs's tables beyond 4h̃), and (t·∇)H_dip is the directional
    // derivative of dipole_field, by central differences.
    #[test]
    fn the_magnets_gradient_is_its_fields_derivative_and_the_dipole_force() {
        let mu = DVec3::new(0.3, -0.2, 1.1);
        let t = DVec3::new(-0.5, 0.7, 0.2);
        for r in [
            DVec3::new(0.05, 0.02, -0.03),
            DVec3::new(-0.01, 0.2, 0.07),
            DVec3::new(0.0, 0.0, 0.1),
        ] {
            let grad = dipole_gradient(r, mu, t);
            let eps = 1e-6 * r.length();
            let numeric =
                (dipole_field(r + t * eps, mu) - dipole_field(r - t * eps, mu)) / (2.0 * eps);
            assert!(
                (grad - numeric).length() < 1e-6 * grad.length(),
                "{grad} against {numeric}"
            );
            // Beyond 4h̃ the smooth magnets' pair force is the point dipoles' (h̃ = |r|/5).
            let pair = super::super::kelvin::pair_force(r, mu, t, r.length() / 5.0);
            let applied = grad * MU0;
            assert!(
                (pair - applied).length() < 1e-3 * applied.length(),
                "{pair} against {applied}"
            );
        }
    }
}
