//! The field of many smooth magnets in O(N log N): a Barnes–Hut octree whose cells carry the
//! multipole moments of their dipoles to second order (issue 24).
//!
//! Beyond the support of every magnet in a cell, the cell's field is that of point dipoles,
//! B_a(x) = Σ_j ∂_a∂_b g(x − x_j) m_jb with g = 1/(4π|r|). About the cell's centre c, with
//! y_j = x_j − c and r = x − c,
//!
//!   B_a = g_ab M⁰_b − g_abc M¹_bc + ½ g_abcd M²_bcd,
//!   M⁰ = Σ m_j,  M¹_bc = Σ m_jb y_jc,  M²_bcd = Σ m_jb y_jc y_jd,
//!
//! whose error falls as (s/|r|)³ for a cell of side s. A cell is taken whole when s/|r| < θ (the
//! opening parameter) and no point of it lies within the support 2h̃ of x; otherwise its children
//! are visited, and a leaf's magnets are summed exactly with the smooth kernel. Each target walks
//! the tree in a fixed order, so the field does not depend on the thread count.

use rayon::prelude::*;

use glam::{DMat3, DVec3};

use super::field_of;

/// Most magnets in a leaf.
const LEAF: usize = 16;

/// The opening parameter θ a scene gets by default.
pub const DEFAULT_OPENING: f64 = 0.5;

/// A cube of the octree: its magnets are `order[start..end]`; children (if any) are
/// `nodes[first..first + count]`.
#[derive(Clone, Debug)]
struct Node {
    centre: DVec3,
    side: f64,
    start: u32,
    end: u32,
    first: u32,
    count: u32,
}

/// Moments of one cell about its centre.
#[derive(Clone, Copy, Debug, Default)]
struct Moments {
    m0: DVec3,
    /// Element (b, c) is Σ m_b y_c.
    m1: DMat3,
    /// m2[b] is Σ m_b y ⊗ y.
    m2: [DMat3; 3],
}

/// The octree over a fixed set of positions; the moments are set per evaluation.
#[derive(Clone, Debug)]
pub struct Tree {
    nodes: Vec<Node>,
    order: Vec<u32>,
    x: Vec<DVec3>,
}

impl Tree {
    /// The octree of the points `x` (cells split until they hold at most [`LEAF`]).
    pub fn new(x: &[DVec3]) -> Self {
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for &p in x {
            lo = lo.min(p);
            hi = hi.max(p);
        }
        let side = if x.is_empty() {
            1.0
        } else {
            (hi - lo).max_element().max(1e-12) * (1.0 + 1e-9)
        };
        let mut tree = Tree {
            nodes: vec![Node {
                centre: (lo + hi) * 0.5,
                side,
                start: 0,
                end: x.len() as u32,
                first: 0,
                count: 0,
            }],
            order: (0..x.len() as u32).collect(),
            x: x.to_vec(),
        };
        // Breadth-first: children of a node are contiguous.
        let mut k = 0;
        while k < tree.nodes.len() {
            tree.split(k);
            k += 1;
        }
        tree
    }

    fn split(&mut self, k: usize) {
        let Node {
            centre,
            side,
            start,
            end,
            ..
        } = self.nodes[k].clone();
        if (end - start) as usize <= LEAF || side < 1e-12 {
            return;
        }
        let octant = |p: DVec3| -> usize {
            (p.x >= centre.x) as usize
                | ((p.y >= centre.y) as usize) << 1
                | ((p.z >= centre.z) as usize) << 2
        };
        let range = &mut self.order[start as usize..end as usize];
        // A stable sort by octant keeps the order deterministic.
        range.sort_by_key(|&i| octant(self.x[i as usize]));
        let first = self.nodes.len() as u32;
        let mut at = start;
        for o in 0..8 {
            let n = self.order[at as usize..end as usize]
                .iter()
                .take_while(|&&i| octant(self.x[i as usize]) == o)
                .count() as u32;
            if n == 0 {
                continue;
            }
            let offset = DVec3::new(
                if o & 1 != 0 { 0.25 } else { -0.25 },
                if o & 2 != 0 { 0.25 } else { -0.25 },
                if o & 4 != 0 { 0.25 } else { -0.25 },
            ) * side;
            self.nodes.push(Node {
                centre: centre + offset,
                side: 0.5 * side,
                start: at,
                end: at + n,
                first: 0,
                count: 0,
            });
            at += n;
        }
        let count = self.nodes.len() as u32 - first;
        self.nodes[k].first = first;
        self.nodes[k].count = count;
    }

    /// Each cell's moments of the moments `m`.
    fn moments(&self, m: &[DVec3]) -> Vec<Moments> {
        self.nodes
            .par_iter()
            .map(|node| {
                let mut out = Moments::default();
                for &i in &self.order[node.start as usize..node.end as usize] {
                    let (mi, y) = (m[i as usize], self.x[i as usize] - node.centre);
                    out.m0 += mi;
                    out.m1 += DMat3::from_cols(mi * y.x, mi * y.y, mi * y.z);
                    let yy = DMat3::from_cols(y * y.x, y * y.y, y * y.z);
                    for b in 0..3 {
                        out.m2[b] += yy * mi[b];
                    }
                }
                out
            })
            .collect()
    }

    /// (K m)_i at each of the tree's points: the smooth-magnet field of all moments `m`, with
    /// opening parameter `opening` and smoothing length `ht`.
    pub fn field(&self, m: &[DVec3], ht: f64, opening: f64) -> Vec<DVec3> {
        let moments = self.moments(m);
        let support = 2.0 * ht;
        // Targets and leaf sources in tree order: neighbouring targets walk the same cells.
        let xs: Vec<DVec3> = self.order.iter().map(|&i| self.x[i as usize]).collect();
        let ms: Vec<DVec3> = self.order.iter().map(|&i| m[i as usize]).collect();
        let sorted: Vec<DVec3> = xs
            .par_iter()
            .map_init(Vec::new, |stack, &x| {
                let mut sum = DVec3::ZERO;
                stack.clear();
                stack.push(0u32);
                while let Some(k) = stack.pop() {
                    let node = &self.nodes[k as usize];
                    let r = x - node.centre;
                    // Distance from x to the nearest point of the cube.
                    let gap = (r.abs() - DVec3::splat(0.5 * node.side))
                        .max(DVec3::ZERO)
                        .length();
                    if gap > support && node.side < opening * r.length() {
                        sum += expansion(r, &moments[k as usize]);
                    } else if node.count == 0 {
                        let range = node.start as usize..node.end as usize;
                        for (&xj, &mj) in xs[range.clone()].iter().zip(&ms[range]) {
                            if mj != DVec3::ZERO {
                                sum += field_of(x - xj, mj, ht);
                            }
                        }
                    } else {
                        // Children pushed last-first: visited in index order.
                        stack.extend((node.first..node.first + node.count).rev());
                    }
                }
                sum
            })
            .collect();
        let mut out = vec![DVec3::ZERO; self.x.len()];
        for (&i, &f) in self.order.iter().zip(&sorted) {
            out[i as usize] = f;
        }
        out
    }
}

/// The field at r (from the cell's centre) of a cell's moments, to second order.
fn expansion(r: DVec3, c: &Moments) -> DVec3 {
    let k = 1.0 / (4.0 * std::f64::consts::PI);
    let r2 = r.length_squared();
    let len = r2.sqrt();
    let (r5, r7, r9) = (r2 * r2 * len, r2 * r2 * r2 * len, r2 * r2 * r2 * r2 * len);
    // g_ab M⁰_b.
    let order0 = (r * (3.0 * r.dot(c.m0)) - c.m0 * r2) / r5;
    // g_abc M¹_bc.
    let m1 = c.m1;
    let trace1 = m1.x_axis.x + m1.y_axis.y + m1.z_axis.z;
    let order1 = -(r * (15.0 * r.dot(m1 * r))
        - (r * trace1 + m1.transpose() * r + m1 * r) * (3.0 * r2))
        / r7;
    // g_abcd M²_bcd (M²_b symmetric).
    let m2 = &c.m2;
    let t = DVec3::new(trace(&m2[0]), trace(&m2[1]), trace(&m2[2]));
    let m2r = [m2[0] * r, m2[1] * r, m2[2] * r];
    let s3 = r.x * r.dot(m2r[0]) + r.y * r.dot(m2r[1]) + r.z * r.dot(m2r[2]);
    let w = m2r[0].x + m2r[1].y + m2r[2].z;
    let v = m2r[0] * r.x + m2r[1] * r.y + m2r[2] * r.z;
    let q = DVec3::new(r.dot(m2r[0]), r.dot(m2r[1]), r.dot(m2r[2]));
    // p_a = Σ_b (M²_b)_ab: row a of M²_b, column b.
    let p = DVec3::new(
        m2[0].x_axis.x + m2[1].y_axis.x + m2[2].z_axis.x,
        m2[0].x_axis.y + m2[1].y_axis.y + m2[2].z_axis.y,
        m2[0].x_axis.z + m2[1].y_axis.z + m2[2].z_axis.z,
    );
    let order2 = (r * (105.0 * s3) - (r * (r.dot(t) + 2.0 * w) + v * 2.0 + q) * (15.0 * r2)
        + (t + p * 2.0) * (3.0 * r2 * r2))
        / r9;
    (order0 - order1 + order2 * 0.5) * k
}

fn trace(m: &DMat3) -> f64 {
    m.x_axis.x + m.y_axis.y + m.z_axis.z
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic pseudo-random numbers in [−0.5, 0.5).
    fn noise(i: usize, salt: u64) -> f64 {
        let mut z = (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ salt;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    // A cluster's expansion against the direct sum of its point dipoles: the error falls as
    // (s/r)³, by 7.6–7.9× each time r doubles (4× would mean the second-order term is wrong);
    // 4.3e-3 at s/r = 0.25.
    #[test]
    fn the_expansion_converges_at_third_order() {
        let (x, m): (Vec<DVec3>, Vec<DVec3>) = (0..20)
            .map(|i| {
                (
                    DVec3::new(noise(i, 1), noise(i, 2), noise(i, 3)) * 0.1,
                    DVec3::new(noise(i, 4), 1.0 + noise(i, 5), noise(i, 6)),
                )
            })
            .unzip();
        let mut c = Moments::default();
        for (&y, &mi) in x.iter().zip(&m) {
            c.m0 += mi;
            c.m1 += DMat3::from_cols(mi * y.x, mi * y.y, mi * y.z);
            for b in 0..3 {
                c.m2[b] += DMat3::from_cols(y * y.x, y * y.y, y * y.z) * mi[b];
            }
        }
        let direction = DVec3::new(0.3, 0.8, -0.5).normalize();
        let error = |dist: f64| {
            let r = direction * dist;
            let exact: DVec3 = x
                .iter()
                .zip(&m)
                .map(|(&y, &mi)| field_of(r - y, mi, 1e-6))
                .sum();
            (expansion(r, &c) - exact).length() / exact.length()
        };
        let errors: Vec<f64> = [0.4, 0.8, 1.6].iter().map(|&r| error(r)).collect();
        assert!(errors[0] < 1e-2, "{errors:?}");
        assert!(
            errors[1] < errors[0] / 7.0 && errors[2] < errors[1] / 7.0,
            "{errors:?}"
        );
    }

    // The tree's field against the direct sum on a 20 000-magnet blob with varied moments, at
    // the default opening parameter: RMS relative error below 1 %.
    #[test]
    fn the_tree_field_matches_the_direct_sum() {
        let d = 0.001;
        let mut x = Vec::new();
        let k = 17i32;
        for i in -k..=k {
            for j in -k..=k {
                for l in -k..=k {
                    let p = DVec3::new(i as f64, j as f64, l as f64) * d;
                    if p.length() <= k as f64 * d && x.len() < 20_000 {
                        x.push(p);
                    }
                }
            }
        }
        let n = x.len();
        assert!(n > 19_000, "{n}");
        let m: Vec<DVec3> = (0..n)
            .map(|i| {
                DVec3::new(
                    0.2 * noise(i, 7),
                    1.0 + 0.3 * noise(i, 8),
                    0.2 * noise(i, 9),
                ) * 1e-5
            })
            .collect();
        let tree = Tree::new(&x);
        let fast = tree.field(&m, d, DEFAULT_OPENING);
        let mut exact = vec![DVec3::ZERO; n];
        super::super::direct_field(&x, &m, d, &mut exact);
        let (err, norm) = fast.iter().zip(&exact).fold((0.0, 0.0), |(e, s), (a, b)| {
            (e + (*a - *b).length_squared(), s + b.length_squared())
        });
        let rms = (err / norm).sqrt();
        println!("{n} magnets, θ = {DEFAULT_OPENING}: RMS relative error {rms:.2e}");
        assert!(rms < 0.01, "{rms}");
    }
}
