//! Criterion benchmarks of the `nexting` workload: tile coding one observation,
//! one horde step per trace method and with the f16 store, and one step at
//! the sweep's sizes on one thread and on all, and a chunk of a recording
//! there (`Horde::step_recorded`); and one step of the experiments' arm load.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use horde::bench::{nexting_horde, nexting_horde_stored};
use horde::features::FeatureMap;
use horde::horde::{CHUNK_STEPS, TraceMethod, WeightStore};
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
    for (name, method, store) in [
        ("auto", TraceMethod::Auto, WeightStore::F32),
        ("deferred", TraceMethod::DEFERRED, WeightStore::F32),
        (
            "direct_exact",
            TraceMethod::Direct { threshold: 0.0 },
            WeightStore::F32,
        ),
        ("auto_f16_store", TraceMethod::Auto, WeightStore::F16),
    ] {
        let mut horde = nexting_horde_stored(workload::DEMONS, 1, threads, method, store).unwrap();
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

fn horde_step_sizes(c: &mut Criterion) {
    let all = std::thread::available_parallelism().map_or(1, |n| n.get());
    let obs = observations(1024);
    let mut group = c.benchmark_group("horde_step_nexting_sizes");
    group.sample_size(10);
    for demons in [1_000, 100_000] {
        for threads in [1, all] {
            let mut horde = nexting_horde(demons, 1, threads, TraceMethod::Auto).unwrap();
            horde.make_resident();
            horde.start(&obs[0]).unwrap();
            for o in &obs[1..50] {
                horde.step(o, false).unwrap();
            }
            let mut k = 50;
            group.bench_function(format!("{demons}_demons_{threads}_threads"), |b| {
                b.iter(|| {
                    k = (k + 1) % obs.len();
                    horde.step(black_box(&obs[k]), false).unwrap();
                })
            });
            // A chunk of a recording, its steps taken block by block.
            let chunks: Vec<&[Vec<f64>]> = obs.chunks(CHUNK_STEPS).collect();
            let mut k = 0;
            let name = format!("{demons}_demons_{threads}_threads_recorded_chunk_of_{CHUNK_STEPS}");
            group.bench_function(name, |b| {
                b.iter(|| {
                    k = (k + 1) % chunks.len();
                    horde
                        .step_recorded(black_box(chunks[k]), |_, _| {})
                        .unwrap();
                })
            });
        }
    }
    group.finish();
}

/// The arm preset's load of the reproduction at about 5 ms, on one thread,
/// over a sweep of the arm's readings (its blocks fill 2 MiB pages).
fn arm_load_step(c: &mut Criterion) {
    use horde::experiment::{arm_preset, build_load};
    let mut horde = build_load(&arm_preset(), 60_000, 1).unwrap();
    let obs: Vec<Vec<f64>> = (0..1024)
        .map(|t| {
            let phase = t as f64 / 1024.0 * std::f64::consts::TAU;
            vec![
                f64::from(u8::from(t % 200 > 150)),
                phase.sin(),
                3.0 * phase.cos(),
                0.5 * (2.0 * phase).sin(),
                35.0 + phase.sin(),
            ]
        })
        .collect();
    horde.start(&obs[0]).unwrap();
    let mut k = 0;
    c.bench_function("horde_step_arm_60000_one_thread", |b| {
        b.iter(|| {
            k = (k + 1) % obs.len();
            horde.step(black_box(&obs[k]), false).unwrap();
        })
    });
}

criterion_group!(
    benches,
    tile_coding,
    horde_step,
    horde_step_sizes,
    arm_load_step
);
criterion_main!(benches);
