//! Neighbour search on a sorted uniform cell grid (cell size = support radius).
//!
//! Cells are keyed by the Morton code of their integer coordinates relative to the lowest
//! occupied cell, 21 bits per axis. Coordinates wrap modulo 2²¹, so a scene of any extent needs
//! memory only in proportion to its particles: cells that wrap onto the same key share a bucket,
//! and the exact distance test removes the strangers. Particles are radix-sorted by key; a hash
//! table maps a key to its run of sorted particles. Neighbour lists are compressed rows (offsets +
//! indices), built in fixed chunks, so their order and content are the same on any thread count.

use rayon::prelude::*;

use crate::parallel::{radix_sort_pairs, SharedMut, CHUNK};
use crate::periodic::Periodic;
use crate::{Real, Vec3};

const BITS: u32 = 21;
const MASK: u64 = (1 << BITS) - 1;
const EMPTY: u32 = u32::MAX;
/// Points per block of distance tests.
const LANES: usize = 8;

/// Spread the low 21 bits of `v` to every third bit.
#[inline(always)]
fn spread(v: u64) -> u64 {
    let mut x = v & MASK;
    x = (x | x << 32) & 0x1f00000000ffff;
    x = (x | x << 16) & 0x1f0000ff0000ff;
    x = (x | x << 8) & 0x100f00f00f00f00f;
    x = (x | x << 4) & 0x10c30c30c30c30c3;
    x = (x | x << 2) & 0x1249249249249249;
    x
}

#[inline(always)]
fn compact(v: u64) -> u64 {
    let mut x = v & 0x1249249249249249;
    x = (x ^ (x >> 2)) & 0x10c30c30c30c30c3;
    x = (x ^ (x >> 4)) & 0x100f00f00f00f00f;
    x = (x ^ (x >> 8)) & 0x1f0000ff0000ff;
    x = (x ^ (x >> 16)) & 0x1f00000000ffff;
    x = (x ^ (x >> 32)) & MASK;
    x
}

/// Morton key of wrapped cell coordinates.
#[inline(always)]
pub fn morton(c: [u64; 3]) -> u64 {
    spread(c[0]) | spread(c[1]) << 1 | spread(c[2]) << 2
}

#[inline(always)]
fn unmorton(k: u64) -> [u64; 3] {
    [compact(k), compact(k >> 1), compact(k >> 2)]
}

#[inline(always)]
fn hash(key: u64, mask: usize) -> usize {
    (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32) as usize & mask
}

/// A sorted cell grid over one point set.
#[derive(Default, Clone)]
pub struct CellGrid {
    cell_size: Real,
    /// Lowest occupied cell; keys are taken relative to it.
    base: [i64; 3],
    /// Point indices sorted by cell key (stable: ties keep index order).
    pub order: Vec<u32>,
    /// Point coordinates in sorted order, one array per axis, each followed by `LANES` points
    /// at infinity: the distance tests run over blocks of `LANES` points without a tail.
    sorted: [Vec<Real>; 3],
    /// Unique cell keys, ascending, and the start of each cell's run in `order` (len cells + 1).
    cell_keys: Vec<u64>,
    cell_start: Vec<u32>,
    /// Open-addressing table: key → cell index.
    table: Vec<u32>,
    /// Periodic axes: queries near a face also search through their images across it.
    periodic: Periodic,
}

/// Compressed-row neighbour lists: the neighbours of query `i` are
/// `indices[offsets[i]..offsets[i + 1]]`.
#[derive(Default, Clone, Debug, PartialEq, Eq)]
pub struct NeighborList {
    pub offsets: Vec<u32>,
    pub indices: Vec<u32>,
}

impl NeighborList {
    #[inline(always)]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.indices[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Bytes held by the lists.
    pub fn bytes(&self) -> usize {
        4 * (self.offsets.capacity() + self.indices.capacity())
    }
}

#[inline(always)]
fn cell_of(x: Vec3, inv: Real) -> [i64; 3] {
    [
        (x.x * inv).floor() as i64,
        (x.y * inv).floor() as i64,
        (x.z * inv).floor() as i64,
    ]
}

impl CellGrid {
    /// Build the grid over `points` with cell size `cell_size` (the support radius).
    /// Points must be finite; the caller checks.
    pub fn build(points: &[Vec3], cell_size: Real) -> Self {
        let mut grid = CellGrid::default();
        grid.rebuild(points, cell_size);
        grid
    }

    /// As [`CellGrid::build`], over a domain with periodic axes: `points` must lie inside it.
    pub fn build_periodic(points: &[Vec3], cell_size: Real, periodic: Periodic) -> Self {
        let mut grid = CellGrid::default();
        grid.rebuild_periodic(points, cell_size, periodic);
        grid
    }

    /// Rebuild in place, reusing allocations (open axes).
    pub fn rebuild(&mut self, points: &[Vec3], cell_size: Real) {
        self.rebuild_periodic(points, cell_size, Periodic::none());
    }

    /// Rebuild in place over a domain with periodic axes.
    pub fn rebuild_periodic(&mut self, points: &[Vec3], cell_size: Real, periodic: Periodic) {
        self.periodic = periodic;
        let inv = 1.0 / cell_size;
        self.cell_size = cell_size;
        let n = points.len();
        let base = points
            .par_iter()
            .with_min_len(CHUNK)
            .map(|&x| cell_of(x, inv))
            .reduce(
                || [i64::MAX; 3],
                |a, b| [a[0].min(b[0]), a[1].min(b[1]), a[2].min(b[2])],
            );
        self.base = base;
        let mut pairs: Vec<(u64, u32)> = points
            .par_iter()
            .with_min_len(CHUNK)
            .enumerate()
            .map(|(i, &x)| (self.key_of_cell(cell_of(x, inv)), i as u32))
            .collect();
        radix_sort_pairs(&mut pairs);
        self.order.clear();
        self.order.par_extend(pairs.par_iter().map(|p| p.1));
        for (axis, coord) in self.sorted.iter_mut().enumerate() {
            coord.clear();
            // Room for the padding too: pushing it onto a full array doubled the allocation.
            coord.reserve_exact(n + LANES);
            coord.par_extend(pairs.par_iter().map(|p| points[p.1 as usize][axis]));
            coord.extend([Real::INFINITY; LANES]);
        }
        self.cell_keys.clear();
        self.cell_start.clear();
        for (s, p) in pairs.iter().enumerate() {
            if self.cell_keys.last() != Some(&p.0) {
                self.cell_keys.push(p.0);
                self.cell_start.push(s as u32);
            }
        }
        self.cell_start.push(n as u32);
        let size = (2 * self.cell_keys.len()).next_power_of_two().max(2);
        self.table.clear();
        self.table.resize(size, EMPTY);
        let mask = size - 1;
        for (c, &k) in self.cell_keys.iter().enumerate() {
            let mut slot = hash(k, mask);
            while self.table[slot] != EMPTY {
                slot = (slot + 1) & mask;
            }
            self.table[slot] = c as u32;
        }
    }

    #[inline(always)]
    fn key_of_cell(&self, c: [i64; 3]) -> u64 {
        morton([
            c[0].wrapping_sub(self.base[0]) as u64,
            c[1].wrapping_sub(self.base[1]) as u64,
            c[2].wrapping_sub(self.base[2]) as u64,
        ])
    }

    #[inline(always)]
    fn find(&self, key: u64) -> Option<usize> {
        if self.cell_keys.is_empty() {
            return None;
        }
        let mask = self.table.len() - 1;
        let mut slot = hash(key, mask);
        loop {
            let c = self.table[slot];
            if c == EMPTY {
                return None;
            }
            if self.cell_keys[c as usize] == key {
                return Some(c as usize);
            }
            slot = (slot + 1) & mask;
        }
    }

    /// Number of occupied cells (buckets).
    pub fn cell_count(&self) -> usize {
        self.cell_keys.len()
    }

    /// Runs of sorted points in the 27 buckets around a (wrapped) cell key, in a fixed order.
    fn neighbor_runs(&self, key: u64, out: &mut Vec<(u32, u32)>) {
        out.clear();
        let c = unmorton(key);
        for dz in [MASK, 0, 1] {
            for dy in [MASK, 0, 1] {
                for dx in [MASK, 0, 1] {
                    let k = morton([
                        c[0].wrapping_add(dx),
                        c[1].wrapping_add(dy),
                        c[2].wrapping_add(dz),
                    ]);
                    if let Some(cell) = self.find(k) {
                        out.push((self.cell_start[cell], self.cell_start[cell + 1]));
                    }
                }
            }
        }
    }

    /// Neighbour lists of every query point against this grid's points: all `j` with
    /// |q_i − x_j| < radius (radius ≤ cell size). With `exclude_self`, the queries are the grid's
    /// own points and `j = i` is left out.
    pub fn neighbors(&self, queries: &[Vec3], radius: Real, exclude_self: bool) -> NeighborList {
        let mut list = NeighborList::default();
        self.neighbors_into(queries, radius, exclude_self, &mut list);
        list
    }

    /// As [`CellGrid::neighbors`], reusing `list`'s allocations.
    ///
    /// Each chunk of queries writes straight into a region of `list.indices` sized from what the
    /// same chunk found last time (and 1/8 and two per query more), and the regions are closed
    /// up afterwards, so no second copy of the lists exists (joining per-chunk lists held one:
    /// 16 % of the peak memory of the 240 000-particle dam break). A chunk that outgrows its
    /// region goes on counting; the search then runs again into regions of the exact sizes. So
    /// callers that search every step keep their list: a new one (two per query) usually takes
    /// two passes.
    pub fn neighbors_into(
        &self,
        queries: &[Vec3],
        radius: Real,
        exclude_self: bool,
        list: &mut NeighborList,
    ) {
        debug_assert!(radius <= self.cell_size * (1.0 + 1e-6));
        let n = queries.len();
        if self.order.is_empty() || n == 0 {
            // No points (a scene without walls) or no queries: every list is empty.
            list.offsets.clear();
            list.offsets.resize(n + 1, 0);
            list.indices.clear();
            return;
        }
        let chunks = n.div_ceil(CHUNK);
        let range = |c: usize| c * CHUNK..((c + 1) * CHUNK).min(n);
        // Room per chunk: what the same queries found last time; for a list of other queries,
        // its mean per query; and 1/8 and two per query more.
        let mean = list.indices.len().div_ceil(list.offsets.len().max(2) - 1);
        let mut room: Vec<usize> = (0..chunks)
            .map(|c| {
                let r = range(c);
                let last = match list.offsets.len() == n + 1 {
                    true => (list.offsets[r.end] - list.offsets[r.start]) as usize,
                    false => mean * r.len(),
                };
                last + last / 8 + 2 * r.len()
            })
            .collect();
        loop {
            let mut region = Vec::with_capacity(chunks + 1);
            region.push(0usize);
            for (c, &r) in room.iter().enumerate() {
                region.push(region[c] + r);
            }
            if list.indices.len() < region[chunks] {
                crate::parallel::resize_with_headroom(&mut list.indices, region[chunks], 0);
            }
            let out = SharedMut::new(&mut list.indices);
            let found: Vec<(Vec<u32>, bool)> = (0..chunks)
                .into_par_iter()
                .map(|c| {
                    let (mut at, end) = (region[c], region[c + 1]);
                    let mut counts = Vec::with_capacity(CHUNK);
                    let push = |j| {
                        if at == end {
                            return false;
                        }
                        // SAFETY: the regions [region[c], region[c + 1]) are disjoint and in
                        // bounds of `list.indices`.
                        unsafe { out.write(at, j) };
                        at += 1;
                        true
                    };
                    let fits = self.search_chunk(
                        queries,
                        range(c),
                        radius,
                        exclude_self,
                        &mut counts,
                        push,
                    );
                    (counts, fits)
                })
                .collect();
            let used: Vec<usize> = found
                .iter()
                .map(|(counts, _)| counts.iter().map(|&k| k as usize).sum())
                .collect();
            if found.iter().all(|(_, fits)| *fits) {
                list.offsets.clear();
                list.offsets.reserve(n + 1);
                list.offsets.push(0);
                let mut len = 0usize;
                for (c, (counts, _)) in found.iter().enumerate() {
                    // Close up: every region starts at or after where its lists go.
                    list.indices
                        .copy_within(region[c]..region[c] + used[c], len);
                    for &k in counts {
                        len += k as usize;
                        list.offsets.push(len as u32);
                    }
                }
                list.indices.truncate(len);
                return;
            }
            room = used;
        }
    }

    /// The neighbours of the queries `range`, in order, handed to `push` until it returns false
    /// (the caller's room is full); the count of each query into `counts`, all of them counted
    /// either way. Whether every neighbour was taken.
    fn search_chunk(
        &self,
        queries: &[Vec3],
        range: std::ops::Range<usize>,
        radius: Real,
        exclude_self: bool,
        counts: &mut Vec<u32>,
        mut push: impl FnMut(u32) -> bool,
    ) -> bool {
        let r2 = radius * radius;
        let inv = 1.0 / self.cell_size;
        let mut runs = Vec::with_capacity(27);
        let mut image_runs = Vec::with_capacity(27);
        let mut images = Vec::with_capacity(8);
        let mut last_key = None;
        let mut taken = true;
        let [sx, sy, sz] = &self.sorted;
        for i in range {
            let mut found = 0u32;
            let skip = if exclude_self { i as u32 } else { u32::MAX };
            // The query itself, then (periodic axes only) its images across near faces.
            // A period of at least 2 radius finds each point through one image at most.
            self.periodic.images(queries[i], radius, &mut images);
            for (m, &shift) in images.iter().enumerate() {
                let q = queries[i] + shift;
                let key = self.key_of_cell(cell_of(q, inv));
                let runs = if m == 0 {
                    if last_key != Some(key) {
                        self.neighbor_runs(key, &mut runs);
                        last_key = Some(key);
                    }
                    &runs
                } else {
                    self.neighbor_runs(key, &mut image_runs);
                    &image_runs
                };
                for &(s, e) in runs {
                    let (s, e) = (s as usize, e as usize);
                    // Blocks of LANES distance tests (vectorised) give a bit mask of the
                    // points within `radius`; the set bits are pushed in order. The padding
                    // at infinity and the mask of the run's length cover the last block.
                    for start in (s..e).step_by(LANES) {
                        let (bx, by, bz) = (
                            &sx[start..start + LANES],
                            &sy[start..start + LANES],
                            &sz[start..start + LANES],
                        );
                        let mut mask = 0u32;
                        for l in 0..LANES {
                            let (dx, dy, dz) = (bx[l] - q.x, by[l] - q.y, bz[l] - q.z);
                            mask |= u32::from(dx * dx + dy * dy + dz * dz < r2) << l;
                        }
                        let left = e - start;
                        if left < LANES {
                            mask &= (1u32 << left) - 1;
                        }
                        while mask != 0 {
                            let j = self.order[start + mask.trailing_zeros() as usize];
                            if j != skip {
                                taken = taken && push(j);
                                found += 1;
                            }
                            mask &= mask - 1;
                        }
                    }
                }
            }
            counts.push(found);
        }
        taken
    }
}

/// Z-order permutation of `points` for memory coherence: `perm[new] = old`.
pub fn z_order(points: &[Vec3], cell_size: Real) -> Vec<u32> {
    CellGrid::build(points, cell_size).order
}

/// Apply `perm` (`perm[new] = old`) to one per-particle array.
pub fn permute<T: Copy + Send + Sync>(data: &mut Vec<T>, perm: &[u32]) {
    debug_assert_eq!(data.len(), perm.len());
    let permuted: Vec<T> = perm.par_iter().map(|&old| data[old as usize]).collect();
    *data = permuted;
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> Real {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as Real / (1u64 << 53) as Real
        }
        fn vec(&mut self, scale: Real) -> Vec3 {
            Vec3::new(self.next(), self.next(), self.next()) * scale
        }
    }

    fn brute(queries: &[Vec3], points: &[Vec3], r: Real, exclude_self: bool) -> Vec<Vec<u32>> {
        queries
            .iter()
            .enumerate()
            .map(|(i, q)| {
                (0..points.len() as u32)
                    .filter(|&j| {
                        (points[j as usize] - *q).length_squared() < r * r
                            && !(exclude_self && j as usize == i)
                    })
                    .collect()
            })
            .collect()
    }

    fn check(points: &[Vec3], queries: Option<&[Vec3]>, h: Real) {
        let grid = CellGrid::build(points, h);
        let (q, ex) = match queries {
            Some(q) => (q, false),
            None => (points, true),
        };
        matches_brute(&grid.neighbors(q, h, ex), q, points, h, ex);
    }

    /// `list` against brute force.
    fn matches_brute(list: &NeighborList, q: &[Vec3], points: &[Vec3], h: Real, ex: bool) {
        let expected = brute(q, points, h, ex);
        assert_eq!(list.len(), q.len());
        for (i, e) in expected.iter().enumerate() {
            let mut got = list.of(i).to_vec();
            got.sort_unstable();
            assert_eq!(&got, e, "query {i}");
        }
    }

    #[test]
    fn a_list_rebuilt_in_place_matches_a_fresh_search() {
        // The first search outgrows its two per query and runs again at the exact sizes; the
        // second writes into regions sized by the first; the points then move (a few lists may
        // grow past their region and run again, or stay within it); and they gather into an
        // eighth of the volume (every chunk outgrows its region). Each result equals brute force, and the in-place
        // result equals a fresh search element for element, order included.
        let mut rng = Rng(11);
        let mut pts: Vec<Vec3> = (0..6_000).map(|_| rng.vec(1.0)).collect();
        let h = 0.08;
        let mut list = NeighborList::default();
        for round in 0..4 {
            let grid = CellGrid::build(&pts, h);
            grid.neighbors_into(&pts, h, true, &mut list);
            matches_brute(&list, &pts, &pts, h, true);
            let fresh = grid.neighbors(&pts, h, true);
            assert_eq!(
                (&list.offsets, &list.indices),
                (&fresh.offsets, &fresh.indices)
            );
            for p in pts.iter_mut() {
                *p = match round {
                    2 => *p * 0.5,
                    _ => *p + rng.vec(0.01),
                };
            }
        }
    }

    #[test]
    fn uniform_cloud() {
        let mut rng = Rng(7);
        let pts: Vec<Vec3> = (0..20_000).map(|_| rng.vec(1.0)).collect();
        check(&pts, None, 0.05);
    }

    #[test]
    fn clustered_cloud_with_negative_coordinates() {
        let mut rng = Rng(9);
        let mut pts = Vec::new();
        for c in [
            Vec3::new(-3.0, 0.5, 2.0),
            Vec3::new(1.0, -1.0, -7.5),
            Vec3::new(0.0, 0.0, 0.0),
        ] {
            for _ in 0..3000 {
                pts.push(c + rng.vec(0.2));
            }
        }
        check(&pts, None, 0.03);
    }

    #[test]
    fn all_in_one_cell() {
        let mut rng = Rng(3);
        let pts: Vec<Vec3> = (0..500)
            .map(|_| Vec3::splat(0.5) + rng.vec(0.009))
            .collect();
        check(&pts, None, 0.01);
    }

    #[test]
    fn far_outliers_need_no_dense_grid() {
        // One particle at 0 and one at 10⁶ m: 10⁸ cells per axis, memory stays O(N).
        let mut pts = vec![Vec3::ZERO, Vec3::splat(1e6), Vec3::new(0.005, 0.0, 0.0)];
        let mut rng = Rng(5);
        pts.extend((0..2000).map(|_| rng.vec(0.2)));
        pts.push(Vec3::new(-1e6, 3.0, 1e5));
        check(&pts, None, 0.01);
        let grid = CellGrid::build(&pts, 0.01);
        assert!(grid.table.len() <= 4 * pts.len());
    }

    #[test]
    fn wrapped_cells_share_a_bucket_but_not_neighbours() {
        // Two points exactly 2²¹ cells apart land in the same bucket; neither is the other's neighbour.
        let h = 1.0;
        let far = (1u64 << BITS) as Real * h;
        let pts = vec![Vec3::new(0.5, 0.5, 0.5), Vec3::new(far + 0.5, 0.5, 0.5)];
        let grid = CellGrid::build(&pts, h);
        assert_eq!(grid.cell_count(), 1);
        let list = grid.neighbors(&pts, h, true);
        assert!(list.of(0).is_empty() && list.of(1).is_empty());
    }

    #[test]
    fn empty_and_single() {
        check(&[], None, 0.1);
        check(&[Vec3::new(1.0, 2.0, 3.0)], None, 0.1);
        let grid = CellGrid::build(&[], 0.1);
        let list = grid.neighbors(&[Vec3::ZERO], 0.1, false);
        assert_eq!(list.of(0), &[] as &[u32]);
    }

    #[test]
    fn cross_set_queries() {
        let mut rng = Rng(11);
        let pts: Vec<Vec3> = (0..5000).map(|_| rng.vec(1.0)).collect();
        let q: Vec<Vec3> = (0..3000).map(|_| rng.vec(1.2) - Vec3::splat(0.1)).collect();
        check(&pts, Some(&q), 0.06);
    }

    #[test]
    fn periodic_axes_find_neighbours_across_the_faces() {
        let per = Periodic::new([Some((0.0, 1.0)), None, Some((-0.25, 0.25))]);
        let mut rng = Rng(19);
        let pts: Vec<Vec3> = (0..8000)
            .map(|_| per.wrap(rng.vec(1.0) - Vec3::new(0.0, 0.0, 0.3)))
            .collect();
        let h = 0.09;
        let grid = CellGrid::build_periodic(&pts, h, per);
        let list = grid.neighbors(&pts, h, true);
        let mut across = 0;
        for (i, q) in pts.iter().enumerate() {
            let mut got = list.of(i).to_vec();
            got.sort_unstable();
            let expected: Vec<u32> = (0..pts.len() as u32)
                .filter(|&j| {
                    j as usize != i && per.delta(pts[j as usize], *q).length_squared() < h * h
                })
                .collect();
            assert_eq!(got, expected, "query {i}");
            across += got
                .iter()
                .filter(|&&j| (pts[j as usize] - *q).length() >= h)
                .count();
        }
        assert!(across > 1000, "only {across} pairs across a face");
    }

    #[test]
    fn lists_are_thread_count_independent() {
        let mut rng = Rng(13);
        let pts: Vec<Vec3> = (0..30_000).map(|_| rng.vec(1.0)).collect();
        let run = |t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| CellGrid::build(&pts, 0.05).neighbors(&pts, 0.05, true))
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn z_order_permutation_is_a_permutation_and_local() {
        let mut rng = Rng(17);
        let pts: Vec<Vec3> = (0..10_000).map(|_| rng.vec(1.0)).collect();
        let perm = z_order(&pts, 0.05);
        let mut seen = vec![false; pts.len()];
        for &p in &perm {
            assert!(!seen[p as usize]);
            seen[p as usize] = true;
        }
        let mut sorted = pts.clone();
        permute(&mut sorted, &perm);
        // Consecutive particles in Z-order are mostly near each other (far less than a random pair).
        let mean_step = |v: &[Vec3]| {
            v.windows(2).map(|w| (w[1] - w[0]).length()).sum::<Real>() / v.len() as Real
        };
        assert!(
            mean_step(&sorted) < 0.3 * mean_step(&pts),
            "{} vs {}",
            mean_step(&sorted),
            mean_step(&pts)
        );
    }

    #[test]
    fn morton_roundtrip() {
        for c in [
            [0, 0, 0],
            [1, 2, 3],
            [MASK, 0, MASK],
            [12345, 67890, 1 << 20],
        ] {
            assert_eq!(unmorton(morton(c)), c);
        }
    }
}
