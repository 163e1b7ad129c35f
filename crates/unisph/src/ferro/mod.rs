//! Ferrofluids (Huang, Hädrich & Michels 2019; METHODS.md §12): the magnetisation of a linear
//! magnetic fluid sampled by particles, each a smooth magnet, in an applied field.
//!
//! A particle j is a magnet of moment m_j smeared over Monaghan's cubic W of smoothing length h̃
//! (the author's choice h̃ = d, support 2h̃: our cubic spline at its usual support 2d). Its field
//! in the solver's unknown B/μ₀ = H + M is K(x − x_j) m_j with
//!
//!   K(r) = (W̄ − W) r̂ r̂ᵀ − (W̄/3 − W) I,   W̄(r) = 3/(4π r³) ∫_{|y|<r} W(y) dy,
//!
//! which is the point dipole's (3 r̂ r̂ᵀ − I)/(4π r³) beyond the support and ⅔ W(0) I at r = 0.
//! A linear material (M = χ H) makes m_i = Γ_i B̃_i, Γ_i = V_i χ_i/(1 + χ_i), so the moments solve
//!
//!   m_i/Γ_i − Σ_j K(x_i − x_j) m_j = H_ext(x_i)   (j = i included),
//!
//! a dense system that is symmetric (K(r) = K(−r) = K(r)ᵀ) and positive definite: the spectrum
//! of Γ K lies in [0, χ/(1 + χ)), as the continuum operator's does. So plain CG with the
//! diagonal 1/Γ_i − ⅔ W(0) as preconditioner solves it, where the author minimised the residual's
//! square by nonlinear CG. K m is either the direct O(N²) sum (the reference) or the octree of
//! [`tree`]; the forces between the magnets are [`kelvin`]'s, by the same two sums.
//!
//! The stage that scenes name is [`huang2019`].

pub mod huang2019;
pub mod kelvin;
pub mod tree;

use rayon::prelude::*;

use glam::DVec3;

/// Monaghan's cubic W(r) (1/m³) of smoothing length `ht` (support 2 `ht`).
pub fn cubic(r: f64, ht: f64) -> f64 {
    let q = r / ht;
    let norm = 1.0 / (std::f64::consts::PI * ht * ht * ht);
    if q < 1.0 {
        norm * (0.25 * (2.0 - q).powi(3) - (1.0 - q).powi(3))
    } else if q < 2.0 {
        norm * 0.25 * (2.0 - q).powi(3)
    } else {
        0.0
    }
}

/// The ball average W̄(r) = 3/(4π r³) ∫_{|y|<r} W(y) dy (1/m³) of [`cubic`], in closed form
/// (W̄(0) = W(0); 3/(4π r³) beyond the support, where the ball holds all of W).
pub fn ball_average(r: f64, ht: f64) -> f64 {
    let q = r / ht;
    let norm = 1.0 / (std::f64::consts::PI * ht * ht * ht);
    if q < 1.0 {
        norm * (15.0 * q.powi(3) - 36.0 * q * q + 40.0) / 40.0
    } else if q < 2.0 {
        let inner = q.powi(6) / 6.0 - 1.2 * q.powi(5) + 3.0 * q.powi(4) - 8.0 * q.powi(3) / 3.0
            + 1.0 / 15.0;
        -norm * 0.75 / q.powi(3) * inner
    } else {
        norm * 0.75 / q.powi(3)
    }
}

/// K(r) m: the field B/μ₀ at offset `r` from a smooth magnet of moment `m` (A·m² → A/m).
#[inline]
pub fn field_of(r: DVec3, m: DVec3, ht: f64) -> DVec3 {
    let len = r.length();
    let (w, avg) = (cubic(len, ht), ball_average(len, ht));
    let radial = if len > 1e-12 * ht {
        let u = r / len;
        u * ((avg - w) * u.dot(m))
    } else {
        DVec3::ZERO
    };
    radial + m * (w - avg / 3.0)
}

/// The magnetisation of one solve: moments, the field B/μ₀ at each particle, CG iterations and
/// the relative residual reached.
#[derive(Clone, Debug, Default)]
pub struct Magnetisation {
    /// m_i (A·m²); zero for particles that are not magnetic.
    pub moment: Vec<DVec3>,
    /// B̃_i = B(x_i)/μ₀ = H_ext(x_i) + Σ_j K(x_i − x_j) m_j (A/m).
    pub induction: Vec<DVec3>,
    pub iterations: u32,
    pub residual: f64,
}

impl Magnetisation {
    /// The field H_i = B̃_i − m_i/V_i (A/m) at each particle.
    pub fn field(&self, volume: &[f64]) -> Vec<DVec3> {
        self.induction
            .iter()
            .zip(&self.moment)
            .zip(volume)
            .map(|((&b, &m), &v)| b - m / v)
            .collect()
    }

    /// Σ_i m_i.
    pub fn total_moment(&self) -> DVec3 {
        self.moment.iter().copied().sum()
    }
}

/// Rows per chunk of the reductions (a fixed partition: sums do not depend on the thread count).
const CHUNK: usize = 256;

/// Σ_i a_i · b_i in chunk order.
fn dot(a: &[DVec3], b: &[DVec3]) -> f64 {
    let parts: Vec<f64> = a
        .par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x.dot(*y)).sum())
        .collect();
    parts.iter().sum()
}

/// (K m)_i = Σ_j K(x_i − x_j) m_j over every particle j, for the first `out.len()` particles:
/// the direct O(N²) sum, j in order (the reference of [`tree`]).
pub fn direct_field(x: &[DVec3], m: &[DVec3], ht: f64, out: &mut [DVec3]) {
    out.par_iter_mut().enumerate().for_each(|(i, o)| {
        let mut sum = DVec3::ZERO;
        for (&xj, &mj) in x.iter().zip(m) {
            if mj != DVec3::ZERO {
                sum += field_of(x[i] - xj, mj, ht);
            }
        }
        *o = sum;
    });
}

/// How a magnetisation is solved.
#[derive(Clone, Copy, Debug)]
pub struct Settings {
    /// Smoothing length h̃ of the magnets (m).
    pub smoothing: f64,
    /// CG stops at this residual relative to |H_ext| over the magnetic particles.
    pub tolerance: f64,
    pub max_iterations: u32,
    /// K m by the octree of [`tree`] with this opening parameter θ; None: the direct sum.
    pub opening: Option<f64>,
}

/// The sums over all magnets at a fixed set of positions: the direct O(N²) ones (the
/// reference) or the octree's with an opening parameter. The first `targets` positions are the
/// magnets; any after them are their periodic images, copy after copy in the same order, which
/// carry the same moments and act as sources only.
pub enum Sums<'a> {
    Direct(&'a [DVec3], usize),
    Tree(&'a tree::Tree, f64, usize),
}

impl Sums<'_> {
    /// How many magnets.
    pub fn len(&self) -> usize {
        match self {
            Sums::Direct(_, n) | Sums::Tree(_, _, n) => *n,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The moments of the magnets and of their images.
    fn spread<'m>(&self, m: &'m [DVec3]) -> std::borrow::Cow<'m, [DVec3]> {
        let sources = match self {
            Sums::Direct(x, _) => x.len(),
            Sums::Tree(t, _, _) => t.len(),
        };
        if sources == m.len() {
            return m.into();
        }
        m.iter().copied().cycle().take(sources).collect()
    }

    /// (K m)_i at each magnet (A/m), smoothing length `ht`.
    pub fn field(&self, m: &[DVec3], ht: f64, out: &mut [DVec3]) {
        let all = self.spread(m);
        match self {
            Sums::Direct(x, _) => direct_field(x, &all, ht, out),
            Sums::Tree(t, opening, n) => out.copy_from_slice(&t.field_at(&all, ht, *opening, *n)),
        }
    }

    /// The Kelvin force between the magnets on each (N).
    pub fn forces(&self, m: &[DVec3], ht: f64) -> Vec<DVec3> {
        let all = self.spread(m);
        match self {
            Sums::Direct(x, n) => kelvin::forces_at(x, &all, ht, *n),
            Sums::Tree(t, opening, n) => t.forces_at(&all, ht, *opening, *n),
        }
    }
}

/// Magnetise particles at `x` with volumes `volume` (m³) and susceptibilities `chi` (0: not
/// magnetic) in the applied field `applied` (H_ext at each particle, A/m): Jacobi-preconditioned
/// CG on the moments from `warm` (the last moments) or from m = Γ H_ext.
pub fn magnetise(
    x: &[DVec3],
    volume: &[f64],
    chi: &[f64],
    applied: &[DVec3],
    warm: Option<&[DVec3]>,
    settings: Settings,
) -> Magnetisation {
    match settings.opening {
        Some(opening) => {
            let tree = tree::Tree::new(x, settings.smoothing);
            solve(
                &Sums::Tree(&tree, opening, x.len()),
                volume,
                chi,
                applied,
                warm,
                settings,
            )
        }
        None => solve(
            &Sums::Direct(x, x.len()),
            volume,
            chi,
            applied,
            warm,
            settings,
        ),
    }
}

/// [`magnetise`] with the sums over given positions (`settings.opening` is not read).
pub fn solve(
    sums: &Sums,
    volume: &[f64],
    chi: &[f64],
    applied: &[DVec3],
    warm: Option<&[DVec3]>,
    settings: Settings,
) -> Magnetisation {
    let (ht, tolerance, max_iterations) = (
        settings.smoothing,
        settings.tolerance,
        settings.max_iterations,
    );
    let n = sums.len();
    assert!(
        volume.len() == n && chi.len() == n && applied.len() == n,
        "magnetise: one volume, susceptibility and applied field per position"
    );
    // 1/Γ_i (0 for particles out of the system) and the preconditioner 1/(1/Γ_i − ⅔ W(0)) (1/Γ_i
    // itself should magnets overlap so much that the difference is not positive).
    let inv_gamma: Vec<f64> = volume
        .iter()
        .zip(chi)
        .map(|(&v, &c)| if c > 0.0 { (1.0 + c) / (v * c) } else { 0.0 })
        .collect();
    let self_term = 2.0 / 3.0 * cubic(0.0, ht);
    let precond: Vec<f64> = inv_gamma
        .iter()
        .map(|&g| match g {
            g if g > self_term => 1.0 / (g - self_term),
            g if g > 0.0 => 1.0 / g,
            _ => 0.0,
        })
        .collect();
    let on = |i: usize| inv_gamma[i] > 0.0;
    let rhs: Vec<DVec3> = (0..n)
        .map(|i| if on(i) { applied[i] } else { DVec3::ZERO })
        .collect();
    let mut m: Vec<DVec3> = match warm {
        Some(w) if w.len() == n => (0..n)
            .map(|i| if on(i) { w[i] } else { DVec3::ZERO })
            .collect(),
        _ => (0..n)
            .map(|i| {
                if on(i) {
                    rhs[i] / inv_gamma[i]
                } else {
                    DVec3::ZERO
                }
            })
            .collect(),
    };
    // A m = m/Γ − K m on the magnetic rows.
    let kernel = |v: &[DVec3], out: &mut [DVec3]| sums.field(v, ht, out);
    let mut km = vec![DVec3::ZERO; n];
    let apply = |v: &[DVec3], km: &mut [DVec3], out: &mut [DVec3]| {
        kernel(v, km);
        out.par_iter_mut().enumerate().for_each(|(i, o)| {
            *o = if on(i) {
                v[i] * inv_gamma[i] - km[i]
            } else {
                DVec3::ZERO
            }
        });
    };
    let mut r = vec![DVec3::ZERO; n];
    apply(&m, &mut km, &mut r);
    r.par_iter_mut().zip(&rhs).for_each(|(r, &b)| *r = b - *r);
    let norm_b = dot(&rhs, &rhs).sqrt();
    let mut z: Vec<DVec3> = r.iter().zip(&precond).map(|(&r, &p)| r * p).collect();
    let mut d = z.clone();
    let mut ad = vec![DVec3::ZERO; n];
    let mut rz = dot(&r, &z);
    let mut residual = if norm_b > 0.0 {
        dot(&r, &r).sqrt() / norm_b
    } else {
        0.0
    };
    let mut iterations = 0;
    while residual > tolerance && iterations < max_iterations {
        apply(&d, &mut km, &mut ad);
        iterations += 1;
        let dad = dot(&d, &ad);
        if dad <= 0.0 {
            break;
        }
        let alpha = rz / dad;
        m.par_iter_mut().zip(&d).for_each(|(m, &d)| *m += d * alpha);
        r.par_iter_mut()
            .zip(&ad)
            .for_each(|(r, &a)| *r -= a * alpha);
        residual = dot(&r, &r).sqrt() / norm_b;
        z.par_iter_mut()
            .zip(&r)
            .zip(&precond)
            .for_each(|((z, &r), &p)| *z = r * p);
        let rz_next = dot(&r, &z);
        let beta = rz_next / rz;
        rz = rz_next;
        d.par_iter_mut()
            .zip(&z)
            .for_each(|(d, &z)| *d = z + *d * beta);
    }
    // B̃ = H_ext + K m at every particle (magnetic or not).
    kernel(&m, &mut km);
    let induction = km.iter().zip(applied).map(|(&k, &h)| h + k).collect();
    Magnetisation {
        moment: m,
        induction,
        iterations,
        residual,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // W̄'s closed form is the ball average of W: checked against a midpoint quadrature of
    // 3/r³ ∫₀^r W(s) s² ds to 1e-7 of W(0), inside, across q = 1 and beyond the support; W
    // integrates to one.
    #[test]
    fn the_ball_average_is_the_mean_of_the_kernel_over_the_ball() {
        let ht = 0.01;
        let steps = 20_000;
        let integral = |r: f64| -> f64 {
            let ds = r / steps as f64;
            (0..steps)
                .map(|k| {
                    let s = (k as f64 + 0.5) * ds;
                    cubic(s, ht) * s * s * ds
                })
                .sum::<f64>()
        };
        let w0 = cubic(0.0, ht);
        for q in [0.05, 0.5, 0.99, 1.0, 1.3, 1.9, 2.0, 2.7] {
            let r = q * ht;
            let numeric = 3.0 / r.powi(3) * integral(r);
            let closed = ball_average(r, ht);
            assert!(
                (numeric - closed).abs() < 1e-7 * w0,
                "q {q}: quadrature {numeric}, closed form {closed}"
            );
        }
        let total = 4.0 * std::f64::consts::PI * integral(2.0 * ht);
        assert!((total - 1.0).abs() < 1e-8, "∫W = {total}");
        assert!((ball_average(0.0, ht) - w0).abs() < 1e-12 * w0);
    }

    // Beyond the support K is the point dipole's field; at r = 0 it is ⅔ W(0) m.
    #[test]
    fn the_smooth_magnet_is_a_dipole_outside_its_support() {
        let ht = 0.01;
        let m = DVec3::new(0.3, -1.0, 0.5);
        for r in [
            DVec3::new(0.021, 0.0, 0.0),
            DVec3::new(0.02, 0.03, -0.01),
            DVec3::new(0.0, 0.0, -0.5),
        ] {
            let len = r.length();
            let u = r / len;
            let dipole = (u * (3.0 * u.dot(m)) - m) / (4.0 * std::f64::consts::PI * len.powi(3));
            let smooth = field_of(r, m, ht);
            assert!(
                (smooth - dipole).length() < 1e-12 * dipole.length(),
                "{r}: {smooth} vs {dipole}"
            );
        }
        let centre = field_of(DVec3::ZERO, m, ht);
        assert!((centre - m * (2.0 / 3.0 * cubic(0.0, ht))).length() < 1e-9 * centre.length());
    }

    fn settings(smoothing: f64, tolerance: f64) -> Settings {
        Settings {
            smoothing,
            tolerance,
            max_iterations: 200,
            opening: None,
        }
    }

    /// Lattice points (spacing `d`) within `radius` of the origin.
    fn lattice_sphere(d: f64, radius: f64) -> Vec<DVec3> {
        let k = (radius / d).ceil() as i32;
        let mut x = Vec::new();
        for i in -k..=k {
            for j in -k..=k {
                for l in -k..=k {
                    let p = DVec3::new(i as f64, j as f64, l as f64) * d;
                    if p.length() <= radius {
                        x.push(p);
                    }
                }
            }
        }
        x
    }

    /// A lattice sphere of radius `cells` d in H₀ = 10⁴ A/m along y, h̃ = d, V = d³:
    /// (total moment, mean field over the inner half radius) over the exact values
    /// (4/3)πR³·3χ/(3+χ)·H₀ and 3H₀/(3+χ), R the radius of the sphere of the particles' volume.
    fn sphere(chi: f64, cells: f64, opening: Option<f64>) -> (f64, f64, u32) {
        let d = 0.001;
        let x = lattice_sphere(d, cells * d);
        let n = x.len();
        let h0 = DVec3::new(0.0, 1e4, 0.0);
        let volume = vec![d * d * d; n];
        let mag = magnetise(
            &x,
            &volume,
            &vec![chi; n],
            &vec![h0; n],
            None,
            Settings {
                opening,
                ..settings(d, 1e-6)
            },
        );
        let v_total = n as f64 * d * d * d;
        let exact_moment = v_total * 3.0 * chi / (3.0 + chi) * h0.y;
        let radius = (3.0 * v_total / (4.0 * std::f64::consts::PI)).cbrt();
        let field = mag.field(&volume);
        let inner: Vec<f64> = (0..n)
            .filter(|&i| x[i].length() < 0.5 * radius)
            .map(|i| field[i].y)
            .collect();
        let mean_field = inner.iter().sum::<f64>() / inner.len() as f64;
        (
            mag.total_moment().y / exact_moment,
            mean_field / (3.0 * h0.y / (3.0 + chi)),
            mag.iterations,
        )
    }

    // The first validation case: a sphere in a uniform field carries the analytic
    // moment and interior field of a magnetised sphere within 5 % at χ = 1 and 3. At R = 8 d the
    // interior field at χ = 3 is 5.3 % high (moment −4.9 %), at 10 d 4.3 % (−3.9 %), at 12 d
    // 3.5 %: the smeared surface's error falls as 1/R.
    #[test]
    fn a_magnetised_sphere_carries_the_analytic_moment_and_interior_field() {
        for chi in [1.0, 3.0] {
            let (moment, field, iterations) = sphere(chi, 10.0, None);
            println!("χ {chi}: moment {moment:.4}, interior field {field:.4}, {iterations} CG iterations");
            assert!((moment - 1.0).abs() < 0.05, "χ {chi}: moment {moment}");
            assert!(
                (field - 1.0).abs() < 0.05,
                "χ {chi}: interior field {field}"
            );
        }
    }

    // Solved with the octree's field at the default opening, the sphere's moment and interior
    // field move by less than 0.2 % from the direct sum's.
    #[test]
    fn the_tree_magnetises_the_sphere_as_the_direct_sum_does() {
        let (moment, field, _) = sphere(3.0, 8.0, None);
        let (tree_moment, tree_field, iterations) = sphere(3.0, 8.0, Some(tree::DEFAULT_OPENING));
        println!("direct {moment:.5} {field:.5}, tree {tree_moment:.5} {tree_field:.5} ({iterations} iterations)");
        assert!(
            (tree_moment / moment - 1.0).abs() < 2e-3,
            "{tree_moment} vs {moment}"
        );
        assert!(
            (tree_field / field - 1.0).abs() < 2e-3,
            "{tree_field} vs {field}"
        );
    }

    // The moments are the same bits on one thread and on two (sums in a fixed order), by the
    // direct sum and by the tree.
    #[test]
    fn the_magnetisation_does_not_depend_on_the_thread_count() {
        let d = 0.001;
        let x = lattice_sphere(d, 4.0 * d);
        let n = x.len();
        let h: Vec<DVec3> = x
            .iter()
            .map(|p| DVec3::new(0.0, 1e4, 0.0) + *p * 1e5)
            .collect();
        for opening in [None, Some(tree::DEFAULT_OPENING)] {
            let run = |threads: usize| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap()
                    .install(|| {
                        magnetise(
                            &x,
                            &vec![d * d * d; n],
                            &vec![2.0; n],
                            &h,
                            None,
                            Settings {
                                opening,
                                ..settings(d, 1e-8)
                            },
                        )
                    })
            };
            let (one, two) = (run(1), run(2));
            assert!(one.iterations > 3, "{} iterations", one.iterations);
            assert_eq!(one.iterations, two.iterations);
            assert!(one.moment.iter().zip(&two.moment).all(|(a, b)| a == b));
        }
    }
}
