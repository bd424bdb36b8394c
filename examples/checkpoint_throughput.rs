//! Checkpoint save and load throughput for a large horde: the nexting
//! workload scaled to `N` demons (default 46,000: 1.09 GB of f32 weights),
//! saved and loaded three times; the file sits in the page cache after the
//! first save, so the figures are the format's, not the disk's.
//!
//! Run with `cargo run --release --example checkpoint_throughput [N] [DIR]`.

use std::time::Instant;

use horde::Horde;
use horde::workload::{Sensors, demons, tile_coder};

fn build(n: usize) -> horde::Result<Horde> {
    let mut b = Horde::builder(tile_coder()).threads(2);
    for spec in demons(n, 1) {
        b.add(spec)?;
    }
    b.build()
}

fn main() -> horde::Result<()> {
    let mut args = std::env::args().skip(1);
    let n: usize = args
        .next()
        .map_or(46_000, |a| a.parse().expect("a demon count"));
    let dir = args.next().map_or_else(std::env::temp_dir, Into::into);
    let path = dir.join(format!("horde-throughput-{}.ckpt", std::process::id()));
    let mut horde = build(n)?;
    let mut twin = build(n)?;
    let mut sensors = Sensors::new(1);
    horde.start(sensors.values())?;
    for _ in 0..20 {
        horde.step(sensors.step(), false)?;
    }
    let weights = (n * horde.features() * 4) as f64;
    println!("{n} demons, {:.2} GB of weights", weights / 1e9);
    for round in 1..=3 {
        let t = Instant::now();
        horde.save_checkpoint(&path)?;
        let save = t.elapsed().as_secs_f64();
        let bytes = std::fs::metadata(&path).map_or(0, |m| m.len()) as f64;
        let t = Instant::now();
        twin.load_checkpoint(&path)?;
        let load = t.elapsed().as_secs_f64();
        assert_eq!(horde.predictions(), twin.predictions());
        println!(
            "round {round}: file {:.2} GB; save {save:.2} s ({:.2} GB/s), load {load:.2} s ({:.2} GB/s)",
            bytes / 1e9,
            bytes / save / 1e9,
            bytes / load / 1e9
        );
    }
    let _ = std::fs::remove_file(&path);
    Ok(())
}
