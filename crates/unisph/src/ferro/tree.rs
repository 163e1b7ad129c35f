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

/// The opening parameter θ a scene gets by default. RMS relative error from the direct sums
/// and time on a 20 000-magnet blob (this file's test, 2 threads): θ = 0.5: field 4.3e-4
/// (0.27 s), force 1.4e-3 (0.70 s); 0.6: 9.1e-4 (0.21 s), 3.4e-3 (0.50 s); 0.7: 1.8e-3
/// (0.17 s), 6.0e-3 (0.47 s); 0.8: 4.5e-3 (0.12 s), 1.7e-2 (0.44 s). The force's near field
/// reaches 4h̃, twice the field's, so a larger θ saves it little.
pub const DEFAULT_OPENING: f64 = 0.6;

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
    /// Index of the point at each place of the tree order.
    order: Vec<u32>,
    /// The points, by index while the tree is built, then in tree order.
    x: Vec<DVec3>,
}

impl Tree {
    /// The octree of the points `x` at spacing `spacing` (cells split until they hold at most
    /// [`LEAF`]). The root's side is `spacing` × 2^k, so that at any N a cell of side
    /// 2 × `spacing` holds about 8 points at that spacing and its parent 64: the leaves, and the
    /// time per point, are alike from one N to the next.
    pub fn new(x: &[DVec3], spacing: f64) -> Self {
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for &p in x {
            lo = lo.min(p);
            hi = hi.max(p);
        }
        let extent = if x.is_empty() {
            1.0
        } else {
            (hi - lo).max_element().max(1e-12) * (1.0 + 1e-9)
        };
        let mut side = if spacing > 0.0 && spacing.is_finite() {
            spacing
        } else {
            extent
        };
        while side < extent {
            side *= 2.0;
        }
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
        tree.x = tree.order.iter().map(|&i| x[i as usize]).collect();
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

    /// Each cell's moments of the moments `m` (in tree order).
    fn moments(&self, m: &[DVec3]) -> Vec<Moments> {
        self.nodes
            .par_iter()
            .map(|node| {
                let mut out = Moments::default();
                let range = node.start as usize..node.end as usize;
                for (&mi, &x) in m[range.clone()].iter().zip(&self.x[range]) {
                    let y = x - node.centre;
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

    /// How many points.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// (K m)_i at each of the tree's points: the smooth-magnet field of all moments `m`, with
    /// opening parameter `opening` and smoothing length `ht`.
    pub fn field(&self, m: &[DVec3], ht: f64, opening: f64) -> Vec<DVec3> {
        self.field_at(m, ht, opening, self.len())
    }

    /// [`Tree::field`] at the points of index below `targets` only.
    pub fn field_at(&self, m: &[DVec3], ht: f64, opening: f64, targets: usize) -> Vec<DVec3> {
        self.walk(
            m,
            2.0 * ht,
            opening,
            targets,
            |x, _, far, sources| match far {
                Some(c) => expansion(x, c),
                None => sources
                    .filter(|&(_, mj)| mj != DVec3::ZERO)
                    .map(|(xj, mj)| field_of(x - xj, mj, ht))
                    .sum(),
            },
        )
    }

    /// The Kelvin force between the magnets of moments `m` on each of the tree's points: the
    /// smooth magnets' pair force within reach of a cell, its first-order expansion beyond.
    pub fn forces(&self, m: &[DVec3], ht: f64, opening: f64) -> Vec<DVec3> {
        self.forces_at(m, ht, opening, self.len())
    }

    /// [`Tree::forces`] on the points of index below `targets` only.
    pub fn forces_at(&self, m: &[DVec3], ht: f64, opening: f64, targets: usize) -> Vec<DVec3> {
        self.walk(m, 4.0 * ht, opening, targets, |x, t, far, sources| {
            if t == DVec3::ZERO {
                return DVec3::ZERO;
            }
            match far {
                Some(c) => force_expansion(x, c, t),
                None => sources
                    .filter(|&(_, s)| s != DVec3::ZERO)
                    .map(|(xj, s)| super::kelvin::pair_force(x - xj, s, t, ht))
                    .sum(),
            }
        })
    }

    /// For each target sum `visit` over the cells it takes whole, `visit(r, m_i, Some(moments),
    /// ∅)` with r from the cell's centre, and over the leaves it opens, `visit(x_i, m_i, None,
    /// the leaf's (x_j, m_j))` (the target itself included: its pair terms vanish). The targets
    /// of one leaf walk the tree together: a cell is taken whole when no point of it lies within
    /// `reach` of the leaf's cube and its side is below `opening` × the least distance from a
    /// point of that cube to the cell's centre. Only the points of index below `targets` are
    /// summed for (the others are sources only).
    fn walk<F>(&self, m: &[DVec3], reach: f64, opening: f64, targets: usize, visit: F) -> Vec<DVec3>
    where
        F: Fn(DVec3, DVec3, Option<&Moments>, &mut dyn Iterator<Item = (DVec3, DVec3)>) -> DVec3
            + Sync,
    {
        let ms: Vec<DVec3> = self.order.iter().map(|&i| m[i as usize]).collect();
        let moments = self.moments(&ms);
        let xs = &self.x;
        let wanted = |k: usize| (self.order[k] as usize) < targets;
        let leaves: Vec<&Node> = self
            .nodes
            .iter()
            .filter(|n| n.count == 0 && (n.start as usize..n.end as usize).any(wanted))
            .collect();
        let sums: Vec<Vec<DVec3>> = leaves
            .par_iter()
            .map_init(Vec::new, |stack, leaf| {
                let targets = leaf.start as usize..leaf.end as usize;
                let mut sum = vec![DVec3::ZERO; targets.len()];
                let radius = 0.5 * 3f64.sqrt() * leaf.side;
                stack.clear();
                stack.push(0u32);
                while let Some(c) = stack.pop() {
                    let node = &self.nodes[c as usize];
                    let between = leaf.centre - node.centre;
                    // Distance between the nearest points of the two cubes.
                    let gap = (between.abs() - DVec3::splat(0.5 * (node.side + leaf.side)))
                        .max(DVec3::ZERO)
                        .length();
                    if gap > reach && node.side < opening * (between.length() - radius) {
                        let cell = Some(&moments[c as usize]);
                        for (s, k) in sum.iter_mut().zip(targets.clone()).filter(|p| wanted(p.1)) {
                            *s += visit(xs[k] - node.centre, ms[k], cell, &mut std::iter::empty());
                        }
                    } else if node.count == 0 {
                        let range = node.start as usize..node.end as usize;
                        for (s, k) in sum.iter_mut().zip(targets.clone()).filter(|p| wanted(p.1)) {
                            let mut sources = xs[range.clone()]
                                .iter()
                                .copied()
                                .zip(ms[range.clone()].iter().copied());
                            *s += visit(xs[k], ms[k], None, &mut sources);
                        }
                    } else {
                        // Children pushed last-first: visited in index order.
                        stack.extend((node.first..node.first + node.count).rev());
                    }
                }
                sum
            })
            .collect();
        // Leaves hold the tree order's ranges in node order, not in range order.
        let mut sorted = vec![DVec3::ZERO; xs.len()];
        for (leaf, sum) in leaves.iter().zip(&sums) {
            sorted[leaf.start as usize..leaf.end as usize].copy_from_slice(sum);
        }
        let mut out = vec![DVec3::ZERO; targets.min(self.x.len())];
        for (&i, &f) in self.order.iter().zip(&sorted) {
            if let Some(o) = out.get_mut(i as usize) {
                *o = f;
            }
        }
        out
    }
}

/// The field at r (from the cell's centre) of a cell's moments, to second order.
fn expansion(r: DVec3, c: &Moments) -> DVec3 {
    let r2 = r.length_squared();
    let r5 = r2 * r2 * r2.sqrt();
    // g_ab M⁰_b.
    let order0 = (r * (3.0 * r.dot(c.m0)) - c.m0 * r2) / r5;
    (order0 - third(r, &c.m1) + fourth(r, &c.m2) * 0.5) / (4.0 * std::f64::consts::PI)
}

/// The Kelvin force μ₀ ∇(t·B) at r on a magnet of moment `t` from a cell's moments, to second
/// order: μ₀ (g_eab t_a M⁰_b − g_eabc t_a M¹_bc + ½ g_eabcd t_a M²_bcd).
fn force_expansion(r: DVec3, c: &Moments, t: DVec3) -> DVec3 {
    let outer = DMat3::from_cols(t * c.m0.x, t * c.m0.y, t * c.m0.z);
    // g is symmetric, so M¹ enters symmetrised in (b, c).
    let sym = (c.m1 + c.m1.transpose()) * 0.5;
    let spread = [sym * t.x, sym * t.y, sym * t.z];
    (third(r, &outer) - fourth(r, &spread) + fifth(r, t, &c.m2) * 0.5)
        * (super::kelvin::MU0 / (4.0 * std::f64::consts::PI))
}

/// 4π g_abc M_bc with g = 1/(4π|r|): −[15 r_a (r·M r) − 3r² (r_a tr M + (Mᵀ r)_a + (M r)_a)]/r⁷.
fn third(r: DVec3, m: &DMat3) -> DVec3 {
    let r2 = r.length_squared();
    let r7 = r2 * r2 * r2 * r2.sqrt();
    -(r * (15.0 * r.dot(*m * r)) - (r * trace(m) + m.transpose() * r + *m * r) * (3.0 * r2)) / r7
}

/// The contractions of r with a cell's second moments M_b = `m[b]` (symmetric) that the
/// fourth and fifth derivatives of g need.
struct Contractions {
    /// M_b r.
    mr: [DVec3; 3],
    /// S = Σ_b r_b (r·M_b r).
    s: f64,
    /// t_b = tr M_b.
    t: DVec3,
    /// w = Σ_b (M_b r)_b.
    w: f64,
    /// v = Σ_b r_b M_b r.
    v: DVec3,
    /// q_a = r·M_a r.
    q: DVec3,
    /// p_a = Σ_b (M_b)_ab.
    p: DVec3,
}

impl Contractions {
    fn of(r: DVec3, m: &[DMat3; 3]) -> Self {
        let mr = [m[0] * r, m[1] * r, m[2] * r];
        Self {
            mr,
            s: r.x * r.dot(mr[0]) + r.y * r.dot(mr[1]) + r.z * r.dot(mr[2]),
            t: DVec3::new(trace(&m[0]), trace(&m[1]), trace(&m[2])),
            w: mr[0].x + mr[1].y + mr[2].z,
            v: mr[0] * r.x + mr[1] * r.y + mr[2] * r.z,
            q: DVec3::new(r.dot(mr[0]), r.dot(mr[1]), r.dot(mr[2])),
            p: m[0].x_axis + m[1].y_axis + m[2].z_axis,
        }
    }
}

/// 4π g_abcd M_bcd for M_b = `m[b]` symmetric:
/// [105 r_a S − 15r² (r_a (r·t + 2w) + 2v_a + q_a) + 3r⁴ (t_a + 2p_a)]/r⁹ ([`Contractions`]).
fn fourth(r: DVec3, m: &[DMat3; 3]) -> DVec3 {
    let r2 = r.length_squared();
    let r9 = r2 * r2 * r2 * r2 * r2.sqrt();
    let Contractions {
        s, t, w, v, q, p, ..
    } = Contractions::of(r, m);
    (r * (105.0 * s) - (r * (r.dot(t) + 2.0 * w) + v * 2.0 + q) * (15.0 * r2)
        + (t + p * 2.0) * (3.0 * r2 * r2))
        / r9
}

/// 4π g_eabcd t_a M_bcd for M_b = `m[b]` symmetric: −[945 r_e (r·t) S − 105 r² P₃ + 15 r⁴ P₁]/r¹¹,
/// P₃ and P₁ the contractions of the terms with one and two Kronecker deltas ([`Contractions`],
/// and R = Σ_b r_b M_b, u_e = t·M_e r, z = Σ_a t_a M_a r; the moment is `t`, the traces `tr`).
fn fifth(r: DVec3, t: DVec3, m: &[DMat3; 3]) -> DVec3 {
    let r2 = r.length_squared();
    let r11 = r2 * r2 * r2 * r2 * r2 * r2.sqrt();
    let Contractions {
        mr,
        s,
        t: tr,
        w,
        v,
        q,
        p,
    } = Contractions::of(r, m);
    let rt = r.dot(t);
    let big_r = m[0] * r.x + m[1] * r.y + m[2] * r.z;
    let u = DVec3::new(t.dot(mr[0]), t.dot(mr[1]), t.dot(mr[2]));
    let z = mr[0] * t.x + mr[1] * t.y + mr[2] * t.z;
    let p3 =
        t * s + (q + v * 2.0) * rt + r * (t.dot(q) + 2.0 * t.dot(v) + rt * (2.0 * w + r.dot(tr)));
    let p1 = r * (t.dot(tr) + 2.0 * t.dot(p))
        + (tr + p * 2.0) * rt
        + t * (r.dot(tr) + 2.0 * w)
        + (big_r * t + u + z) * 2.0;
    -(r * (945.0 * rt * s) - p3 * (105.0 * r2) + p1 * (15.0 * r2 * r2)) / r11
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
        let t = DVec3::new(0.2, 0.9, 0.1);
        let error = |dist: f64| {
            let r = direction * dist;
            let exact: DVec3 = x
                .iter()
                .zip(&m)
                .map(|(&y, &mi)| field_of(r - y, mi, 1e-6))
                .sum();
            let force: DVec3 = x
                .iter()
                .zip(&m)
                .map(|(&y, &mi)| super::super::kelvin::pair_force(r - y, mi, t, 1e-6))
                .sum();
            (
                (expansion(r, &c) - exact).length() / exact.length(),
                (force_expansion(r, &c, t) - force).length() / force.length(),
            )
        };
        let errors: Vec<(f64, f64)> = [0.4, 0.8, 1.6].iter().map(|&r| error(r)).collect();
        println!("{errors:?}");
        assert!(errors[0].0 < 1e-2 && errors[0].1 < 1e-2, "{errors:?}");
        for k in 0..2 {
            assert!(errors[k + 1].0 < errors[k].0 / 7.0, "field {errors:?}");
            assert!(errors[k + 1].1 < errors[k].1 / 7.0, "force {errors:?}");
        }
    }

    /// About 20 000 magnets on a lattice of spacing `d` filling a ball (cut at 20 000), moments
    /// mostly along y.
    fn blob(d: f64) -> (Vec<DVec3>, Vec<DVec3>) {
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
        let m = (0..x.len())
            .map(|i| {
                DVec3::new(
                    0.2 * noise(i, 7),
                    1.0 + 0.3 * noise(i, 8),
                    0.2 * noise(i, 9),
                ) * 1e-5
            })
            .collect();
        (x, m)
    }

    /// RMS of |a − b| over RMS of |b|.
    fn rms(fast: &[DVec3], exact: &[DVec3]) -> f64 {
        let (err, norm) = fast.iter().zip(exact).fold((0.0, 0.0), |(e, s), (a, b)| {
            (e + (*a - *b).length_squared(), s + b.length_squared())
        });
        (err / norm).sqrt()
    }

    // The tree's field and Kelvin force against the direct sums on a 20 000-magnet blob with
    // varied moments, at the default opening parameter: RMS relative error below 1 %.
    #[test]
    fn the_tree_field_and_force_match_the_direct_sums() {
        let d = 0.001;
        let (x, m) = blob(d);
        let n = x.len();
        assert!(n > 19_000, "{n}");
        let tree = Tree::new(&x, d);
        let mut exact = vec![DVec3::ZERO; n];
        super::super::direct_field(&x, &m, d, &mut exact);
        let field = rms(&tree.field(&m, d, DEFAULT_OPENING), &exact);
        let exact = super::super::kelvin::forces(&x, &m, d);
        let force = rms(&tree.forces(&m, d, DEFAULT_OPENING), &exact);
        println!("{n} magnets, θ = {DEFAULT_OPENING}: RMS relative error of the field {field:.2e}, of the force {force:.2e}");
        assert!(field < 0.01, "field {field}");
        assert!(force < 0.01, "force {force}");
    }
}
