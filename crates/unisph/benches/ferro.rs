//! The field of N smooth magnets and the Kelvin forces between them (issue 24): the octree at
//! its default opening parameter (build and one evaluation) from 10⁴ to 2·10⁵ magnets, beside
//! the direct O(N²) field up to 2·10⁴. Magnets on a cubic lattice filling a ball, moments mostly along y.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use glam::DVec3;
use unisph::ferro::{direct_field, tree};

fn ball(n: usize, d: f64) -> (Vec<DVec3>, Vec<DVec3>) {
    let radius = (3.0 * n as f64 / (4.0 * std::f64::consts::PI)).cbrt() + 1.0;
    let k = radius.ceil() as i32;
    let mut x = Vec::with_capacity(n);
    'fill: for i in -k..=k {
        for j in -k..=k {
            for l in -k..=k {
                let p = DVec3::new(i as f64, j as f64, l as f64);
                if p.length() <= radius {
                    if x.len() == n {
                        break 'fill;
                    }
                    x.push(p * d);
                }
            }
        }
    }
    let m = (0..x.len())
        .map(|i| DVec3::new(0.1 * ((i % 7) as f64 - 3.0) / 3.0, 1.0, 0.0) * 1e-5)
        .collect();
    (x, m)
}

fn bench(c: &mut Criterion) {
    let d = 0.001;
    let mut group = c.benchmark_group("magnet field");
    group.sample_size(10);
    for n in [10_000, 20_000, 50_000, 100_000, 200_000] {
        let (x, m) = ball(n, d);
        group.throughput(Throughput::Elements(x.len() as u64));
        group.bench_with_input(BenchmarkId::new("tree", n), &n, |b, _| {
            b.iter(|| tree::Tree::new(&x, d).field(&m, d, tree::DEFAULT_OPENING))
        });
        group.bench_with_input(BenchmarkId::new("tree force", n), &n, |b, _| {
            b.iter(|| tree::Tree::new(&x, d).forces(&m, d, tree::DEFAULT_OPENING))
        });
        if n <= 20_000 {
            let mut out = vec![DVec3::ZERO; x.len()];
            group.bench_with_input(BenchmarkId::new("direct", n), &n, |b, _| {
                b.iter(|| direct_field(&x, &m, d, &mut out))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
