//! Tile coding against hand-computed tiles3 results, layouts, wrap-around and validation.

use horde::features::{FeatureMap, TileCoder, TileCoderBuilder, TileGroup};

use crate::common::Lcg;

/// Active indices of `coder` for `observation`, in a fresh buffer.
fn active(coder: &TileCoder, observation: &[f64]) -> Vec<u32> {
    let mut out = Vec::new();
    coder.active(observation, &mut out);
    out
}

/// Number of indices two sorted index lists share.
fn shared(a: &[u32], b: &[u32]) -> usize {
    a.iter().filter(|i| b.binary_search(i).is_ok()).count()
}

fn assert_sorted_unique(out: &[u32], n: usize) {
    assert!(
        out.windows(2).all(|w| w[0] < w[1]),
        "not sorted/unique: {out:?}"
    );
    assert!(
        out.iter().all(|&i| (i as usize) < n),
        "index >= n = {n}: {out:?}"
    );
}

/// 57 sensors, each its own group over [0, 1] with 12 tiles, 8 tilings, bias.
fn nexting() -> TileCoder {
    TileCoderBuilder::new(57, 8)
        .groups((0..57).map(|k| TileGroup::single(k, 0.0, 1.0, 12)))
        .bias(true)
        .build()
        .unwrap()
}

#[test]
fn nexting_layout_sizes() {
    let coder = nexting();
    // Per tiling: 12 tiles plus one reached by the offsets (x = 1 in tiling 7:
    // floor((96 + 7) / 8) = 12), so 13; per sensor 8 * 13 = 104;
    // 57 * 104 = 5,928 tile features plus the bias.
    assert_eq!(coder.len(), 5_929);
    assert_eq!(coder.max_active(), 457);
    assert_eq!(coder.sensors(), 57);
    assert_eq!(coder.tilings(), 8);
    assert_eq!(coder.bias(), Some(5_928));
    let out = active(&coder, &[0.5; 57]);
    assert_eq!(out.len(), 457);
    assert_eq!(*out.last().unwrap(), 5_928);
}

#[test]
fn nexting_layout_indices() {
    let coder = nexting();
    let mut obs = [0.5; 57];
    obs[1] = 0.99;
    obs[2] = 0.0;
    obs[3] = 1.0;
    obs[4] = -0.5; // clamped to 0
    obs[5] = 7.0; // clamped to 1
    obs[56] = 0.3;
    let out = active(&coder, &obs);
    assert_eq!(out.len(), 457);
    let group = |k: usize| &out[k * 8..k * 8 + 8];

    // Index k*104 + j*13 + tile, tile = floor(12 x + j/8).
    // x = 0.5: 6 + j/8 -> tile 6 for every j.
    assert_eq!(group(0), [6, 19, 32, 45, 58, 71, 84, 97]);
    // x = 0.99: 11.88 + j/8 -> 11 for j = 0, 12 for j >= 1.
    assert_eq!(group(1), [115, 129, 142, 155, 168, 181, 194, 207]);
    // x = 0: j/8 -> tile 0.
    assert_eq!(group(2), [208, 221, 234, 247, 260, 273, 286, 299]);
    // x = 1: 12 + j/8 -> tile 12, the extra tile of every tiling.
    assert_eq!(group(3), [324, 337, 350, 363, 376, 389, 402, 415]);
    // Out of range readings clamp to the ends of [0, 1].
    assert_eq!(group(4), [416, 429, 442, 455, 468, 481, 494, 507]);
    assert_eq!(group(5), [532, 545, 558, 571, 584, 597, 610, 623]);
    // x = 0.3: 3.6 + j/8 -> 3 for j <= 3 (3.975), 4 for j >= 4 (4.1).
    assert_eq!(group(56), [5827, 5840, 5853, 5866, 5880, 5893, 5906, 5919]);
    // Every other sensor reads 0.5: tile 6 in every tiling.
    for k in 6..56 {
        let want: Vec<u32> = (0..8).map(|j| (k * 104 + j * 13 + 6) as u32).collect();
        assert_eq!(group(k), want, "sensor {k}");
    }
    assert_eq!(out[456], 5_928);
}

/// A 2-D joint group, tiles3 style: input 0 over [0, 1] in 4 tiles, input 1 over [-1, 1] in 2.
fn joint_2d() -> TileGroup {
    TileGroup::joint(&[(0, 0.0, 1.0, 4), (1, -1.0, 1.0, 2)])
}

#[test]
fn tiles3_reference_2d() {
    // N = 4. Counts: input 0 floor((16 + 3*1)/4) + 1 = 5, input 1 floor((8 + 3*3)/4) + 1 = 5,
    // so 25 per tiling, index = 25 t + 5 c0 + c1, n = 100.
    let coder = TileCoderBuilder::new(2, 4)
        .group(joint_2d())
        .build()
        .unwrap();
    assert_eq!(coder.len(), 100);
    assert_eq!(coder.max_active(), 4);

    // (0.3, 0.2): tiles3 floats (1.2, 1.2), q = floor(4 * 1.2) = (4, 4).
    // t: c0 = (4 + t) // 4, c1 = (4 + 3t) // 4
    // t=0: (1, 1) -> 6; t=1: (1, 1) -> 31; t=2: (1, 2) -> 57; t=3: (1, 3) -> 83.
    assert_eq!(active(&coder, &[0.3, 0.2]), [6, 31, 57, 83]);

    // (0.9, -0.55): floats (3.6, 0.45), q = (14, 1).
    // t=0: (14//4, 1//4) = (3, 0) -> 15; t=1: (15//4, 4//4) = (3, 1) -> 41;
    // t=2: (16//4, 7//4) = (4, 1) -> 71; t=3: (17//4, 10//4) = (4, 2) -> 97.
    assert_eq!(active(&coder, &[0.9, -0.55]), [15, 41, 71, 97]);

    // (1.5, -3.0) clamps to (1, -1): q = (16, 0).
    // c0 = (16 + t) // 4 = 4; c1 = 3t // 4 = 0, 0, 1, 2 -> 20, 45, 71, 97.
    assert_eq!(active(&coder, &[1.5, -3.0]), [20, 45, 71, 97]);
}

#[test]
fn tileswrap_reference_2d() {
    // Input 1 wraps: count 2, so 5 * 2 = 10 per tiling, index = 10 t + 2 c0 + c1, n = 40.
    // tileswrap offsets input 1 by (3t mod 4) = 0, 3, 2, 1 and takes c1 mod 2.
    let coder = TileCoderBuilder::new(2, 4)
        .group(joint_2d().wrapping(1))
        .build()
        .unwrap();
    assert_eq!(coder.len(), 40);

    // (0.3, 0.2): q = (4, 4); c0 = 1; c1 = (4 + 0|3|2|1) // 4 mod 2 = 1 -> 10 t + 3.
    assert_eq!(active(&coder, &[0.3, 0.2]), [3, 13, 23, 33]);
    // (0.3, 0.9): q1 = floor(1.9 * 4) = 7; c1 = 7//4, 10//4, 9//4, 8//4 = 1, 2, 2, 2
    // mod 2 = 1, 0, 0, 0 -> 3, 12, 22, 32. (Unreduced offsets would give 13//4 = 3 -> 1 at t=2.)
    assert_eq!(active(&coder, &[0.3, 0.9]), [3, 12, 22, 32]);
    // (0.3, 1.0) is (0.3, -1.0) on the circle: q1 = 0, c1 = 0 -> 10 t + 2.
    assert_eq!(active(&coder, &[0.3, 1.0]), [2, 12, 22, 32]);
    assert_eq!(active(&coder, &[0.3, -1.0]), [2, 12, 22, 32]);
    assert_eq!(active(&coder, &[0.3, 3.0]), [2, 12, 22, 32]);
}

#[test]
fn wrap_around_single() {
    // Angle in degrees over [0, 360), 6 tiles of 60 degrees, 4 tilings: index = 6 t + c, n = 24.
    let wrap = TileCoderBuilder::new(1, 4)
        .group(TileGroup::single(0, 0.0, 360.0, 6).wrapping(0))
        .build()
        .unwrap();
    assert_eq!(wrap.len(), 24);
    // lo and hi are the same point: q = 0, c = t // 4 = 0.
    let at_lo = active(&wrap, &[0.0]);
    assert_eq!(at_lo, [0, 6, 12, 18]);
    assert_eq!(active(&wrap, &[360.0]), at_lo);
    assert_eq!(active(&wrap, &[720.0]), at_lo);
    assert_eq!(active(&wrap, &[-360.0]), at_lo);
    // -90 is 270: f = 4.5, q = 18, c = (18 + t) // 4 = 4, 4, 5, 5.
    assert_eq!(active(&wrap, &[-90.0]), [4, 10, 17, 23]);
    assert_eq!(active(&wrap, &[270.0]), [4, 10, 17, 23]);

    // Just below hi and just above lo are neighbours: q = 23 and 0.
    // c = (23 + t) // 4 mod 6 = 5, 0, 0, 0 against 0, 0, 0, 0: they share 3 of 4 tilings.
    let below_hi = active(&wrap, &[359.999]);
    let above_lo = active(&wrap, &[0.001]);
    assert_eq!(below_hi, [5, 6, 12, 18]);
    assert_eq!(above_lo, [0, 6, 12, 18]);
    assert_eq!(shared(&below_hi, &above_lo), 3);

    // Without wrap-around they are the two ends of the range and share nothing
    // (count = floor((24 + 3) / 4) + 1 = 7; c = 5, 6, 6, 6 against 0).
    let flat = TileCoderBuilder::new(1, 4)
        .group(TileGroup::single(0, 0.0, 360.0, 6))
        .build()
        .unwrap();
    assert_eq!(flat.len(), 28);
    assert_eq!(active(&flat, &[359.999]), [5, 13, 20, 27]);
    assert_eq!(active(&flat, &[0.001]), [0, 7, 14, 21]);
}

#[test]
fn generalisation() {
    let n = 8;
    let tiles = 10;
    let one = TileCoderBuilder::new(1, n)
        .group(TileGroup::single(0, 0.0, 1.0, tiles))
        .build()
        .unwrap();
    let two = TileCoderBuilder::new(2, n)
        .group(TileGroup::joint(&[
            (0, 0.0, 1.0, tiles),
            (1, 0.0, 1.0, tiles),
        ]))
        .build()
        .unwrap();
    // Less than 1/N of a tile in sensor units.
    let close = 0.999 / (n * tiles) as f64;
    let tile = 1.0 / tiles as f64;
    let mut rng = Lcg(7);
    for _ in 0..2_000 {
        // 1-D: q differs by at most 1, which moves one tiling's boundary at most.
        let x = rng.range(0.0, 1.0 - close);
        let dx = rng.range(0.0, close);
        let a = active(&one, &[x]);
        let b = active(&one, &[x + dx]);
        assert!(shared(&a, &b) >= n - 1, "x = {x}, dx = {dx}: {a:?} {b:?}");

        // 2-D: offsets (2i + 1) t are coprime with N = 8, so each input moves at most one tiling.
        let y = rng.range(0.0, 1.0 - close);
        let dy = rng.range(0.0, close);
        let a = active(&two, &[x, y]);
        let b = active(&two, &[x + dx, y + dy]);
        assert!(
            shared(&a, &b) >= n - 2,
            "({x}, {y}) + ({dx}, {dy}): {a:?} {b:?}"
        );

        // More than one tile apart in one input: q differs by more than N, no tiling agrees.
        let far = rng.range(1.01 * tile, 3.0 * tile);
        let x = rng.range(0.0, 1.0 - far);
        let a = active(&one, &[x]);
        let b = active(&one, &[x + far]);
        assert_eq!(shared(&a, &b), 0, "x = {x}, far = {far}");
        let a = active(&two, &[x, y]);
        let b = active(&two, &[x + far, y]);
        assert_eq!(shared(&a, &b), 0, "({x}, {y}), far = {far}");
    }
}

/// Two groups (a joint 2-D one and a wrapping angle) and a bias, hashed into `size`.
fn hashed(size: usize, seed: u64) -> TileCoder {
    TileCoderBuilder::new(3, 4)
        .group(joint_2d())
        .group(TileGroup::single(2, 0.0, 360.0, 6).wrapping(0))
        .bias(true)
        .hashed(size, seed)
        .build()
        .unwrap()
}

#[test]
fn hashed_layout_pinned() {
    // These vectors pin the fixed hash (splitmix64 finaliser chain over seed, group,
    // tiling, coordinates). They were computed once with this implementation; if
    // they change, every saved hashed model's features change: do not update them lightly.
    let coder = hashed(4_096, 42);
    assert_eq!(coder.len(), 4_097);
    assert_eq!(coder.max_active(), 9);
    assert_eq!(coder.bias(), Some(4_096));
    // Same coordinates as tiles3_reference_2d and wrap_around_single: group 0 at
    // (1,1) (1,1) (1,2) (1,3), group 1 at c = 0 in tilings 0..4. Checked against an
    // independent Python reimplementation of the hash.
    assert_eq!(
        active(&coder, &[0.3, 0.2, 0.0]),
        [108, 376, 436, 1497, 1575, 2156, 2258, 2917, 4_096]
    );
    assert_eq!(
        active(&coder, &[0.9, -0.55, 270.0]),
        [561, 659, 958, 1070, 2471, 2621, 3372, 3968, 4_096]
    );
    // Another seed, other indices.
    assert_eq!(
        active(&hashed(4_096, 43), &[0.3, 0.2, 0.0]),
        [372, 681, 1359, 2153, 2252, 2673, 3347, 3716, 4_096]
    );
}

#[test]
fn hashed_layout_matches_dense_sharing() {
    // The hash sees exactly the coordinates: with a huge table (collisions ~1e-8
    // per pair) two points share as many hashed features as dense ones.
    let dense = TileCoderBuilder::new(3, 4)
        .group(joint_2d())
        .group(TileGroup::single(2, 0.0, 360.0, 6).wrapping(0))
        .bias(true)
        .build()
        .unwrap();
    let big = hashed(1 << 31, 5);
    let mut rng = Lcg(11);
    for _ in 0..2_000 {
        let p = [
            rng.range(-0.2, 1.2),
            rng.range(-1.2, 1.2),
            rng.range(-400.0, 400.0),
        ];
        let d = [
            rng.range(-0.3, 0.3),
            rng.range(-0.6, 0.6),
            rng.range(-90.0, 90.0),
        ];
        let q = [p[0] + d[0], p[1] + d[1], p[2] + d[2]];
        let (dp, dq) = (active(&dense, &p), active(&dense, &q));
        let (hp, hq) = (active(&big, &p), active(&big, &q));
        assert_eq!(hp.len(), 9, "{p:?}");
        assert_eq!(shared(&hp, &hq), shared(&dp, &dq), "{p:?} {q:?}");
    }
}

#[test]
fn hashed_layout_collisions_merge() {
    // One hashed index: all 8 tiles collide into index 0, the bias is 1.
    let coder = hashed(1, 42);
    assert_eq!(coder.len(), 2);
    assert_eq!(active(&coder, &[0.3, 0.2, 10.0]), [0, 1]);
    // Without a bias.
    let coder = TileCoderBuilder::new(1, 8)
        .group(TileGroup::single(0, 0.0, 1.0, 4))
        .hashed(1, 0)
        .build()
        .unwrap();
    assert_eq!(coder.len(), 1);
    assert_eq!(coder.bias(), None);
    assert_eq!(active(&coder, &[0.5]), [0]);
}

#[test]
fn output_sorted_unique_random() {
    let groups = [
        TileGroup::single(0, -1.0, 1.0, 7),
        joint_2d(),
        TileGroup::joint(&[(3, 0.0, 6.5, 3), (0, -2.0, 2.0, 4), (2, 0.0, 1.0, 9)]).wrapping(0),
        TileGroup::single(4, -3.0, 3.0, 1).wrapping(0),
    ];
    let coders = [
        TileCoderBuilder::new(5, 5)
            .groups(groups.clone())
            .build()
            .unwrap(),
        TileCoderBuilder::new(5, 5)
            .groups(groups.clone())
            .bias(true)
            .build()
            .unwrap(),
        TileCoderBuilder::new(5, 5)
            .groups(groups.clone())
            .bias(true)
            .hashed(61, 3)
            .build()
            .unwrap(),
        TileCoderBuilder::new(5, 5)
            .groups(groups)
            .hashed(100_003, 9)
            .build()
            .unwrap(),
    ];
    let mut rng = Lcg(2024);
    for coder in &coders {
        let mut out = Vec::new();
        coder.active(&[0.0; 5], &mut out);
        let (capacity, ptr) = (out.capacity(), out.as_ptr());
        assert!(capacity >= coder.max_active());
        for _ in 0..10_000 {
            let obs: Vec<f64> = (0..5).map(|_| rng.range(-10.0, 10.0)).collect();
            coder.active(&obs, &mut out);
            assert_sorted_unique(&out, coder.len());
            assert!(out.len() <= coder.max_active());
            if coder.layout() == Default::default() {
                // Dense: no collisions, every (group, tiling) is its own index.
                assert_eq!(out.len(), coder.max_active());
            }
            if let Some(bias) = coder.bias() {
                assert_eq!(*out.last().unwrap(), bias);
            }
        }
        // The buffer was never reallocated.
        assert_eq!((out.capacity(), out.as_ptr()), (capacity, ptr));
    }
}

/// The error message of a configuration that must not build.
fn refused(builder: TileCoderBuilder) -> String {
    builder
        .build()
        .expect_err("configuration should be refused")
        .to_string()
}

#[test]
fn invalid_configurations() {
    let ok = TileGroup::single(0, 0.0, 1.0, 4);
    let msg = refused(TileCoderBuilder::new(1, 0).group(ok.clone()));
    assert!(
        msg.contains("tilings") && msg.contains("at least 1"),
        "{msg}"
    );

    let msg = refused(
        TileCoderBuilder::new(2, 4)
            .group(ok.clone())
            .group(TileGroup::single(1, 1.0, 1.0, 4)),
    );
    assert!(msg.contains("tile group 1, input 0: range"), "{msg}");
    let msg = refused(TileCoderBuilder::new(1, 4).group(TileGroup::single(0, 2.0, 1.0, 4)));
    assert!(msg.contains("range") && msg.contains("lo < hi"), "{msg}");
    let msg = refused(TileCoderBuilder::new(1, 4).group(TileGroup::single(0, f64::NAN, 1.0, 4)));
    assert!(msg.contains("range"), "{msg}");
    let msg =
        refused(TileCoderBuilder::new(1, 4).group(TileGroup::single(0, -f64::MAX, f64::MAX, 4)));
    assert!(msg.contains("range") && msg.contains("too wide"), "{msg}");

    let msg = refused(
        TileCoderBuilder::new(2, 4).group(TileGroup::joint(&[(0, 0.0, 1.0, 4), (1, 0.0, 1.0, 0)])),
    );
    assert!(
        msg.contains("tile group 0, input 1: tiles") && msg.contains("at least 1"),
        "{msg}"
    );

    let msg = refused(TileCoderBuilder::new(3, 4).group(TileGroup::single(3, 0.0, 1.0, 4)));
    assert!(
        msg.contains("sensor") && msg.contains("3 is out of range") && msg.contains("3 sensors"),
        "{msg}"
    );

    let msg = refused(TileCoderBuilder::new(3, 4).group(TileGroup::joint(&[])));
    assert!(msg.contains("tile group 0: inputs"), "{msg}");
    let seventeen: Vec<_> = (0..17).map(|k| (k, 0.0, 1.0, 2)).collect();
    let msg = refused(TileCoderBuilder::new(17, 4).group(TileGroup::joint(&seventeen)));
    assert!(msg.contains("inputs") && msg.contains("16"), "{msg}");

    let mut short = ok.clone();
    short.hi.clear();
    let msg = refused(TileCoderBuilder::new(1, 4).group(short));
    assert!(
        msg.contains("tile group 0: hi") && msg.contains("0 entries for 1 inputs"),
        "{msg}"
    );
    let msg = refused(TileCoderBuilder::new(1, 4).group(ok.clone().wrapping(3)));
    assert!(msg.contains("tile group 0: wrap"), "{msg}");

    let msg = refused(TileCoderBuilder::new(1, 4).group(ok.clone()).hashed(0, 1));
    assert!(
        msg.contains("hashed size") && msg.contains("at least 1"),
        "{msg}"
    );

    let msg = refused(TileCoderBuilder::new(1, 4));
    assert!(msg.contains("no features"), "{msg}");

    // 65,536 tiles a side: per tiling (2^16 + 1) * (2^16 + 2) > 2^32 dense features...
    let huge = TileGroup::joint(&[(0, 0.0, 1.0, 1 << 16), (1, 0.0, 1.0, 1 << 16)]);
    let msg = refused(TileCoderBuilder::new(2, 4).group(huge.clone()));
    assert!(msg.contains("u32"), "{msg}");
    // ...which hashing handles.
    let coder = TileCoderBuilder::new(2, 4)
        .group(huge)
        .hashed(1 << 20, 0)
        .build()
        .unwrap();
    assert_eq!(coder.len(), 1 << 20);

    // tiles x tilings beyond 2^52 cannot be quantised exactly.
    let msg = refused(
        TileCoderBuilder::new(1, 1 << 10)
            .group(TileGroup::single(0, 0.0, 1.0, 1 << 43))
            .hashed(8, 0),
    );
    assert!(msg.contains("tiles") && msg.contains("2^52"), "{msg}");
}

#[test]
fn bias_only() {
    let coder = TileCoderBuilder::new(0, 1).bias(true).build().unwrap();
    assert_eq!(
        (coder.len(), coder.max_active(), coder.bias()),
        (1, 1, Some(0))
    );
    assert_eq!(active(&coder, &[]), [0]);
}

/// The dense layout's column order is a permutation that puts the features an
/// observation activates in one group, one per tiling, side by side: the
/// nexting coder's 8 features of a sensor fall within 16 columns, where by
/// index they span about 7 * 13.
#[test]
fn column_order_is_a_permutation_that_clusters_an_observations_features() {
    let coder = horde::workload::tile_coder();
    let order = coder
        .column_order()
        .expect("a dense coder has a column order");
    let mut seen = vec![false; coder.len()];
    for &c in &order {
        assert!(
            !std::mem::replace(&mut seen[c as usize], true),
            "column {c} twice"
        );
    }
    assert!(seen.iter().all(|&s| s));
    let mut sensors = horde::workload::Sensors::new(5);
    let mut x = Vec::new();
    for _ in 0..200 {
        coder.active(sensors.step(), &mut x);
        for k in 0..57 {
            let of_sensor: Vec<u32> = x.iter().copied().filter(|&j| j / 104 == k).collect();
            assert_eq!(of_sensor.len(), 8);
            let cols: Vec<u32> = of_sensor.iter().map(|&j| order[j as usize]).collect();
            let span = cols.iter().max().unwrap() - cols.iter().min().unwrap();
            let index_span = of_sensor.iter().max().unwrap() - of_sensor.iter().min().unwrap();
            assert!(span < 16, "sensor {k}: columns {cols:?}");
            assert!(index_span > 7 * 12, "sensor {k}: indices {of_sensor:?}");
        }
    }
}
