//! 3×3 algebra of the elastic solids: outer products, the rotation extraction of Müller et al.
//! 2016, a symmetric eigen-decomposition and the regularised inverse of the kernel-gradient
//! correction.

use crate::{Mat3, Quat, Real, Vec3};

/// Outer product a ⊗ b = a bᵀ.
#[inline(always)]
pub(crate) fn outer(a: Vec3, b: Vec3) -> Mat3 {
    Mat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// tr m.
#[inline(always)]
pub(crate) fn trace(m: Mat3) -> Real {
    m.x_axis.x + m.y_axis.y + m.z_axis.z
}

/// m − ⅓ tr m I.
#[inline(always)]
pub(crate) fn deviator(m: Mat3) -> Mat3 {
    m - Mat3::from_diagonal(Vec3::splat(trace(m) / 3.0))
}

/// m:m, the sum of the squared entries.
#[inline(always)]
pub(crate) fn double_dot(m: Mat3) -> Real {
    m.x_axis.length_squared() + m.y_axis.length_squared() + m.z_axis.length_squared()
}

/// ‖m‖_F = √(m:m).
#[inline(always)]
pub(crate) fn norm(m: Mat3) -> Real {
    double_dot(m).sqrt()
}

/// Rotation part of `a` by Müller et al. 2016 ("A robust method to extract the rotational part of
/// deformations"): starting from `q`, rotate by ω = Σ_c r_c × a_c / (|Σ_c r_c · a_c| + ε) until
/// the correction |ω| is below `ROTATION_TOLERANCE`, at most `iterations` times. Robust to
/// inverted and degenerate `a`; needs a warm start to follow rotations beyond ~90° per call.
pub fn extract_rotation(a: &Mat3, q: Quat, iterations: u32) -> Quat {
    let mut q = q;
    for _ in 0..iterations {
        let r = Mat3::from_quat(q);
        let num = r.x_axis.cross(a.x_axis) + r.y_axis.cross(a.y_axis) + r.z_axis.cross(a.z_axis);
        let den = (r.x_axis.dot(a.x_axis) + r.y_axis.dot(a.y_axis) + r.z_axis.dot(a.z_axis)).abs();
        let omega = num / (den + 1e-9);
        let w = omega.length();
        if w < ROTATION_TOLERANCE {
            break;
        }
        q = (Quat::from_axis_angle(omega / w, w) * q).normalize();
    }
    q
}

/// Rotation extraction stops once its correction is below this angle (rad). An error δ in R
/// changes the corotated strain by O(δ²) (the stress sees only sym(F)) and turns the forces by
/// δ, far below the CG's tolerance of 1e-4. SPlisHSPlasH's 1e-9 is never met in single precision
/// (rounding leaves |ω| near 1e-6), so every extraction ran all its iterations: 2.4 ms of each
/// step of the 8000-particle beam, against 1.0 ms at one iteration.
pub const ROTATION_TOLERANCE: Real = 1e-5;

/// Eigen-decomposition of a symmetric 3×3 matrix by cyclic Jacobi rotations: (eigenvalues,
/// eigenvectors as columns).
pub(crate) fn symmetric_eigen(m: &Mat3) -> (Vec3, Mat3) {
    let mut a = [[0.0 as Real; 3]; 3];
    for (r, row) in a.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = 0.5 * (m.col(c)[r] + m.col(r)[c]);
        }
    }
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0 as Real]];
    for _ in 0..20 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        let scale = a[0][0].abs() + a[1][1].abs() + a[2][2].abs();
        if off <= 1e-12 * scale || off == 0.0 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q] == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // A ← Jᵀ A J with J the rotation in the (p, q) plane.
            for row in a.iter_mut() {
                let (akp, akq) = (row[p], row[q]);
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (rp, rq) = (a[p], a[q]);
            for k in 0..3 {
                a[p][k] = c * rp[k] - s * rq[k];
                a[q][k] = s * rp[k] + c * rq[k];
            }
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let vecs = Mat3::from_cols(
        Vec3::new(v[0][0], v[1][0], v[2][0]),
        Vec3::new(v[0][1], v[1][1], v[2][1]),
        Vec3::new(v[0][2], v[1][2], v[2][2]),
    );
    (Vec3::new(a[0][0], a[1][1], a[2][2]), vecs)
}

/// Eigenvalues of the correction's inverse below this fraction of its largest are raised to it:
/// a neighbourhood that is flat (a plate one particle thick) or a line has no gradient across it,
/// and an exact inverse would multiply rounding noise without bound. A surface, edge or corner
/// particle of a lattice block stays well above it (smallest ratio 0.41 at h = 2d, a test checks).
pub const CORRECTION_CONDITION: Real = 0.05;

/// Inverse of the symmetric positive semi-definite `m`, with eigenvalues clamped from below to
/// `CORRECTION_CONDITION` times the largest; whether it clamped.
pub(crate) fn regularised_inverse(m: &Mat3) -> (Mat3, bool) {
    floored_inverse(m, 0.0)
}

/// [`regularised_inverse`] with the eigenvalues also clamped from below to `least` (the granular
/// correction's bound on L's amplification); zero for a zero or NaN `m`.
pub(crate) fn floored_inverse(m: &Mat3, least: Real) -> (Mat3, bool) {
    let (vals, vecs) = symmetric_eigen(m);
    let top = vals.max_element();
    if top.is_nan() || top <= 0.0 {
        return (Mat3::ZERO, true);
    }
    let floor = (CORRECTION_CONDITION * top).max(least);
    let mut clamped = false;
    let inv = Vec3::new(vals.x, vals.y, vals.z).to_array().map(|l| {
        if l < floor {
            clamped = true;
            1.0 / floor
        } else {
            1.0 / l
        }
    });
    let d = Mat3::from_diagonal(Vec3::from_array(inv));
    (vecs * d * vecs.transpose(), clamped)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_extraction_recovers_the_rotation_of_a_stretched_rotation() {
        let r = Quat::from_axis_angle(Vec3::new(1.0, 2.0, 0.5).normalize(), 2.0);
        let stretch = Mat3::from_diagonal(Vec3::new(1.3, 0.8, 1.1));
        let a = Mat3::from_quat(r) * stretch;
        // Warm start 1 rad away: converges in the iterations METHODS.md allows.
        let start = Quat::from_axis_angle(Vec3::new(1.0, 2.0, 0.5).normalize(), 1.0);
        let q = extract_rotation(&a, start, 50);
        assert!(q.dot(r).abs() > 1.0 - 1e-5, "{q:?} vs {r:?}");
    }

    #[test]
    fn regularised_inverse_is_exact_when_well_conditioned_and_bounded_when_not() {
        let m = Mat3::from_cols(
            Vec3::new(2.0, 0.3, 0.1),
            Vec3::new(0.3, 1.5, -0.2),
            Vec3::new(0.1, -0.2, 1.0),
        );
        let (l, clamped) = regularised_inverse(&m);
        assert!(!clamped);
        assert!((l * m - Mat3::IDENTITY).abs_diff_eq(Mat3::ZERO, 1e-5));
        // A flat neighbourhood: no extent along z.
        let flat = Mat3::from_diagonal(Vec3::new(2.0, 1.0, 0.0));
        let (l, clamped) = regularised_inverse(&flat);
        assert!(clamped);
        assert!((l.col(2).z - 1.0 / (CORRECTION_CONDITION * 2.0)).abs() < 1e-3);
        assert!((l.col(0).x - 0.5).abs() < 1e-6);
    }
}
