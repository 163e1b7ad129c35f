//! Periodic domain axes.
//!
//! On a periodic axis particles live in `[min, min + length)`: a particle leaving one face comes
//! back through the other. Every particle exists once, so the implicit solves keep one unknown per
//! particle. Neighbours are found across the faces by querying the images of particles near a face
//! (`neighbors`), and every pair vector x_i − x_j is taken to the nearest image (`delta`). A length
//! of at least twice the support radius makes that image unique.

use crate::{Real, Vec3, Vec3A};

/// Which axes wrap, and where.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Periodic {
    /// Lower face of each periodic axis (m); 0 on open axes.
    min: Vec3,
    /// Period L of each periodic axis (m); 0 on open axes.
    length: Vec3,
    /// 1/L on periodic axes, 0 on open ones.
    inv_length: Vec3,
    any: bool,
}

impl Periodic {
    /// No periodic axis.
    pub fn none() -> Self {
        Self::default()
    }

    /// Axis `a` wraps over `[lo, hi)` where `axes[a] = Some((lo, hi))`.
    pub fn new(axes: [Option<(Real, Real)>; 3]) -> Self {
        let mut p = Self::default();
        for (a, axis) in axes.iter().enumerate() {
            if let Some((lo, hi)) = *axis {
                p.min[a] = lo;
                p.length[a] = hi - lo;
                p.inv_length[a] = 1.0 / (hi - lo);
                p.any = true;
            }
        }
        p
    }

    /// Whether any axis wraps.
    #[inline(always)]
    pub fn any(&self) -> bool {
        self.any
    }

    /// Whether axis `a` wraps.
    pub fn is_periodic(&self, a: usize) -> bool {
        self.length[a] > 0.0
    }

    /// Period of axis `a` (m), 0 when open.
    pub fn length(&self, a: usize) -> Real {
        self.length[a]
    }

    /// Lower face of axis `a` (m), 0 when open.
    pub fn min(&self, a: usize) -> Real {
        self.min[a]
    }

    /// a − b, taken to the nearest image on the periodic axes.
    #[inline(always)]
    pub fn delta(&self, a: Vec3, b: Vec3) -> Vec3 {
        let d = a - b;
        if self.any {
            d - self.length * (d * self.inv_length).round()
        } else {
            d
        }
    }

    /// `x` moved into the domain along the periodic axes.
    #[inline(always)]
    pub fn wrap(&self, x: Vec3) -> Vec3 {
        if !self.any {
            return x;
        }
        let mut y = x;
        for a in 0..3 {
            let l = self.length[a];
            if l > 0.0 {
                let lo = self.min[a];
                let mut v = lo + (x[a] - lo).rem_euclid(l);
                // rem_euclid may round up to exactly l.
                if v >= lo + l {
                    v = lo;
                }
                y[a] = v;
            }
        }
        y
    }

    /// Offsets of the images of a query at `q` that can see points within `radius` across a
    /// face: always the zero offset first, then ±L per axis whose face is nearer than `radius`.
    #[inline]
    pub fn images(&self, q: Vec3, radius: Real, out: &mut Vec<Vec3>) {
        out.clear();
        out.push(Vec3::ZERO);
        if !self.any {
            return;
        }
        for a in 0..3 {
            let l = self.length[a];
            if l <= 0.0 {
                continue;
            }
            let shift = if q[a] - self.min[a] < radius {
                l
            } else if self.min[a] + l - q[a] < radius {
                -l
            } else {
                continue;
            };
            for k in 0..out.len() {
                let mut s = out[k];
                s[a] = shift;
                out.push(s);
            }
        }
    }
}

/// How a pair vector x_i − x_j is taken: the hot loops of the iterative solvers are compiled
/// once for open domains ([`Open`], a plain subtraction) and once for periodic ones.
pub trait PairVector: Copy + Sync {
    fn delta(&self, a: Vec3, b: Vec3) -> Vec3;
    /// As `delta`, on 16-byte aligned vectors.
    fn delta_a(&self, a: Vec3A, b: Vec3A) -> Vec3A {
        Vec3A::from(self.delta(Vec3::from(a), Vec3::from(b)))
    }
}

/// No periodic axis: x_i − x_j as it is.
#[derive(Clone, Copy, Debug, Default)]
pub struct Open;

impl PairVector for Open {
    #[inline(always)]
    fn delta(&self, a: Vec3, b: Vec3) -> Vec3 {
        a - b
    }
    #[inline(always)]
    fn delta_a(&self, a: Vec3A, b: Vec3A) -> Vec3A {
        a - b
    }
}

impl PairVector for Periodic {
    #[inline(always)]
    fn delta(&self, a: Vec3, b: Vec3) -> Vec3 {
        Periodic::delta(self, a, b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_image_and_wrap() {
        let p = Periodic::new([Some((0.0, 1.0)), None, Some((-0.5, 0.5))]);
        let d = p.delta(Vec3::new(0.95, 3.0, 0.45), Vec3::new(0.05, 1.0, -0.45));
        assert!((d - Vec3::new(-0.1, 2.0, -0.1)).length() < 1e-6, "{d}");
        let w = p.wrap(Vec3::new(1.25, 7.0, -0.75));
        assert!((w - Vec3::new(0.25, 7.0, 0.25)).length() < 1e-6, "{w}");
        assert!(p.wrap(Vec3::new(-1e-9, 0.0, 0.0)).x < 1.0);
        let open = Periodic::none();
        assert_eq!(open.delta(Vec3::X, Vec3::Y), Vec3::X - Vec3::Y);
    }

    #[test]
    fn images_near_a_corner() {
        let p = Periodic::new([Some((0.0, 1.0)), Some((0.0, 1.0)), None]);
        let mut out = Vec::new();
        p.images(Vec3::new(0.05, 0.97, 0.0), 0.1, &mut out);
        assert_eq!(
            out,
            vec![
                Vec3::ZERO,
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(0.0, -1.0, 0.0),
                Vec3::new(1.0, -1.0, 0.0)
            ]
        );
        p.images(Vec3::new(0.5, 0.5, 0.0), 0.1, &mut out);
        assert_eq!(out, vec![Vec3::ZERO]);
    }
}
