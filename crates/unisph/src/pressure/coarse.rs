//! A coarse space for the CG pressure solve (issue #19): the rows of the solve grouped into
//! aggregates, one per cell of side `cell` (two support radii: about 64 particles), and the
//! Galerkin operator E = Zᵀ V A Z of A = −L on them, Z the aggregates' indicator vectors.
//!
//! E comes from one pass over the pairs: −⟨z, L y⟩_V = Σ_k m_k (G z)_k·(G y)_k (G the pressure
//! acceleration, `system.rs`), and (G z_I)_k is nonzero only where k or a neighbour of k is in
//! aggregate I. So each particle adds m_k a_I·a_J to E_IJ for the few aggregates I, J around
//! it. The preconditioner of `krylov.rs` adds Z E⁻¹ Zᵀ V φ to its diagonal one: exact on the
//! aggregates' piecewise constants, which hold the smooth, slowly converging part of the error,
//! among them the uniform pressure level of a fluid that fills its box.

use rayon::prelude::*;

use crate::neighbors::NeighborList;
use crate::parallel::CHUNK;
use crate::periodic::{Open, PairVector};
use crate::pressure::system::PressureSystem;
use crate::{Real, Vec3};

/// Fewest neighbours of a row in an aggregate: rows at the free surface, which the solve often
/// holds at p = 0, are left to the diagonal preconditioner.
const INTERIOR: u32 = crate::pressure::krylov::SURFACE_NEIGHBORS;

/// No aggregate: the row is out of the solve or at the free surface.
pub const NONE: u32 = u32::MAX;

/// The aggregates, E in compressed rows, and the scratch of its solve.
#[derive(Default, Clone)]
pub struct Coarse {
    /// Aggregate of each fluid row, and the rows of each aggregate (from `member_start[a]`).
    pub agg: Vec<u32>,
    member_start: Vec<u32>,
    member: Vec<u32>,
    offsets: Vec<u32>,
    cols: Vec<u32>,
    vals: Vec<f64>,
    inv_diag: Vec<f64>,
    r: Vec<f64>,
    y: Vec<f64>,
    p: Vec<f64>,
    ap: Vec<f64>,
    res: Vec<f64>,
    /// `PressureSystem::builds` when it was built (0: never).
    pub stamp: u64,
}

/// Rows per piece of E's parallel assembly: a piece of Morton-ordered rows touches a few dozen
/// aggregates.
const PIECE: usize = CHUNK;

/// Pieces summed before they are added to E: held all at once, the pieces of a 240 000-particle
/// dam break took 7 MB, 5 % of its peak memory.
const PIECES_HELD: usize = 64;

/// One piece's sums: the aggregates it touched, E's 27 slots around each, pairs across a
/// periodic seam apart.
#[derive(Default)]
struct Piece {
    aggs: Vec<u32>,
    near: Vec<[f64; 27]>,
    far: Vec<((u32, u32), f64)>,
}

impl Piece {
    /// Index of aggregate `a` among the piece's (added if new); `at[a]` holds it while the
    /// piece is summed ([`NONE`] for aggregates it has not touched).
    fn index(&mut self, a: u32, at: &mut [u32]) -> usize {
        match at[a as usize] {
            NONE => {
                at[a as usize] = self.aggs.len() as u32;
                self.aggs.push(a);
                self.near.push([0.0; 27]);
                self.aggs.len() - 1
            }
            k => k as usize,
        }
    }
}

/// Cells to aggregates, with a multiplicative hash: std's SipHash took most of the time of
/// numbering the aggregates.
type CellMap = std::collections::HashMap<[i32; 3], u32, std::hash::BuildHasherDefault<CellHash>>;

#[derive(Default)]
struct CellHash(u64);

impl std::hash::Hasher for CellHash {
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes.chunks(4) {
            let mut word = [0u8; 4];
            word[..b.len()].copy_from_slice(b);
            self.0 = (self.0.rotate_left(21) ^ u32::from_le_bytes(word) as u64)
                .wrapping_mul(0x9e37_79b9_7f4a_7c15);
        }
    }

    fn finish(&self) -> u64 {
        self.0 ^ (self.0 >> 29)
    }
}

/// Entries in a [`Room`]: with cells wider than the support a particle's neighbours span at most two
/// per axis, 8 aggregates; more only across a periodic seam.
const ROOM: usize = 8;

/// The aggregates a particle's pressure acceleration depends on and (G z_I)_k for each; `full`
/// when they did not fit in the room (then they are gathered again into a `Vec`).
#[derive(Clone, Copy)]
struct Room {
    entries: [(u32, Vec3); ROOM],
    len: usize,
    full: bool,
}

impl Default for Room {
    fn default() -> Self {
        Self {
            entries: [(NONE, Vec3::ZERO); ROOM],
            len: 0,
            full: false,
        }
    }
}

impl Room {
    #[inline]
    fn add(&mut self, a: u32, v: Vec3) {
        match self.entries[..self.len].iter_mut().find(|e| e.0 == a) {
            Some(e) => e.1 += v,
            None if self.len < ROOM => {
                self.entries[self.len] = (a, v);
                self.len += 1;
            }
            None => self.full = true,
        }
    }
}

/// Call `add(I, (G z_I)_k)` for particle k's own aggregate and each neighbour's (repeats
/// included; rows in no aggregate left out); returns m_k = V_k ρ₀_k.
fn gather(
    sys: &PressureSystem,
    ff: &NeighborList,
    agg: &[u32],
    k: usize,
    mut add: impl FnMut(u32, Vec3),
) -> f64 {
    let inv_rho0 = sys.inv_rest_density[k];
    if agg[k] != NONE {
        add(agg[k], sys.grad_sum[k] * -inv_rho0);
    }
    let (s, e) = (ff.offsets[k] as usize, ff.offsets[k + 1] as usize);
    let xk = sys.x[k];
    for (&code, &j) in sys.pair_grad[s..e].iter().zip(&ff.indices[s..e]) {
        let sc = code as Real * sys.pair_step;
        let j = j as usize;
        if agg[j] == NONE {
            continue;
        }
        let delta = Vec3::from(if sys.periodic.any() {
            sys.periodic.delta_a(xk, sys.x[j])
        } else {
            Open.delta_a(xk, sys.x[j])
        });
        add(agg[j], delta * (-sc * inv_rho0));
    }
    (sys.volume[k] / inv_rho0) as f64
}

/// Relative residual and iteration cap of the coarse solve.
const INNER_TOLERANCE: f64 = 1e-3;
const INNER_MAX: usize = 200;

/// Aggregates from which the coarse solve's passes run in parallel (240 000 particles make
/// about 3 900, 2 M about 31 000); below, one serial pass each.
const PARALLEL_ROWS: usize = 2048;

/// Run `f(start, a, b)` over the rows of `a` and `b` (`b` may be empty) and sum the pairs it
/// returns: below [`PARALLEL_ROWS`] in one serial call, above in parallel over fixed chunks
/// combined in order (the sums do not depend on the thread count).
fn sums(
    a: &mut [f64],
    b: &mut [f64],
    f: impl Fn(usize, &mut [f64], &mut [f64]) -> (f64, f64) + Sync,
) -> (f64, f64) {
    let m = a.len();
    if m < PARALLEL_ROWS {
        return f(0, a, b);
    }
    let parts: Vec<(f64, f64)> = if b.is_empty() {
        a.par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, a)| f(c * CHUNK, a, &mut []))
            .collect()
    } else {
        a.par_chunks_mut(CHUNK)
            .zip(b.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, (a, b))| f(c * CHUNK, a, b))
            .collect()
    };
    parts
        .iter()
        .fold((0.0, 0.0), |(x, y), &(u, v)| (x + u, y + v))
}

impl Coarse {
    pub fn len(&self) -> usize {
        self.inv_diag.len()
    }

    pub fn is_empty(&self) -> bool {
        self.inv_diag.is_empty()
    }

    /// Aggregate the interior rows of `sys` in the solve (1/|L_ii| > 0) by cells of side `cell`
    /// and assemble E.
    pub fn build(&mut self, sys: &PressureSystem, ff: &NeighborList, cell: Real) {
        self.stamp = sys.builds;
        let n = sys.x.len();
        // Aggregates numbered in the order of their first row. Rows come in the neighbour
        // grid's Morton order, so most follow a row of the same cell: the last cell is checked
        // before the map.
        let mut ids: CellMap = Default::default();
        let mut last: Option<([i32; 3], u32)> = None;
        self.agg.clear();
        self.agg.extend((0..n).map(|i| {
            if sys.inv_diag[i] > 0.0 && sys.neighbor_count[i] >= INTERIOR {
                let c = (sys.x[i] / cell).floor();
                let key = [c.x as i32, c.y as i32, c.z as i32];
                match last {
                    Some((k, a)) if k == key => a,
                    _ => {
                        let next = ids.len() as u32;
                        let a = *ids.entry(key).or_insert(next);
                        last = Some((key, a));
                        a
                    }
                }
            } else {
                NONE
            }
        }));
        let m = ids.len();
        let mut cells = vec![[0i32; 3]; m];
        for (key, &a) in &ids {
            cells[a as usize] = *key;
        }
        self.members(m);
        // E_ab in the slot of b's cell among the 27 around a's (E_ba in the mirrored slot);
        // pairs across a periodic seam, whose cells are not adjacent by index, in `far`.
        let slot = |ca: [i32; 3], cb: [i32; 3]| -> Option<usize> {
            let d = [cb[0] - ca[0], cb[1] - ca[1], cb[2] - ca[2]];
            d.iter()
                .all(|v| v.abs() <= 1)
                .then(|| ((d[0] + 1) * 9 + (d[1] + 1) * 3 + (d[2] + 1)) as usize)
        };
        // Each piece of rows sums its particles' terms over the aggregates it touches, in
        // parallel; the pieces are then added in order (the sums do not depend on the thread
        // count), a batch at a time, so that only one batch of pieces is held.
        let agg = &self.agg;
        let mut near = vec![[0.0f64; 27]; m];
        let mut far: std::collections::BTreeMap<(u32, u32), f64> = Default::default();
        let count = n.div_ceil(PIECE);
        for batch in (0..count).step_by(PIECES_HELD) {
            let pieces: Vec<Piece> = (batch..(batch + PIECES_HELD).min(count))
                .into_par_iter()
                .map_init(
                    || vec![NONE; m],
                    |at, p| {
                        let mut piece = Piece::default();
                        let mut spill: Vec<(u32, Vec3)> = Vec::new();
                        let mut local: Vec<usize> = Vec::with_capacity(ROOM);
                        for k in p * PIECE..((p + 1) * PIECE).min(n) {
                            let mut room = Room::default();
                            let mass = gather(sys, ff, agg, k, |a, v| room.add(a, v));
                            let entries = if room.full {
                                spill.clear();
                                gather(sys, ff, agg, k, |a, v| {
                                    match spill.iter_mut().find(|e| e.0 == a) {
                                        Some(e) => e.1 += v,
                                        None => spill.push((a, v)),
                                    }
                                });
                                &spill[..]
                            } else {
                                &room.entries[..room.len]
                            };
                            local.clear();
                            local.extend(entries.iter().map(|&(a, _)| piece.index(a, at)));
                            // E is symmetric: each pair of the particle's aggregates once.
                            for (x, &(a, va)) in entries.iter().enumerate() {
                                for (y, &(b, vb)) in entries.iter().enumerate().skip(x) {
                                    let v = mass * va.dot(vb) as f64;
                                    match slot(cells[a as usize], cells[b as usize]) {
                                        Some(s) => {
                                            piece.near[local[x]][s] += v;
                                            if y != x {
                                                piece.near[local[y]][26 - s] += v;
                                            }
                                        }
                                        None => {
                                            piece.far.push(((a, b), v));
                                            if y != x {
                                                piece.far.push(((b, a), v));
                                            }
                                        }
                                    }
                                }
                            }
                        }
                        for &a in &piece.aggs {
                            at[a as usize] = NONE;
                        }
                        piece
                    },
                )
                .collect();
            for piece in &pieces {
                for (&a, sums) in piece.aggs.iter().zip(&piece.near) {
                    for (t, &v) in near[a as usize].iter_mut().zip(sums) {
                        *t += v;
                    }
                }
                for &(key, v) in &piece.far {
                    *far.entry(key).or_default() += v;
                }
            }
        }
        let mut rows: Vec<Vec<(u32, f64)>> = vec![Vec::new(); m];
        for (a, row) in rows.iter_mut().enumerate() {
            let c = cells[a];
            for (s, &v) in near[a].iter().enumerate() {
                if v != 0.0 {
                    let key = [
                        c[0] + s as i32 / 9 - 1,
                        c[1] + s as i32 / 3 % 3 - 1,
                        c[2] + s as i32 % 3 - 1,
                    ];
                    row.push((ids[&key], v));
                }
            }
        }
        for (&(a, b), &v) in &far {
            rows[a as usize].push((b, v));
        }
        self.offsets.clear();
        self.cols.clear();
        self.vals.clear();
        self.inv_diag.clear();
        self.offsets.push(0);
        for (a, row) in rows.iter_mut().enumerate() {
            row.sort_by_key(|e| e.0);
            let mut diag = 0.0;
            for &(b, v) in row.iter() {
                if b as usize == a {
                    diag = v;
                }
                self.cols.push(b);
                self.vals.push(v);
            }
            self.offsets.push(self.cols.len() as u32);
            self.inv_diag
                .push(if diag > 0.0 { 1.0 / diag } else { 0.0 });
        }
        for v in [
            &mut self.r,
            &mut self.y,
            &mut self.p,
            &mut self.ap,
            &mut self.res,
        ] {
            v.clear();
            v.resize(m, 0.0);
        }
    }

    /// The rows of each of the `m` aggregates, in ascending order (a counting sort of `agg`).
    fn members(&mut self, m: usize) {
        self.member_start.clear();
        self.member_start.resize(m + 1, 0);
        for &a in &self.agg {
            if a != NONE {
                self.member_start[a as usize + 1] += 1;
            }
        }
        for a in 0..m {
            self.member_start[a + 1] += self.member_start[a];
        }
        let mut next = self.member_start[..m].to_vec();
        self.member.clear();
        self.member.resize(self.member_start[m] as usize, 0);
        for (i, &a) in self.agg.iter().enumerate() {
            if a != NONE {
                let slot = &mut next[a as usize];
                self.member[*slot as usize] = i as u32;
                *slot += 1;
            }
        }
    }

    /// Heap bytes held.
    pub fn bytes(&self) -> usize {
        (self.agg.capacity() + self.member.capacity() + self.member_start.capacity()) * 4
            + self.offsets.capacity() * 4
            + self.cols.capacity() * 4
            + (self.vals.capacity() + self.inv_diag.capacity()) * 8
            + (self.r.capacity() + self.y.capacity() + self.p.capacity()) * 8
            + (self.ap.capacity() + self.res.capacity()) * 8
    }

    /// E_ab (0 where a and b do not touch).
    pub fn entry(&self, a: usize, b: usize) -> f64 {
        let (s, e) = (self.offsets[a] as usize, self.offsets[a + 1] as usize);
        (s..e)
            .find(|&k| self.cols[k] as usize == b)
            .map_or(0.0, |k| self.vals[k])
    }

    /// (E x)_a.
    #[inline]
    fn row(&self, a: usize, x: &[f64]) -> f64 {
        let (s, e) = (self.offsets[a] as usize, self.offsets[a + 1] as usize);
        self.cols[s..e]
            .iter()
            .zip(&self.vals[s..e])
            .map(|(&b, &v)| v * x[b as usize])
            .sum()
    }

    /// y = E⁻¹ Zᵀ V φ (to [`INNER_TOLERANCE`]), φ = `g` on the free rows: the coarse
    /// correction, which [`Coarse::value`] then reads per row.
    pub fn solve(&mut self, free: impl Fn(usize) -> bool + Sync, g: &[Real], weight: &[Real]) {
        let m = self.len();
        if m == 0 {
            return;
        }
        let (start, member) = (&self.member_start, &self.member);
        self.r
            .par_iter_mut()
            .enumerate()
            .with_min_len(64)
            .for_each(|(a, r)| {
                let rows = &member[start[a] as usize..start[a + 1] as usize];
                let mut sum = 0.0;
                for &i in rows {
                    let i = i as usize;
                    if free(i) {
                        sum += (weight[i] * g[i]) as f64;
                    }
                }
                *r = sum;
            });
        // Jacobi-preconditioned CG on E y = r from y = 0.
        let (r, mut y, mut p, mut ap, mut res) = (
            std::mem::take(&mut self.r),
            std::mem::take(&mut self.y),
            std::mem::take(&mut self.p),
            std::mem::take(&mut self.ap),
            std::mem::take(&mut self.res),
        );
        y.iter_mut().for_each(|v| *v = 0.0);
        res.copy_from_slice(&r);
        let norm0 = r.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm0 > 0.0 {
            for a in 0..m {
                p[a] = self.inv_diag[a] * res[a];
            }
            let mut rz: f64 = (0..m).map(|a| res[a] * self.inv_diag[a] * res[a]).sum();
            let inv_diag = &self.inv_diag;
            for _ in 0..INNER_MAX {
                // ap = E p and ⟨p, ap⟩.
                let pap = sums(&mut ap, &mut [], |start, ap, _| {
                    let mut pap = 0.0;
                    for (k, o) in ap.iter_mut().enumerate() {
                        *o = self.row(start + k, &p);
                        pap += p[start + k] * *o;
                    }
                    (pap, 0.0)
                })
                .0;
                if pap <= 0.0 {
                    break;
                }
                let alpha = rz / pap;
                // y += α p, res −= α ap, and |res|², ⟨res, D⁻¹ res⟩.
                let (norm, rz_next) = sums(&mut y, &mut res, |start, y, res| {
                    let (mut norm, mut rz) = (0.0, 0.0);
                    for (k, (y, res)) in y.iter_mut().zip(res.iter_mut()).enumerate() {
                        let a = start + k;
                        *y += alpha * p[a];
                        *res -= alpha * ap[a];
                        norm += *res * *res;
                        rz += *res * inv_diag[a] * *res;
                    }
                    (norm, rz)
                });
                if norm.sqrt() <= INNER_TOLERANCE * norm0 {
                    break;
                }
                let beta = rz_next / rz;
                rz = rz_next;
                p.par_iter_mut()
                    .with_min_len(PARALLEL_ROWS)
                    .zip(&res)
                    .zip(inv_diag)
                    .for_each(|((p, &r), &d)| *p = d * r + beta * *p);
            }
        }
        (self.r, self.y, self.p, self.ap, self.res) = (r, y, p, ap, res);
    }

    /// The last [`Coarse::solve`]'s correction at fluid row `i` (its aggregate's y; 0 for rows
    /// in no aggregate and rows past the fluid's).
    #[inline]
    pub fn value(&self, i: usize) -> Real {
        match self.agg.get(i) {
            Some(&a) if a != NONE => self.y[a as usize] as Real,
            _ => 0.0,
        }
    }
}
