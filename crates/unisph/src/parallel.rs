//! Parallel building blocks whose results do not depend on the thread count: fixed-size chunks,
//! reductions combined in chunk order, and a stable parallel radix sort.

use rayon::prelude::*;

use crate::Real;

/// Work items per chunk for chunked loops and reductions. Fixed, so that the partition (and hence
/// the order of floating-point combination) is the same on any number of threads.
pub const CHUNK: usize = 512;

/// Cores of this machine, and the most worker threads a run may ask for: four per core
/// (`--threads 100000` spawned threads until it was stopped).
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |c| c.get())
}

pub fn max_threads() -> usize {
    4 * cores()
}

/// Resize `v` to `len`, growing its allocation to `len` plus 1/16 rather than to twice its
/// capacity (`Vec`'s amortised growth). Per-pair arrays grow by a few per cent from step to step
/// as a fluid settles or splashes; doubling then held twice the memory they use (the 240 000-
/// particle dam break kept 53 MiB for its fluid neighbour indices, 27 of them in use).
pub fn resize_with_headroom<T: Clone>(v: &mut Vec<T>, len: usize, value: T) {
    if len > v.capacity() {
        v.reserve_exact(len + len / 16 - v.len());
    }
    v.resize(len, value);
}

/// Sum of `f(i)` for `i` in `0..n`, combined in a fixed order.
pub fn sum(n: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    let partial: Vec<f64> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| (c * CHUNK..((c + 1) * CHUNK).min(n)).map(&f).sum())
        .collect();
    partial.iter().sum()
}

/// Maximum of `f(i)` over `0..n` (0 for n = 0). Max is order-independent; NaN propagates.
pub fn max(n: usize, f: impl Fn(usize) -> Real + Sync) -> Real {
    (0..n).into_par_iter().with_min_len(CHUNK).map(&f).reduce(
        || 0.0,
        |a, b| {
            if a.is_nan() || b.is_nan() {
                Real::NAN
            } else {
                a.max(b)
            }
        },
    )
}

/// A raw pointer that may be shared between threads that write disjoint indices.
#[derive(Clone, Copy)]
pub(crate) struct SharedMut<T>(*mut T);
unsafe impl<T: Send> Send for SharedMut<T> {}
unsafe impl<T: Send> Sync for SharedMut<T> {}

impl<T> SharedMut<T> {
    pub(crate) fn new(s: &mut [T]) -> Self {
        Self(s.as_mut_ptr())
    }
    /// # Safety
    /// `i` is in bounds of the slice this was made from and no other thread writes index `i`.
    #[inline(always)]
    pub(crate) unsafe fn write(self, i: usize, v: T) {
        // SAFETY: guaranteed by the caller.
        unsafe { self.0.add(i).write(v) }
    }
}

/// Stable LSD radix sort of `(key, value)` pairs by key, 8 bits per pass, only over the bits the
/// largest key uses. Stability makes the result unique, hence independent of the partition.
pub fn radix_sort_pairs(pairs: &mut Vec<(u64, u32)>) {
    let n = pairs.len();
    if n < 2 {
        return;
    }
    let max_key = pairs.par_iter().map(|p| p.0).max().unwrap_or(0);
    let bits = 64 - max_key.leading_zeros() as usize;
    let passes = bits.div_ceil(8);
    if n < 2048 {
        pairs.sort_by_key(|p| p.0);
        return;
    }
    let chunk = n
        .div_ceil(rayon::current_num_threads().max(1) * 4)
        .max(1024);
    let chunks = n.div_ceil(chunk);
    let mut buf = vec![(0u64, 0u32); n];
    for pass in 0..passes {
        let shift = 8 * pass;
        let digit = |k: u64| ((k >> shift) & 0xff) as usize;
        let hist: Vec<[usize; 256]> = pairs
            .par_chunks(chunk)
            .map(|c| {
                let mut h = [0usize; 256];
                for p in c {
                    h[digit(p.0)] += 1;
                }
                h
            })
            .collect();
        // Start of each (digit, chunk) bucket: digits outer, chunks inner, keeps stability.
        let mut starts = vec![[0usize; 256]; chunks];
        let mut acc = 0;
        for d in 0..256 {
            for c in 0..chunks {
                starts[c][d] = acc;
                acc += hist[c][d];
            }
        }
        let out = SharedMut::new(&mut buf);
        pairs
            .par_chunks(chunk)
            .zip(starts.par_iter_mut())
            .for_each(|(c, start)| {
                for p in c {
                    let d = digit(p.0);
                    // SAFETY: bucket ranges of different (digit, chunk) pairs are disjoint and each
                    // position inside a range is written once.
                    unsafe { out.write(start[d], *p) };
                    start[d] += 1;
                }
            });
        std::mem::swap(pairs, &mut buf);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn growing_by_a_few_percent_keeps_a_sixteenth_spare_not_double() {
        // A per-pair array that grows by 1 % from step to step: Vec's doubling would hold 200 000
        // slots for 101 000; the headroom rule at most len + len/16, and the values are kept.
        let mut v: Vec<u32> = (0..100_000).collect();
        v.shrink_to_fit();
        resize_with_headroom(&mut v, 101_000, 7);
        assert!(v.capacity() >= 101_000 && v.capacity() <= 101_000 + 101_000 / 16);
        assert_eq!((v[99_999], v[100_000], v.len()), (99_999, 7, 101_000));
        // Within the spare room nothing is reallocated; shrinking keeps the allocation.
        let cap = v.capacity();
        resize_with_headroom(&mut v, 101_000 + 101_000 / 32, 0);
        resize_with_headroom(&mut v, 50_000, 0);
        assert_eq!((v.capacity(), v.len()), (cap, 50_000));
    }

    #[test]
    fn radix_sort_matches_stable_sort() {
        let mut state = 12345u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for (n, mask) in [
            (0, 0xff),
            (1, 0xff),
            (100, 0xf),
            (50_000, 0xffff),
            (70_000, u64::MAX >> 1),
        ] {
            let mut pairs: Vec<(u64, u32)> = (0..n).map(|i| (next() & mask, i as u32)).collect();
            let mut expected = pairs.clone();
            expected.sort_by_key(|p| p.0);
            radix_sort_pairs(&mut pairs);
            assert_eq!(pairs, expected, "n = {n}");
        }
    }

    #[test]
    fn sum_is_thread_count_independent() {
        let f = |i: usize| ((i as f64) * 0.37).sin();
        let n = 100_000;
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| sum(n, f));
        let three = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap()
            .install(|| sum(n, f));
        assert_eq!(one.to_bits(), three.to_bits());
    }
}
