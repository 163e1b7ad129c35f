//! SPH kernels in 3D, all parameterised by the support radius `h` (W = 0 for r ≥ h).
//!
//! Constants follow METHODS.md §1 (SPlisHSPlasH conventions); each kernel is normalised so that
//! ∫ W dV = 1, which the tests check by quadrature.

use crate::{Real, Vec3, PI};

/// A radial smoothing kernel W(x) = w(|x|) with compact support.
pub trait Kernel: Copy + Send + Sync {
    /// Support radius h.
    fn support(&self) -> Real;
    /// w(r).
    fn w(&self, r: Real) -> Real;
    /// dw/dr.
    fn dw(&self, r: Real) -> Real;

    /// W(x).
    #[inline(always)]
    fn value(&self, x: Vec3) -> Real {
        self.w(x.length())
    }
    /// ∇W(x) = w'(|x|) x/|x|; zero at the origin and outside the support (where every
    /// kernel's w' is zero). Branch-free: |x| is floored at 1e-9 m, so x = 0 gives 0.
    #[inline(always)]
    fn grad(&self, x: Vec3) -> Vec3 {
        let r = x.length();
        x * (self.dw(r) / r.max(1e-9))
    }
    /// W(0), the self contribution.
    #[inline(always)]
    fn w_zero(&self) -> Real {
        self.w(0.0)
    }
}

/// Cubic spline (Monaghan's M4 rescaled to support h).
#[derive(Clone, Copy, Debug)]
pub struct CubicSpline {
    h: Real,
    inv_h: Real,
    sigma: Real,
}

impl CubicSpline {
    pub fn new(h: Real) -> Self {
        Self {
            h,
            inv_h: 1.0 / h,
            sigma: 8.0 / (PI * h * h * h),
        }
    }
}

impl Kernel for CubicSpline {
    #[inline(always)]
    fn support(&self) -> Real {
        self.h
    }
    /// As truncated powers, branch-free: w = σ (2 (1 − q)₊³ − 8 (½ − q)₊³), which is
    /// σ (6q³ − 6q² + 1) for q ≤ ½ and 2σ (1 − q)³ for ½ < q ≤ 1. The pair loops that evaluate
    /// it millions of times per step then have no data-dependent branch to mispredict.
    #[inline(always)]
    fn w(&self, r: Real) -> Real {
        let q = r * self.inv_h;
        let a = (1.0 - q).max(0.0);
        let b = (0.5 - q).max(0.0);
        self.sigma * (2.0 * a * a * a - 8.0 * b * b * b)
    }
    /// dw/dr = (σ/h) (24 (½ − q)₊² − 6 (1 − q)₊²).
    #[inline(always)]
    fn dw(&self, r: Real) -> Real {
        let q = r * self.inv_h;
        let a = (1.0 - q).max(0.0);
        let b = (0.5 - q).max(0.0);
        self.sigma * self.inv_h * (24.0 * b * b - 6.0 * a * a)
    }
}

/// Wendland C2 ("quintic"): no pairing instability, for larger neighbourhoods.
#[derive(Clone, Copy, Debug)]
pub struct WendlandC2 {
    h: Real,
    inv_h: Real,
    sigma: Real,
}

impl WendlandC2 {
    pub fn new(h: Real) -> Self {
        Self {
            h,
            inv_h: 1.0 / h,
            sigma: 21.0 / (2.0 * PI * h * h * h),
        }
    }
}

impl Kernel for WendlandC2 {
    #[inline(always)]
    fn support(&self) -> Real {
        self.h
    }
    #[inline(always)]
    fn w(&self, r: Real) -> Real {
        let q = r * self.inv_h;
        if q >= 1.0 {
            return 0.0;
        }
        let t = 1.0 - q;
        self.sigma * t * t * t * t * (1.0 + 4.0 * q)
    }
    #[inline(always)]
    fn dw(&self, r: Real) -> Real {
        let q = r * self.inv_h;
        if q >= 1.0 {
            return 0.0;
        }
        let t = 1.0 - q;
        -20.0 * self.sigma * self.inv_h * q * t * t * t
    }
}

/// Müller et al. 2003 poly6: for densities and colour fields only (its gradient vanishes at 0).
#[derive(Clone, Copy, Debug)]
pub struct Poly6 {
    h: Real,
    h2: Real,
    sigma: Real,
}

impl Poly6 {
    pub fn new(h: Real) -> Self {
        Self {
            h,
            h2: h * h,
            sigma: 315.0 / (64.0 * PI * h.powi(9)),
        }
    }
}

impl Kernel for Poly6 {
    #[inline(always)]
    fn support(&self) -> Real {
        self.h
    }
    #[inline(always)]
    fn w(&self, r: Real) -> Real {
        if r >= self.h {
            return 0.0;
        }
        let t = self.h2 - r * r;
        self.sigma * t * t * t
    }
    #[inline(always)]
    fn dw(&self, r: Real) -> Real {
        if r >= self.h {
            return 0.0;
        }
        let t = self.h2 - r * r;
        -6.0 * self.sigma * t * t * r
    }
}

/// Müller et al. 2003 spiky: pressure gradients (non-vanishing gradient near 0 repels).
#[derive(Clone, Copy, Debug)]
pub struct Spiky {
    h: Real,
    sigma: Real,
}

impl Spiky {
    pub fn new(h: Real) -> Self {
        Self {
            h,
            sigma: 15.0 / (PI * h.powi(6)),
        }
    }
}

impl Kernel for Spiky {
    #[inline(always)]
    fn support(&self) -> Real {
        self.h
    }
    #[inline(always)]
    fn w(&self, r: Real) -> Real {
        if r >= self.h {
            return 0.0;
        }
        let t = self.h - r;
        self.sigma * t * t * t
    }
    #[inline(always)]
    fn dw(&self, r: Real) -> Real {
        if r >= self.h {
            return 0.0;
        }
        let t = self.h - r;
        -3.0 * self.sigma * t * t
    }
}

/// Müller et al. 2003 viscosity kernel: its Laplacian 45/(π h⁶)(h − r) is positive everywhere.
#[derive(Clone, Copy, Debug)]
pub struct ViscosityKernel {
    h: Real,
    sigma: Real,
}

impl ViscosityKernel {
    pub fn new(h: Real) -> Self {
        Self {
            h,
            sigma: 15.0 / (2.0 * PI * h * h * h),
        }
    }
    /// ∇²W(r) = 45/(π h⁶)(h − r) for r < h.
    #[inline(always)]
    pub fn laplacian(&self, r: Real) -> Real {
        if r >= self.h {
            0.0
        } else {
            45.0 / (PI * self.h.powi(6)) * (self.h - r)
        }
    }
}

impl Kernel for ViscosityKernel {
    #[inline(always)]
    fn support(&self) -> Real {
        self.h
    }
    /// w(r) = σ(−r³/(2h³) + r²/h² + h/(2r) − 1); it diverges at r = 0, so w(0) returns the limit of
    /// the other kernels' role as "self contribution": this kernel is only used for its Laplacian.
    #[inline(always)]
    fn w(&self, r: Real) -> Real {
        if r >= self.h {
            return 0.0;
        }
        let r = r.max(1e-6 * self.h);
        let q = r / self.h;
        self.sigma * (-0.5 * q * q * q + q * q + 0.5 / q - 1.0)
    }
    #[inline(always)]
    fn dw(&self, r: Real) -> Real {
        if r >= self.h {
            return 0.0;
        }
        let r = r.max(1e-6 * self.h);
        let q = r / self.h;
        self.sigma / self.h * (-1.5 * q * q + 2.0 * q - 0.5 / (q * q))
    }
}

/// The kernel a scene chose for densities and pressure forces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KernelKind {
    CubicSpline,
    WendlandC2,
}

/// Run `$body` with `$k` bound to the kernel `$kind` names at support `$h`: the body is compiled
/// once per kernel, so the pair loops inside it call the kernel without a branch.
///
/// `with_kernel!(ctx.kernel, ctx.support, |k| accelerate(k, ...))`
#[macro_export]
macro_rules! with_kernel {
    ($kind:expr, $h:expr, |$k:ident| $body:expr) => {
        match $kind {
            $crate::kernel::KernelKind::CubicSpline => {
                let $k = &$crate::kernel::CubicSpline::new($h);
                $body
            }
            $crate::kernel::KernelKind::WendlandC2 => {
                let $k = &$crate::kernel::WendlandC2::new($h);
                $body
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ∫ W dV by midpoint quadrature on a cube around the origin, in f64.
    fn integral<K: Kernel>(k: &K, n: usize) -> f64 {
        let h = k.support() as f64;
        let dx = 2.0 * h / n as f64;
        let mut s = 0.0;
        for i in 0..n {
            for j in 0..n {
                for l in 0..n {
                    let p = |a: usize| -h + (a as f64 + 0.5) * dx;
                    let r = (p(i).powi(2) + p(j).powi(2) + p(l).powi(2)).sqrt();
                    s += k.w(r as Real) as f64;
                }
            }
        }
        s * dx * dx * dx
    }

    // Normalisation: ∫W dV = 1 within 1e-3 (quadrature error at 160³ points is ~1e-5).
    #[test]
    fn kernels_are_normalised() {
        let h = 0.1;
        assert!((integral(&CubicSpline::new(h), 160) - 1.0).abs() < 1e-3);
        assert!((integral(&WendlandC2::new(h), 160) - 1.0).abs() < 1e-3);
        assert!((integral(&Poly6::new(h), 160) - 1.0).abs() < 1e-3);
        assert!((integral(&Spiky::new(h), 160) - 1.0).abs() < 1e-3);
    }

    // The viscosity kernel is singular at 0 (h/2r), so integrate radially: 4π ∫ w r² dr.
    #[test]
    fn viscosity_kernel_is_normalised() {
        let h = 0.1f64;
        let k = ViscosityKernel::new(h as Real);
        let n = 20000;
        let dr = h / n as f64;
        let s: f64 = (0..n)
            .map(|i| {
                let r = (i as f64 + 0.5) * dr;
                4.0 * std::f64::consts::PI * r * r * k.w(r as Real) as f64 * dr
            })
            .sum();
        assert!((s - 1.0).abs() < 1e-3, "{s}");
    }

    fn check_support_symmetry_gradient<K: Kernel>(k: &K) {
        let h = k.support();
        // Compact support: zero on and beyond h.
        for r in [h, 1.0001 * h, 2.0 * h] {
            assert_eq!(k.w(r), 0.0);
            assert_eq!(k.grad(Vec3::new(r, 0.0, 0.0)), Vec3::ZERO);
        }
        let dirs = [
            Vec3::new(0.3, -0.2, 0.5),
            Vec3::new(-0.1, 0.7, 0.2),
            Vec3::new(0.05, 0.05, -0.6),
        ];
        for d in dirs {
            let x = d * h;
            // Symmetry: W(x) = W(-x), ∇W(-x) = -∇W(x).
            assert_eq!(k.value(x), k.value(-x));
            assert_eq!(k.grad(-x), -k.grad(x));
            // Gradient equals a central finite difference; f32 rounding bounds the accuracy to ~1e-3
            // of the gradient scale W(0)/h.
            let eps = 1e-3 * h;
            let scale = k.w_zero() / h;
            let g = k.grad(x);
            for axis in 0..3 {
                let mut e = Vec3::ZERO;
                e[axis] = eps;
                let fd = (k.value(x + e) - k.value(x - e)) / (2.0 * eps);
                assert!(
                    (fd - g[axis]).abs() < 2e-3 * scale,
                    "axis {axis}: fd {fd} vs {}",
                    g[axis]
                );
            }
        }
    }

    #[test]
    fn support_symmetry_and_gradient() {
        let h = 0.05;
        check_support_symmetry_gradient(&CubicSpline::new(h));
        check_support_symmetry_gradient(&WendlandC2::new(h));
        check_support_symmetry_gradient(&Poly6::new(h));
        check_support_symmetry_gradient(&Spiky::new(h));
    }

    #[test]
    fn viscosity_kernel_gradient_and_laplacian() {
        let h = 0.05;
        let k = ViscosityKernel::new(h);
        assert_eq!(k.laplacian(h), 0.0);
        // Finite-difference dw/dr away from the singular origin, relative 1e-2 in f32.
        for q in [0.3, 0.5, 0.8] {
            let r = q * h;
            let eps = 1e-3 * h;
            let fd = (k.w(r + eps) - k.w(r - eps)) / (2.0 * eps);
            assert!((fd - k.dw(r)).abs() < 1e-2 * k.dw(r).abs(), "q {q}");
            // Radial Laplacian w'' + 2w'/r against the closed form.
            let lap = (k.dw(r + eps) - k.dw(r - eps)) / (2.0 * eps) + 2.0 * k.dw(r) / r;
            assert!(
                (lap - k.laplacian(r)).abs() < 2e-2 * k.laplacian(r),
                "q {q}: {lap}"
            );
        }
    }

    // A full cubic lattice of spacing d with h = 2d sums to Σ d³ W ≈ 1 (METHODS.md §0).
    #[test]
    fn lattice_sum_is_one() {
        let d = 0.01;
        let k = CubicSpline::new(2.0 * d);
        let mut s = 0.0;
        for i in -3..=3 {
            for j in -3..=3 {
                for l in -3..=3 {
                    s += d * d * d * k.value(Vec3::new(i as Real, j as Real, l as Real) * d);
                }
            }
        }
        assert!((s - 1.0).abs() < 5e-3, "{s}");
    }
}
