//! Small-strain von Mises (J2) plasticity with linear isotropic hardening inside the Peer 2018
//! corotated solve (METHODS.md §9.2).
//!
//! Per solid s and step, at the positions x^t, before the implicit solve:
//! - the corotated strain in the material frame, ε^mat = sym(Rᵀ F) − I (Peer's F = F̂ Rᵀ is a
//!   world-frame quantity; rotating it back makes the plastic strain ride with the body, so a
//!   bent bar that spins keeps its bend);
//! - the radial return on its deviator: e = dev(ε^mat − ε_p), s = 2G e, the yield radius
//!   r = √(2/3) (σ_Y + H ᾱ); past it, Δγ = (‖s‖ − r)/(2G + 2H/3) (exact for linear hardening),
//!   ε_p += Δγ s/‖s‖ (trace-free: the flow keeps the volume, which the pressure solve holds) and
//!   ᾱ += √(2/3) Δγ;
//! - the plastic stress 2G R ε_p Rᵀ taken off the explicit stress, a constant term of the
//!   implicit system's right-hand side: its matrix and preconditioner are unchanged.
//!
//! A flow rate ν (1/s) makes the flow rate-dependent: each step takes min(1, ν Δt) of the return.
//!
//! Large flow (dough, clay) leaves the range of the small-strain measure: when ‖ε_p‖ passes the
//! material's reset strain, the body's current shape becomes its rest shape (`ElasticSolids`
//! asks the world through `Stage::reshape`), and the plastic strain becomes minus the elastic
//! strain there, so the body keeps its stress (METHODS.md §9.2).
//!
//! The pressure solve reads a solid's compression from the SPH density, and a lattice deformed
//! at constant volume does not keep its SPH density (cubic spline, h = 2d): stretched 10 % along
//! one axis it reads 0.12 % denser, 25 % 1.4 %; squashed to 0.59 of its height 4.7 %, to half
//! 11 %. An elastic solid springs back from such strains; a plastic one keeps them, and the
//! pressure solve would read the excess as compression and push the body back towards its
//! cubic lattice through the yield surface: the example dough ball, splatted to 0.62 of its
//! height, rose back to 0.80 within half a second, yielding all the while (0.56 with the
//! correction). So this stage takes off each
//! particle's density the excess its plastic shape explains, the kernel sum of the lattice it
//! was sampled on deformed by its isochoric plastic deformation, over the same sum at rest
//! (`lattice_density`). A compression still shows in full.

use rayon::prelude::*;

pub(crate) use super::algebra::norm;
use super::algebra::{deviator, trace};
use super::{ElasticSolids, Group, Solids, SLOT as ELASTICITY};
use crate::field::{FieldKind, FieldSpec};
use crate::kernel::Kernel;
use crate::parallel::CHUNK;
use crate::params::{Args, MethodSpec, Param, ParamError, Range};
use crate::particles::Particles;
use crate::stage::{Install, MaterialInfo, MaterialMethod, SlotSpec};
use crate::{Mat3, Mat3A, Quat, Real, Vec3};

/// The `plasticity` slot of a material.
pub const SLOT: SlotSpec = SlotSpec {
    key: "plasticity",
    doc: "Makes an elastic material plastic: past its yield stress it flows and keeps a permanent set. Needs `elasticity` of method `peer2018`. Default none (elastic).",
    solid: false,
};

pub const SPEC: MethodSpec = MethodSpec {
    name: "von_mises",
    doc: "Small-strain von Mises (J2) plasticity with linear isotropic hardening inside the Peer 2018 solve (METHODS.md §9.2): a radial return on the deviatoric strain, volume-preserving flow, the plastic strain kept in each particle's material frame. The elasticity's zero-energy springs stay elastic and hold a plastic hinge up (at α = 0.1 a beam that should collapse stalls at twice its elastic sag): keep `zero_energy_stiffness` at 0.02 or below for plastic materials.",
    params: &[
        Param::real(
            "yield_stress",
            "Pa",
            Range::POSITIVE,
            "Uniaxial yield stress σ_Y. Clay and dough 1e2–1e4, soft metals at animation scale 1e4–1e6; σ_Y/E is typically 0.005–0.05.",
        )
        .noun("a yield stress"),
        Param::real(
            "hardening",
            "Pa",
            Range::NON_NEGATIVE,
            "Linear hardening modulus H: the yield stress grows by H per unit of equivalent plastic strain, so past yield a bar stiffens with E H/(E + H). 0 = perfect plasticity; up to about E/10.",
        )
        .default(0.0)
        .noun("a hardening modulus"),
        Param::real(
            "flow_rate",
            "1/s",
            Range::POSITIVE,
            "Rate of plastic flow ν: each step takes the fraction min(1, ν Δt) of the return to the yield surface, so the material creeps at about ν. Left out: rate-independent, the whole return each step.",
        )
        .derived()
        .noun("a flow rate"),
        Param::real(
            "reset_strain",
            "1",
            Range::POSITIVE,
            "When a particle's plastic strain ‖ε_p‖ passes it, its body takes its current shape as its new rest shape (keeping its stress), so that large flow (dough, clay) stays within the small-strain measure. Not more often than every 10 steps.",
        )
        .default(0.2)
        .noun("a strain"),
    ],
};

/// The fields of a plastic material's particles (zero elsewhere).
pub const FIELDS: &[FieldSpec] = &[
    FieldSpec {
        name: "plastic_strain",
        unit: "1",
        doc: "Equivalent plastic strain ᾱ, the accumulated √(2/3)‖Δε_p‖ of von Mises plasticity (0 for other materials).",
        kind: FieldKind::Scalar,
        ply_prefix: "",
    },
    FieldSpec {
        name: "yielded",
        unit: "1",
        doc: "1 where the particle flowed plastically in the last step, 0 elsewhere.",
        kind: FieldKind::Integer,
        ply_prefix: "",
    },
    FieldSpec {
        name: "von_mises_stress",
        unit: "Pa",
        doc: "Von Mises equivalent stress √(3/2)‖dev σ‖ of a plastic material's elastic stress after the last step's return (at most its yield stress); 0 for other materials.",
        kind: FieldKind::Scalar,
        ply_prefix: "",
    },
];

/// The registration of von Mises plasticity.
pub const METHOD: MaterialMethod = MaterialMethod {
    slot: &SLOT,
    spec: &SPEC,
    reports: &[],
    fields: FIELDS,
    configure,
};

/// The parameters of von Mises plasticity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VonMises {
    /// Uniaxial yield stress σ_Y (Pa), > 0.
    pub yield_stress: Real,
    /// Linear hardening modulus H (Pa), ≥ 0.
    pub hardening: Real,
    /// Flow rate ν (1/s); None: rate-independent.
    pub flow_rate: Option<Real>,
    /// ‖ε_p‖ past which a body's rest state is rebuilt from its current shape.
    pub reset_strain: Real,
}

fn configure(a: &Args, info: &MaterialInfo) -> Result<Install, ParamError> {
    let elasticity = info
        .methods
        .iter()
        .find(|(slot, _)| *slot == ELASTICITY.key)
        .map(|m| m.1);
    if elasticity != Some(super::peer2018::SPEC.name) {
        let found = match elasticity {
            Some(m) => format!("its elasticity is \"{m}\""),
            None => "it has no `elasticity`".into(),
        };
        return Err(ParamError::block(format!(
            "plasticity of material \"{}\" needs `elasticity` with method \"{}\" in the same material, but {found}",
            info.name,
            super::peer2018::SPEC.name
        )));
    }
    let rule = VonMises {
        yield_stress: a.real("yield_stress") as Real,
        hardening: a.real("hardening") as Real,
        flow_rate: a.optional("flow_rate").map(|v| v as Real),
        reset_strain: a.real("reset_strain") as Real,
    };
    Ok(Box::new(move |b, setup, index| {
        b.solve(ElasticSolids::default)
            .set_plasticity(index, setup.materials.len(), rule);
    }))
}

/// The plastic state of one solid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// Plastic strain ε_p in the solid's material frame (symmetric; trace-free but for what a
    /// rebuilt rest state carries over).
    pub strain: Mat3,
    /// Elastic strain ε − ε_p after the last return, in world axes (the material frame of a
    /// rest state rebuilt at those positions).
    pub elastic: Mat3,
    /// Equivalent plastic strain ᾱ ≥ 0, the hardening variable.
    pub equivalent: Real,
    /// Von Mises stress √(3/2)‖2G dev(ε − ε_p)‖ after the last return (Pa).
    pub stress: Real,
    /// Whether it flowed in the last step.
    pub yielding: bool,
    /// The deformation from its first rest state to its present one (the identity until a rest
    /// state is rebuilt), the isochoric plastic deformation its sampling excess was last taken
    /// at, and that excess (`lattice_density`).
    pub carried: Mat3,
    pub sampled: Mat3,
    pub excess: Real,
}

crate::record_value!(
    Point,
    "von Mises point",
    strain: Mat3,
    elastic: Mat3,
    equivalent: Real,
    stress: Real,
    yielding: bool,
    carried: Mat3,
    sampled: Mat3,
    excess: Real,
);

impl Default for Point {
    fn default() -> Self {
        Self {
            strain: Mat3::ZERO,
            elastic: Mat3::ZERO,
            equivalent: 0.0,
            stress: 0.0,
            yielding: false,
            carried: Mat3::IDENTITY,
            sampled: Mat3::IDENTITY,
            excess: 0.0,
        }
    }
}

const SQRT_2_3: Real = 0.816_496_6;

impl Point {
    /// The rest state it belongs to was rebuilt at the positions of its last return, where its
    /// deformation gradient from the old one was `f`: the plastic strain on the new one is minus
    /// the elastic strain there, so it keeps its stress.
    pub(crate) fn rest_rebuilt(&mut self, f: Mat3) {
        self.strain = -self.elastic;
        self.carried = f * self.carried;
    }
}

impl VonMises {
    /// The radial return of `point` at the total strain `strain` (material frame, symmetric)
    /// under shear modulus `g` over a step `dt`: updates its plastic strain and hardening.
    pub fn return_map(&self, g: Real, strain: Mat3, point: &mut Point, dt: Real) {
        let trial = deviator(strain - point.strain) * (2.0 * g);
        let size = norm(trial);
        let radius = SQRT_2_3 * (self.yield_stress + self.hardening * point.equivalent);
        let excess = size - radius;
        point.yielding = excess > 0.0;
        if !point.yielding {
            point.stress = size / SQRT_2_3;
            return;
        }
        let fraction = self.flow_rate.map_or(1.0, |nu| (nu * dt).min(1.0));
        let flow = fraction * excess / (2.0 * g + 2.0 * self.hardening / 3.0);
        let direction = trial * (1.0 / size);
        point.strain += direction * flow;
        point.equivalent += SQRT_2_3 * flow;
        point.stress = (size - 2.0 * g * flow) / SQRT_2_3;
    }
}

/// The return maps of the solids `range` and their plastic stress 2G ε_p + λ tr(ε_p) I (in
/// world axes) taken off Q = P R L.
///
/// `deformation` holds Peer's deformation gradient F̂ + R (I − B) at x^t (so R ᵀF − I is the
/// material-frame displacement gradient), `rotation` R and `rotated_correction` R L per solid.
#[allow(clippy::too_many_arguments)]
pub(crate) fn plastic_stress(
    rule: &VonMises,
    (shear_modulus, lambda): (Real, Real),
    points: &mut [Point],
    range: std::ops::Range<usize>,
    deformation: &[Mat3],
    rotation: &[Quat],
    rotated_correction: &[Mat3],
    q: &mut [Mat3A],
    dt: Real,
) {
    let off = range.start;
    points[range.clone()]
        .par_iter_mut()
        .zip(q[range].par_iter_mut())
        .with_min_len(CHUNK)
        .enumerate()
        .for_each(|(k, (point, qs))| {
            let s = off + k;
            let r = Mat3::from_quat(rotation[s]);
            let m = r.transpose() * deformation[s];
            let strain = (m + m.transpose()) * 0.5 - Mat3::IDENTITY;
            rule.return_map(shear_modulus, strain, point, dt);
            point.elastic = r * (strain - point.strain) * r.transpose();
            if point.strain != Mat3::ZERO {
                let world = r * point.strain * r.transpose();
                let stress = world * (2.0 * shear_modulus)
                    + Mat3::from_diagonal(Vec3::splat(lambda * trace(world)));
                *qs -= Mat3A::from(stress * rotated_correction[s]);
            }
        });
}

/// Σ_n W(F n d) d³ over the cubic lattice of spacing `d` (n ∈ ℤ³): the SPH density sum, over
/// ρ₀, that an interior particle of a lattice deformed by F reads.
fn lattice_sum<K: Kernel>(k: &K, f: Mat3, d: Real) -> Real {
    // The lattice points within the support: n = F⁻¹ y with |y| < h/d, so |n_a| is at most
    // h/d times the length of row a of F⁻¹.
    let rows = f.inverse().transpose();
    let reach = k.support() / d;
    let bound = |c: Vec3| (reach * c.length()).floor().min(8.0) as i32;
    let (bx, by, bz) = (bound(rows.x_axis), bound(rows.y_axis), bound(rows.z_axis));
    let mut sum = 0.0;
    for i in -bx..=bx {
        for j in -by..=by {
            for l in -bz..=bz {
                sum += k.value(f * (Vec3::new(i as Real, j as Real, l as Real) * d));
            }
        }
    }
    sum * d * d * d
}

/// The largest sampling excess taken off a density (a cubic lattice squashed at constant volume
/// to 0.45 of its height).
const MAX_EXCESS: Real = 0.2;

/// Take off the density of the solids of `group` the excess their plastic shape alone gives the
/// SPH sum: ρ_s −= ρ₀ (S(F̄_s) − S(I)), S the sum of an interior particle of the cubic lattice of
/// spacing `d` they were sampled on (`lattice_sum`), F̄_s the isochoric part of (I + ε_p) C_s, C_s
/// the deformation carried by rest states rebuilt since the start (`Point::carried`). The
/// excess is taken again when F̄ has moved by 1 %.
pub(crate) fn lattice_density<K: Kernel>(
    k: &K,
    solids: &Solids,
    group: &Group,
    d: Real,
    points: &mut [Point],
    p: &mut Particles,
) {
    let at_rest = lattice_sum(k, Mat3::IDENTITY, d);
    points[group.range()]
        .par_iter_mut()
        .with_min_len(CHUNK)
        .for_each(|point| {
            let u = (Mat3::IDENTITY + point.strain) * point.carried;
            let f = u * u.determinant().max(1e-6).cbrt().recip();
            if norm(f - point.sampled) > 0.01 {
                point.sampled = f;
                point.excess = (lattice_sum(k, f, d) - at_rest).clamp(0.0, MAX_EXCESS);
            }
        });
    for (s, point) in points[group.range()].iter().enumerate() {
        let i = solids.index[group.start + s] as usize;
        p.density[i] -= p.rest_density[i] * point.excess;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniaxial(e: Real) -> Mat3 {
        // Uniaxial stress at ν = 0.5 in the deviator: the trace-free strain diag(1, −½, −½) e.
        Mat3::from_diagonal(Vec3::new(1.0, -0.5, -0.5) * e)
    }

    #[test]
    fn a_lattice_deformed_at_constant_volume_reads_denser() {
        use crate::kernel::CubicSpline;
        let d = 0.02;
        let k = CubicSpline::new(2.0 * d);
        let rest = lattice_sum(&k, Mat3::IDENTITY, d);
        // Sums by an independent script (numpy, cubic spline, h = 2d, a 13³ stencil).
        for (stretch, axis, expected) in [
            (1.0, 0, 0.999_972),
            (1.25, 0, 1.013_632),
            (0.59, 1, 1.047_465),
        ] {
            let mut s = Vec3::splat((1.0 / stretch as Real).sqrt());
            s[axis] = stretch;
            let sum = lattice_sum(&k, Mat3::from_diagonal(s), d);
            assert!(
                (sum - expected).abs() < 2e-5,
                "{stretch}: {sum} vs {expected}"
            );
            assert!(sum >= rest - 1e-6);
        }
    }

    #[test]
    fn the_return_lands_on_the_hardened_yield_surface_and_keeps_the_volume() {
        let (g, sy, h) = (1e6 / 3.0, 1e4, 1e5);
        let rule = VonMises {
            yield_stress: sy,
            hardening: h,
            flow_rate: None,
            reset_strain: 0.2,
        };
        let mut p = Point::default();
        // Below yield (σ_vm = 3G e = 0.9 σ_Y): nothing flows, the stress is elastic.
        rule.return_map(g, uniaxial(0.9 * sy / (3.0 * g)), &mut p, 1e-3);
        assert!(!p.yielding && p.strain == Mat3::ZERO);
        assert!((p.stress - 0.9 * sy).abs() < 1e-3 * sy, "{}", p.stress);
        // Past it, in steps: the stress sits on σ_Y + H ᾱ, the flow is trace-free and ᾱ grows
        // by the equivalent of the uniaxial plastic strain.
        for k in 1..=10 {
            let e = (1.0 + 0.2 * k as Real) * sy / (3.0 * g);
            rule.return_map(g, uniaxial(e), &mut p, 1e-3);
            assert!(p.yielding);
            let surface = sy + h * p.equivalent;
            assert!(
                (p.stress - surface).abs() < 1e-4 * sy,
                "{} vs {surface}",
                p.stress
            );
            assert!(trace(p.strain).abs() < 1e-6, "{}", trace(p.strain));
            let axial = p.strain.x_axis.x;
            assert!(
                (p.equivalent - axial).abs() < 1e-4 * axial,
                "{} vs {axial}",
                p.equivalent
            );
        }
        // Unloading to the plastic strain itself leaves no stress and no flow.
        let held = p;
        rule.return_map(g, p.strain, &mut p, 1e-3);
        assert!(!p.yielding && p.strain == held.strain && p.stress < 1e-3 * sy);
        // A rate limit takes ν Δt of the return.
        let mut slow = Point::default();
        let rate = VonMises {
            flow_rate: Some(100.0),
            ..rule
        };
        let e = uniaxial(2.0 * sy / (3.0 * g));
        rate.return_map(g, e, &mut slow, 1e-3);
        let mut full = Point::default();
        rule.return_map(g, e, &mut full, 1e-3);
        assert!((slow.equivalent - 0.1 * full.equivalent).abs() < 1e-4 * full.equivalent);
    }
}
