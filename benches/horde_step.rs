//! Criterion benchmarks of the `nexting` workload: tile coding one observation,
//! and one horde step per trace method.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use horde::bench::nexting_horde;
use horde::features::FeatureMap;
use horde::horde::TraceMethod;
use horde::workload::{self, Sensors};

fn observations(count: usize) -> Vec<Vec<f64>> {
    let mut s = Sensors::new(11);
    (0..count).map(|_| s.step().to_vec()).collect()
}

fn tile_coding(c: &mut Criterion) {
    let coder = workload::tile_coder();
    let obs = observations(256);
    let mut out = Vec::with_capacity(coder.max_active());
    let mut k = 0;
    c.bench_function("tile_code_nexting_observation", |b| {
        b.iter(|| {
            k = (k + 1) % obs.len();
            coder.active(black_box(&obs[k]), &mut out);
            black_box(out.len())
        })
    });
}

fn horde_step(c: &mut Criterion) {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let obs = observations(1024);
    let mut group = c.benchmark_group("horde_step_nexting_6156");
    group.sample_size(30);
    for (name, method) in [
        ("auto", TraceMethod::Auto),
        ("deferred", TraceMethod::DEFERRED),
        ("direct_exact", TraceMethod::Direct { threshold: 0.0 }),
    ] {
        let mut horde = nexting_horde(workload::DEMONS, 1, threads, method).unwrap();
        horde.start(&obs[0]).unwrap();
        for o in &obs[1..200] {
            horde.step(o, false).unwrap();
        }
        let mut k = 200;
        group.bench_function(name, |b| {
            b.iter(|| {
                k = (k + 1) % obs.len();
                horde.step(black_box(&obs[k]), false).unwrap();
            })
        });
    }
    group.finish();
}

criterion_group!(benches, tile_coding, horde_step);
criterion_main!(benches);
