//! No panic is reachable from input: thousands of random mutations of real
//! demon files and of real checkpoints (of a batched horde, of a horde with
//! every kind of demon, of an agent) are each refused with an error or
//! accepted, never a panic or an abort.

use std::panic::{AssertUnwindSafe, catch_unwind};

use proptest::prelude::*;

use horde::Horde;
use horde::preset::Preset;
use horde::workload;

use crate::common::{Draw, Lcg, Tape};

fn mutate(rng: &mut impl Draw, text: &str) -> String {
    let mut chars: Vec<char> = text.chars().collect();
    let pieces = [
        '=', '[', ']', '{', '}', ',', '"', '.', '-', '\n', '0', '9', 'e', ' ', '#', '\u{e9}',
    ];
    for _ in 0..1 + rng.index(4) {
        if chars.is_empty() {
            break;
        }
        let k = rng.index(chars.len());
        match rng.index(4) {
            0 => {
                chars.remove(k);
            }
            1 => chars.insert(k, rng.choose(&pieces)),
            2 => chars[k] = rng.choose(&pieces),
            _ => {
                let j = rng.index(chars.len());
                chars.swap(k, j);
            }
        }
    }
    chars.into_iter().collect()
}

/// Parses `text` as a preset and builds up to 50 of its demons: Ok(true)
/// accepted, Ok(false) refused with an error, Err a panic.
fn parse_and_build(text: &str) -> Result<bool, ()> {
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        let preset = Preset::parse("mutated.toml", text)?;
        let mut b = Horde::builder(preset.tile_coder());
        for spec in preset.demons(preset.len().min(50)) {
            b.add(spec)?;
        }
        b.build().map(|_| ())
    }));
    outcome.map(|r| r.is_ok()).map_err(|_| ())
}

fn presets() -> [&'static str; 2] {
    [horde::preset::BUILT_IN[0].1, horde::preset::BUILT_IN[1].1]
}

#[test]
fn mutated_demon_files_are_both_accepted_and_refused() {
    let mut rng = Lcg(42);
    let (mut ok, mut refused) = (0, 0);
    for i in 0..1_000 {
        let text = mutate(&mut rng, presets()[i % 2]);
        match parse_and_build(&text) {
            Ok(true) => ok += 1,
            Ok(false) => refused += 1,
            Err(()) => panic!("mutation {i} made the parser panic:\n{text}"),
        }
    }
    assert!(ok > 30 && refused > 30, "{ok} accepted, {refused} refused");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2_000, ..ProptestConfig::default() })]

    #[test]
    fn mutated_demon_files_never_panic(which in 0..2usize, draws in prop::collection::vec(any::<u16>(), 0..24)) {
        let text = mutate(&mut Tape::new(draws), presets()[which]);
        prop_assert!(parse_and_build(&text).is_ok(), "the parser panicked on:\n{}", text);
    }
}

/// Mutates `bytes` past the header, re-seals length and checksum so that the
/// decoder itself sees the damage, and writes the result to `path`.
fn mutate_sealed(rng: &mut impl Draw, bytes: &[u8], path: &std::path::Path, truncate: bool) {
    let h = horde::checkpoint::HEADER;
    let mut b = bytes.to_vec();
    for _ in 0..1 + rng.index(8) {
        let k = h + rng.index(b.len() - h);
        b[k] = (rng.unit() * 256.0) as u8;
    }
    if truncate {
        let cut = h + rng.index(b.len() - h);
        b.truncate(cut);
    }
    let len = (b.len() - h) as u64;
    b[12..20].copy_from_slice(&len.to_le_bytes());
    let sum = horde::checkpoint::checksum(&b[h..]);
    b[20..28].copy_from_slice(&sum.to_le_bytes());
    std::fs::write(path, &b).unwrap();
}

/// An agent over 30 demons of the arm preset.
fn agent() -> horde::agent::Agent {
    use horde::control::{ControlParams, SarsaLambda};
    horde::agent::Agent::new(
        Box::new(SarsaLambda::new(2, 2, ControlParams::default()).unwrap()),
        Box::new(horde::features::OneHot {
            sensor: 0,
            states: 2,
            sensors: horde::env::ARM_SENSORS.len(),
        }),
        horde::experiment::build_load(&horde::experiment::arm_preset(), 30, 1).unwrap(),
        horde::agent::AgentParams::default(),
    )
    .unwrap()
}

/// A horde of 24 nexting demons on one thread.
fn nexting() -> Horde {
    let mut b = Horde::builder(workload::tile_coder()).threads(1);
    for s in workload::demons(24, 1) {
        b.add(s).unwrap();
    }
    b.build().unwrap()
}

/// Real checkpoints to mutate: of a horde with every kind of demon, of an
/// agent, and of a nexting horde, saved once.
fn checkpoints() -> &'static [Vec<u8>; 3] {
    static SAVED: std::sync::OnceLock<[Vec<u8>; 3]> = std::sync::OnceLock::new();
    SAVED.get_or_init(|| {
        use crate::common::kinds::{average, every_kind, stream};
        let dir = std::env::temp_dir().join(format!("horde-no-panic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("good.ckpt");
        let s = stream(3, 40);
        let mut h = every_kind(average("user"));
        h.start(&s[0].0).unwrap();
        for (o, taken, terminal) in &s[1..] {
            h.step_after(*taken, o, *terminal).unwrap();
        }
        h.save_checkpoint(&path).unwrap();
        let kinds = std::fs::read(&path).unwrap();
        let mut a = agent();
        let mut env =
            horde::env::SyncEmergencyStop::new(horde::env::SyncEmergencyStopParams::seeded(1))
                .unwrap();
        a.run_sync_episode(&mut env).unwrap();
        a.save_checkpoint(&path).unwrap();
        let agents = std::fs::read(&path).unwrap();
        let mut h = nexting();
        let mut sensors = workload::Sensors::new(1);
        h.start(sensors.values()).unwrap();
        for _ in 0..10 {
            h.step(sensors.step(), false).unwrap();
        }
        h.save_checkpoint(&path).unwrap();
        [kinds, agents, std::fs::read(&path).unwrap()]
    })
}

/// Loads checkpoint `which` of [`checkpoints`], mutated and re-sealed, into
/// a fresh horde or agent: Ok(true) loaded, Ok(false) refused, Err a panic.
fn load_mutated(
    which: usize,
    draws: Vec<u16>,
    truncate: bool,
    path: &std::path::Path,
) -> Result<bool, ()> {
    mutate_sealed(&mut Tape::new(draws), &checkpoints()[which], path, truncate);
    let outcome = match which {
        0 => {
            let mut target =
                crate::common::kinds::every_kind(crate::common::kinds::average("user"));
            catch_unwind(AssertUnwindSafe(|| target.load_checkpoint(path)))
        }
        1 => {
            let mut target = agent();
            catch_unwind(AssertUnwindSafe(|| target.load_checkpoint(path)))
        }
        _ => {
            let mut target = nexting();
            catch_unwind(AssertUnwindSafe(|| target.load_checkpoint(path)))
        }
    };
    outcome.map(|r| r.is_ok()).map_err(|_| ())
}

fn mutated_path(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("horde-no-panic-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn mutated_checkpoints_are_both_loaded_and_refused() {
    let path = mutated_path("coverage.ckpt");
    let mut rng = Lcg(11);
    let (mut loaded, mut refused) = (0, 0);
    for i in 0..300 {
        let draws = (0..20).map(|_| rng.index(65_536) as u16).collect();
        match load_mutated(i % 3, draws, i % 4 == 0, &path) {
            Ok(true) => loaded += 1,
            Ok(false) => refused += 1,
            Err(()) => panic!("mutation {i} made the checkpoint decoder panic"),
        }
    }
    assert!(
        loaded > 30 && refused > 30,
        "{loaded} loaded, {refused} refused"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 600, ..ProptestConfig::default() })]

    /// Checkpoints of every demon kind, of agents and of a nexting horde,
    /// mutated and re-sealed so that the decoder itself sees the damage.
    #[test]
    fn mutated_checkpoints_never_panic_even_with_a_valid_checksum(
        which in 0..3usize,
        draws in prop::collection::vec(any::<u16>(), 0..20),
        truncate in any::<bool>(),
    ) {
        let path = mutated_path("mutated.ckpt");
        prop_assert!(load_mutated(which, draws, truncate, &path).is_ok(), "the decoder panicked");
    }
}

#[test]
fn a_forged_length_inside_a_sealed_checkpoint_is_an_error_not_an_allocation() {
    let dir = std::env::temp_dir().join(format!("horde-no-panic-length-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("string.ckpt");
    horde::checkpoint::save(&path, &"hello".to_string()).unwrap();
    let mut b = std::fs::read(&path).unwrap();
    let h = horde::checkpoint::HEADER;
    // bincode's varint: 253, then the length as a little-endian u64 (2^60 bytes).
    let mut payload = vec![253u8];
    payload.extend_from_slice(&(1u64 << 60).to_le_bytes());
    payload.extend_from_slice(b"hello");
    b.truncate(h);
    b.extend_from_slice(&payload);
    b[12..20].copy_from_slice(&(payload.len() as u64).to_le_bytes());
    let sum = horde::checkpoint::checksum(&payload);
    b[20..28].copy_from_slice(&sum.to_le_bytes());
    std::fs::write(&path, &b).unwrap();
    let e = horde::checkpoint::load::<String>(&path)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(&path.display().to_string()) && e.contains("decode"),
        "{e}"
    );
    let e = horde::checkpoint::from_bytes::<Vec<String>>(&payload).unwrap_err();
    assert!(e.to_string().contains("decode"), "{e}");
}
