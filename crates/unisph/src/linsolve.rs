//! Matrix-free preconditioned conjugate gradients over one 3-vector per particle, with a 3×3
//! block-Jacobi preconditioner. Dot products are combined in a fixed order (`parallel::sum`), so
//! the iterates do not depend on the number of threads.

use rayon::prelude::*;

use crate::parallel::{self, CHUNK};
use crate::report::SolveReport;
use crate::{Mat3, Real, Vec3};

/// Scratch vectors of one solve, kept between steps.
#[derive(Default, Clone, Debug)]
pub struct CgWorkspace {
    r: Vec<Vec3>,
    z: Vec<Vec3>,
    p: Vec<Vec3>,
    ap: Vec<Vec3>,
}

/// Stopping rule.
#[derive(Clone, Copy, Debug)]
pub struct CgSettings {
    /// Stop when ‖b − A x‖ ≤ tolerance · scale, with scale ‖b‖ unless the caller gives another.
    pub tolerance: Real,
    pub max_iterations: u32,
}

fn dot(a: &[Vec3], b: &[Vec3]) -> f64 {
    parallel::sum(a.len(), |i| a[i].dot(b[i]) as f64)
}

/// Solve A x = b for a symmetric positive definite A given as `apply(p, out)` (out = A p), from
/// the initial guess in `x`. `inverse_blocks[i]` is the inverse of A's 3×3 diagonal block of row
/// `i` (block-Jacobi), or `None` for plain CG. `scale` is the norm the residual is measured
/// against (‖b‖ when `None`); the error reported is ‖r‖/scale.
pub fn pcg(
    mut apply: impl FnMut(&[Vec3], &mut [Vec3]),
    inverse_blocks: Option<&[Mat3]>,
    b: &[Vec3],
    x: &mut [Vec3],
    settings: CgSettings,
    scale: Option<f64>,
    ws: &mut CgWorkspace,
) -> SolveReport {
    let n = b.len();
    for v in [&mut ws.r, &mut ws.z, &mut ws.p, &mut ws.ap] {
        v.clear();
        v.resize(n, Vec3::ZERO);
    }
    let b_norm = scale.unwrap_or_else(|| dot(b, b).sqrt());
    if b_norm == 0.0 {
        x.iter_mut().for_each(|v| *v = Vec3::ZERO);
        return SolveReport {
            iterations: 0,
            error: 0.0,
            converged: true,
        };
    }
    let precondition = |r: &[Vec3], z: &mut [Vec3]| match inverse_blocks {
        Some(m) => z
            .par_iter_mut()
            .with_min_len(CHUNK)
            .enumerate()
            .for_each(|(i, z)| *z = m[i] * r[i]),
        None => z.copy_from_slice(r),
    };
    apply(x, &mut ws.ap);
    ws.r.par_iter_mut()
        .with_min_len(CHUNK)
        .enumerate()
        .for_each(|(i, r)| *r = b[i] - ws.ap[i]);
    let tol = settings.tolerance as f64 * b_norm;
    let mut r_norm = dot(&ws.r, &ws.r).sqrt();
    let mut iterations = 0;
    if r_norm > tol {
        precondition(&ws.r, &mut ws.z);
        ws.p.copy_from_slice(&ws.z);
        let mut rz = dot(&ws.r, &ws.z);
        while iterations < settings.max_iterations {
            apply(&ws.p, &mut ws.ap);
            let pap = dot(&ws.p, &ws.ap);
            if pap.is_nan() || pap <= 0.0 {
                break;
            }
            let alpha = (rz / pap) as Real;
            // One pass: x += α p, r −= α Ap, z = M⁻¹ r, and the partial sums of r·r and r·z per
            // chunk of CHUNK, combined in chunk order (the same partition and order as `dot`).
            let (p, ap) = (&ws.p, &ws.ap);
            let partial: Vec<(f64, f64)> = x
                .par_chunks_mut(CHUNK)
                .zip(ws.r.par_chunks_mut(CHUNK))
                .zip(ws.z.par_chunks_mut(CHUNK))
                .enumerate()
                .map(|(c, ((x, r), z))| {
                    let (mut rr, mut rz) = (0.0f64, 0.0f64);
                    for k in 0..x.len() {
                        let i = c * CHUNK + k;
                        x[k] += p[i] * alpha;
                        r[k] -= ap[i] * alpha;
                        z[k] = match inverse_blocks {
                            Some(m) => m[i] * r[k],
                            None => r[k],
                        };
                        rr += r[k].dot(r[k]) as f64;
                        rz += r[k].dot(z[k]) as f64;
                    }
                    (rr, rz)
                })
                .collect();
            iterations += 1;
            r_norm = partial.iter().map(|p| p.0).sum::<f64>().sqrt();
            if r_norm <= tol {
                break;
            }
            let rz_next: f64 = partial.iter().map(|p| p.1).sum();
            let beta = (rz_next / rz) as Real;
            rz = rz_next;
            let z = &ws.z;
            ws.p.par_iter_mut()
                .with_min_len(CHUNK)
                .enumerate()
                .for_each(|(i, p)| *p = z[i] + *p * beta);
        }
    }
    let error = (r_norm / b_norm) as Real;
    SolveReport {
        iterations,
        error,
        converged: r_norm <= tol,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 1D chain of 3-vectors with springs of random stiffness between neighbours and random
    /// masses: SPD, block tridiagonal.
    fn chain(n: usize) -> (Vec<Real>, Vec<Real>) {
        let mut s = 12345u64;
        let mut rnd = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s % 1000) as Real / 1000.0
        };
        let m: Vec<Real> = (0..n).map(|_| 0.5 + rnd()).collect();
        let k: Vec<Real> = (0..n - 1).map(|_| 10.0 + 100.0 * rnd()).collect();
        (m, k)
    }

    fn apply_chain(m: &[Real], k: &[Real], p: &[Vec3], y: &mut [Vec3]) {
        for i in 0..p.len() {
            let mut v = p[i] * m[i];
            if i > 0 {
                v += (p[i] - p[i - 1]) * k[i - 1];
            }
            if i + 1 < p.len() {
                v += (p[i] - p[i + 1]) * k[i];
            }
            y[i] = v;
        }
    }

    #[test]
    fn solves_an_spd_system_to_tolerance_with_and_without_preconditioner() {
        let n = 200;
        let (m, k) = chain(n);
        let b: Vec<Vec3> = (0..n)
            .map(|i| Vec3::new(1.0, (i as Real).sin(), -0.5))
            .collect();
        let diag: Vec<Mat3> = (0..n)
            .map(|i| {
                let mut d = m[i];
                if i > 0 {
                    d += k[i - 1];
                }
                if i + 1 < n {
                    d += k[i];
                }
                Mat3::from_diagonal(Vec3::splat(1.0 / d))
            })
            .collect();
        let settings = CgSettings {
            tolerance: 1e-4,
            max_iterations: 1000,
        };
        let mut its = Vec::new();
        for blocks in [None, Some(&diag[..])] {
            let mut x = vec![Vec3::ZERO; n];
            let r = pcg(
                |p, y| apply_chain(&m, &k, p, y),
                blocks,
                &b,
                &mut x,
                settings,
                None,
                &mut CgWorkspace::default(),
            );
            assert!(r.converged, "{r:?}");
            // The true residual, recomputed, meets the tolerance within the drift of the updated
            // residual in single precision (condition number ≈ 10³, so ≈ 10³ ε ≈ 1e-4): 3×.
            let mut ax = vec![Vec3::ZERO; n];
            apply_chain(&m, &k, &x, &mut ax);
            let res: f64 = (0..n).map(|i| (b[i] - ax[i]).length_squared() as f64).sum();
            let bn: f64 = b.iter().map(|v| v.length_squared() as f64).sum();
            assert!((res / bn).sqrt() < 3e-4, "{}", (res / bn).sqrt());
            its.push(r.iterations);
        }
        // Random masses and stiffnesses: the diagonal scaling must help.
        assert!(its[1] < its[0], "iterations without/with Jacobi: {its:?}");
    }
}
