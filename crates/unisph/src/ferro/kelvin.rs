//! The Kelvin force between smooth magnets (METHODS.md §12): the force on a target magnet t,
//! smeared by W about x_t, in the field of a source magnet s, T(r; m_s) m_t =
//! μ₀ ∇_r ∫ W(y) m_t·G(r + y) m_s dy with r = x_t − x_s and G(r) m_s = [∇∇ψ](r) m_s the source's
//! field H (ψ the Newtonian potential of W, ∇²ψ = −W).
//!
//! The integral is a double convolution: T m_t = μ₀ ∇_r (m_tᵀ [∇∇f](r) m_s) with f the potential
//! of the radial density ρ₂ = W * W (support 4h̃), ∇²f = −ρ₂. For a radial f the third
//! derivatives give, with u = r̂,
//!
//!   F = C₁ [(t·u) s + (s·u) t + (s·t) u] + (C₂ − 3C₁)(s·u)(t·u) u,
//!   C₁ = μ₀ (f''/r − f'/r²) = μ₀ (3Q/(4π r⁴) − ρ₂/r),   C₂ = μ₀ f''' = μ₀ (2ρ₂/r − ρ₂' − 6Q/(4π r⁴)),
//!
//! Q(r) = 4π ∫₀^r ρ₂ s² ds the share of ρ₂ within r (so f' = −Q/(4π r²)). In the frame ẑ = u this is
//! METHODS' F_x = C₁(s_z t_x + s_x t_z), F_z = C₁(s_x t_x + s_y t_y) + C₂ s_z t_z; beyond 4h̃ (Q = 1,
//! ρ₂ = 0) it is the point dipoles' force, C₁ = 3μ₀/(4π r⁴), C₂ = −6μ₀/(4π r⁴). The author fitted
//! C₁ and C₂ on (0, 4h̃] by quartics from a 3-D quadrature; here they come from the radial
//! integrals above, tabulated once for h̃ = 1 (C scales as h̃⁻⁴), and interpolated linearly.
//! F is odd in r and symmetric in (s, t), so the pair forces cancel (momentum is kept).

use std::sync::OnceLock;

use glam::DVec3;

use super::cubic;

/// μ₀ (N/A²).
pub const MU0: f64 = 4e-7 * std::f64::consts::PI;

/// Intervals of the table over q = r/h̃ ∈ [0, 4].
const INTERVALS: usize = 2048;

/// Gauss–Legendre nodes and weights on [−1, 1], five points: exact for polynomials of degree
/// nine, the highest between the break points of the integrands below.
const GAUSS: [(f64, f64); 5] = [
    (0.0, 0.568_888_888_888_888_9),
    (-0.538_469_310_105_683, 0.478_628_670_499_366_5),
    (0.538_469_310_105_683, 0.478_628_670_499_366_5),
    (-0.906_179_845_938_664, 0.236_926_885_056_189_1),
    (0.906_179_845_938_664, 0.236_926_885_056_189_1),
];

/// ∫_a^b f by [`GAUSS`] on `pieces` equal parts.
fn integrate(a: f64, b: f64, pieces: usize, f: impl Fn(f64) -> f64) -> f64 {
    let width = (b - a) / pieces as f64;
    (0..pieces)
        .map(|k| {
            let (lo, half) = (a + k as f64 * width, 0.5 * width);
            GAUSS
                .iter()
                .map(|&(x, w)| w * f(lo + half * (x + 1.0)))
                .sum::<f64>()
                * half
        })
        .sum()
}

/// ∫_a^b f split at the break points `at` (those inside (a, b)).
fn integrate_split(a: f64, b: f64, at: &[f64], f: impl Fn(f64) -> f64 + Copy) -> f64 {
    let mut points: Vec<f64> = at.iter().copied().filter(|&p| p > a && p < b).collect();
    points.push(a);
    points.push(b);
    points.sort_by(f64::total_cmp);
    points.windows(2).map(|w| integrate(w[0], w[1], 2, f)).sum()
}

/// ∫₀^t u W(u) du for h̃ = 1.
fn first_moment(t: f64) -> f64 {
    let t = t.clamp(0.0, 2.0);
    integrate_split(0.0, t, &[1.0], |u| u * cubic(u, 1.0))
}

/// ρ₂(r) = (W * W)(r) for h̃ = 1: for radial functions (f * g)(r) = (2π/r) ∫ s f(s) ∫_{|r−s|}^{r+s}
/// t g(t) dt ds.
fn self_convolution(r: f64) -> f64 {
    if r >= 4.0 {
        return 0.0;
    }
    let r = r.max(1e-6);
    let breaks = [1.0, r, (r - 1.0).abs(), (r - 2.0).abs(), 1.0 - r, 2.0 - r];
    let inner = |s: f64| s * cubic(s, 1.0) * (first_moment(r + s) - first_moment((r - s).abs()));
    2.0 * std::f64::consts::PI / r * integrate_split(0.0, 2.0, &breaks, inner)
}

/// C₁ and C₂ at q = i·4/`INTERVALS` for h̃ = 1 (μ₀ included).
fn table() -> &'static (Vec<f64>, Vec<f64>) {
    static TABLE: OnceLock<(Vec<f64>, Vec<f64>)> = OnceLock::new();
    TABLE.get_or_init(|| {
        let dq = 4.0 / INTERVALS as f64;
        let mut share = 0.0;
        let (mut c1, mut c2) = (vec![0.0], vec![0.0]);
        for i in 1..=INTERVALS {
            let (lo, r) = ((i - 1) as f64 * dq, i as f64 * dq);
            share += 4.0
                * std::f64::consts::PI
                * integrate_split(lo, r, &[1.0, 2.0, 3.0], |s| self_convolution(s) * s * s);
            let rho = self_convolution(r);
            let delta = 1e-4;
            let slope = if r + delta < 4.0 {
                (self_convolution(r + delta) - self_convolution(r - delta)) / (2.0 * delta)
            } else {
                0.0
            };
            let point = share / (4.0 * std::f64::consts::PI * r.powi(4));
            c1.push(MU0 * (3.0 * point - rho / r));
            c2.push(MU0 * (2.0 * rho / r - slope - 6.0 * point));
        }
        (c1, c2)
    })
}

/// C₁, C₂ (N/A² per m⁴) at distance `r` for smoothing length `ht`: the table within 4h̃, the
/// point dipoles' beyond; zero at r = 0.
pub fn coefficients(r: f64, ht: f64) -> (f64, f64) {
    let q = r / ht;
    let scale = 1.0 / ht.powi(4);
    if q >= 4.0 {
        let dipole = MU0 / (4.0 * std::f64::consts::PI * q.powi(4));
        return (3.0 * dipole * scale, -6.0 * dipole * scale);
    }
    let (c1, c2) = table();
    let at = q * INTERVALS as f64 / 4.0;
    let k = (at as usize).min(INTERVALS - 1);
    let w = at - k as f64;
    let lerp = |c: &[f64]| (c[k] * (1.0 - w) + c[k + 1] * w) * scale;
    (lerp(c1), lerp(c2))
}

/// The force (N) on the target magnet of moment `t` at offset `r` = x_t − x_s from the source
/// magnet of moment `s` (A·m²).
pub fn pair_force(r: DVec3, s: DVec3, t: DVec3, ht: f64) -> DVec3 {
    let len = r.length();
    if len <= 1e-12 * ht {
        return DVec3::ZERO;
    }
    let u = r / len;
    let (c1, c2) = coefficients(len, ht);
    let (su, tu) = (s.dot(u), t.dot(u));
    (s * tu + t * su + u * s.dot(t)) * c1 + u * ((c2 - 3.0 * c1) * su * tu)
}

/// The Kelvin force on each magnet from every other: the direct O(N²) sum, sources in order
/// (the reference of the octree's; the applied field's μ₀ (m·∇)H_ext is the caller's).
pub fn forces(x: &[DVec3], moment: &[DVec3], ht: f64) -> Vec<DVec3> {
    forces_at(x, moment, ht, x.len())
}

/// [`forces`] on the first `targets` magnets only.
pub fn forces_at(x: &[DVec3], moment: &[DVec3], ht: f64, targets: usize) -> Vec<DVec3> {
    use rayon::prelude::*;
    (0..targets.min(x.len()))
        .into_par_iter()
        .map(|i| {
            let t = moment[i];
            if t == DVec3::ZERO {
                return DVec3::ZERO;
            }
            let mut f = DVec3::ZERO;
            for (j, (&xj, &s)) in x.iter().zip(moment).enumerate() {
                if j != i && s != DVec3::ZERO {
                    f += pair_force(x[i] - xj, s, t, ht);
                }
            }
            f
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    // W * W is a density of total one, and C₁, C₂ are METHODS.md's values from a direct 3-D
    // quadrature of the definition (72³ grid, h̃ = 1), which it found the author's fits to
    // reproduce to 3–4 digits: within 0.5 % (the quoted digits), and the point dipoles' at
    // q = 4 to 1e-6.
    #[test]
    fn the_force_coefficients_match_the_direct_quadrature_and_the_dipole_limit() {
        let total = 4.0
            * std::f64::consts::PI
            * integrate_split(0.0, 4.0, &[1.0, 2.0, 3.0], |s| self_convolution(s) * s * s);
        assert!((total - 1.0).abs() < 1e-9, "∫ W*W = {total}");
        let reference = [
            (0.5, 2.018e-8, 5.554e-8),
            (1.0, 2.792e-8, 5.659e-8),
            (2.0, 1.407e-8, -5.63e-9),
            (3.0, 3.690e-9, -7.10e-9),
            (4.0, 1.172e-9, -2.344e-9),
        ];
        for (q, c1, c2) in reference {
            let (a, b) = coefficients(q - 1e-9, 1.0);
            println!("q {q}: C1 {a:.4e} (quadrature {c1:.4e}), C2 {b:.4e} (quadrature {c2:.4e})");
            assert!((a / c1 - 1.0).abs() < 5e-3, "q {q}: C1 {a} vs {c1}");
            assert!((b / c2 - 1.0).abs() < 5e-3, "q {q}: C2 {b} vs {c2}");
        }
        let (inside, outside) = (coefficients(4.0 - 1e-9, 0.01), coefficients(4.0, 0.01));
        assert!(
            (inside.0 / outside.0 - 1.0).abs() < 1e-6,
            "{inside:?} vs {outside:?}"
        );
        assert!(
            (inside.1 / outside.1 - 1.0).abs() < 1e-6,
            "{inside:?} vs {outside:?}"
        );
        assert_eq!(coefficients(0.0, 0.01), (0.0, 0.0));
    }

    // Beyond the overlap the pair force is the point dipoles'; close in, aligned magnets side by
    // side repel and head to tail attract; the forces of a pair cancel.
    #[test]
    fn magnet_pairs_feel_the_dipole_force_and_cancel() {
        let ht = 0.002;
        let (s, t) = (DVec3::new(0.1, 1.0, -0.2), DVec3::new(-0.3, 0.8, 0.4));
        let r = DVec3::new(0.005, 0.009, -0.002);
        let (len, u) = (r.length(), r.normalize());
        let dipole = (s * t.dot(u) + t * s.dot(u) + u * s.dot(t) - u * (5.0 * s.dot(u) * t.dot(u)))
            * (3.0 * MU0 / (4.0 * std::f64::consts::PI * len.powi(4)));
        let smooth = pair_force(r, s, t, ht);
        assert!(
            (smooth - dipole).length() < 1e-9 * dipole.length(),
            "{smooth} vs {dipole}"
        );
        let y = DVec3::Y;
        let side = pair_force(DVec3::new(1.5 * ht, 0.0, 0.0), y, y, ht);
        let head = pair_force(DVec3::new(0.0, 3.0 * ht, 0.0), y, y, ht);
        assert!(side.x > 0.0, "side by side: {side}");
        assert!(head.y < 0.0, "head to tail: {head}");
        for r in [r, DVec3::new(0.001, -0.0005, 0.0002)] {
            let sum = pair_force(r, s, t, ht) + pair_force(-r, t, s, ht);
            assert!(
                sum.length() < 1e-12 * pair_force(r, s, t, ht).length(),
                "{sum}"
            );
        }
    }
}
