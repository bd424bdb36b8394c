//! No panic is reachable from input: thousands of random mutations of real
//! demon files and of real checkpoints (of a batched horde, of a horde with
//! every kind of demon, of an agent) are each refused with an error or
//! accepted, never a panic or an abort.

use std::panic::{AssertUnwindSafe, catch_unwind};

use horde::Horde;
use horde::preset::Preset;
use horde::workload;

use crate::common::Lcg;

fn mutate(rng: &mut Lcg, text: &str) -> String {
    let mut chars: Vec<char> = text.chars().collect();
    let pieces = [
        '=', '[', ']', '{', '}', ',', '"', '.', '-', '\n', '0', '9', 'e', ' ', '#', '\u{e9}',
    ];
    for _ in 0..1 + rng.below(4) {
        if chars.is_empty() {
            break;
        }
        let k = rng.below(chars.len());
        match rng.below(4) {
            0 => {
                chars.remove(k);
            }
            1 => chars.insert(k, rng.pick(&pieces)),
            2 => chars[k] = rng.pick(&pieces),
            _ => {
                let j = rng.below(chars.len());
                chars.swap(k, j);
            }
        }
    }
    chars.into_iter().collect()
}

#[test]
fn mutated_demon_files_never_panic() {
    let mut rng = Lcg(42);
    let texts = [
        std::fs::read_to_string("demons/nexting.toml").unwrap(),
        std::fs::read_to_string("demons/arm.toml").unwrap(),
    ];
    let (mut ok, mut refused) = (0, 0);
    for i in 0..3_000 {
        let text = mutate(&mut rng, &texts[i % 2]);
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            let preset = Preset::parse("mutated.toml", &text)?;
            let mut b = Horde::builder(preset.tile_coder());
            for spec in preset.demons(preset.len().min(50)) {
                b.add(spec)?;
            }
            b.build().map(|_| ())
        }));
        match outcome {
            Ok(Ok(())) => ok += 1,
            Ok(Err(_)) => refused += 1,
            Err(_) => panic!("mutation {i} made the parser panic:\n{text}"),
        }
    }
    assert!(
        ok > 100 && refused > 100,
        "{ok} accepted, {refused} refused"
    );
}

/// Mutates `bytes` past the header, re-seals length and checksum so that the
/// decoder itself sees the damage, and writes the result to `path`.
fn mutate_sealed(rng: &mut Lcg, bytes: &[u8], path: &std::path::Path, i: usize) {
    let h = horde::checkpoint::HEADER;
    let mut b = bytes.to_vec();
    for _ in 0..1 + rng.below(8) {
        let k = h + rng.below(b.len() - h);
        b[k] = (rng.next() * 256.0) as u8;
    }
    if i.is_multiple_of(3) {
        let cut = h + rng.below(b.len() - h);
        b.truncate(cut);
    }
    let len = (b.len() - h) as u64;
    b[12..20].copy_from_slice(&len.to_le_bytes());
    let sum = horde::checkpoint::checksum(&b[h..]);
    b[20..28].copy_from_slice(&sum.to_le_bytes());
    std::fs::write(path, &b).unwrap();
}

#[test]
fn mutated_checkpoints_of_every_demon_kind_and_of_agents_never_panic() {
    use crate::common::kinds::{average, every_kind, stream};
    let dir = std::env::temp_dir().join(format!("horde-no-panic-kinds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("kinds.ckpt");
    let s = stream(3, 40);
    let mut h = every_kind(average("user"));
    h.start(&s[0].0).unwrap();
    for (o, taken, terminal) in &s[1..] {
        h.step_after(*taken, o, *terminal).unwrap();
    }
    h.save_checkpoint(&good).unwrap();
    let kinds = std::fs::read(&good).unwrap();

    let agent = || {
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
    };
    let mut a = agent();
    let mut env =
        horde::env::SyncEmergencyStop::new(horde::env::SyncEmergencyStopParams::seeded(1)).unwrap();
    a.run_sync_episode(&mut env).unwrap();
    a.save_checkpoint(&good).unwrap();
    let agents = std::fs::read(&good).unwrap();

    let mut rng = Lcg(11);
    let path = dir.join("mutated.ckpt");
    let (mut loaded, mut refused) = (0, 0);
    for i in 0..600 {
        let outcome = if i % 2 == 0 {
            mutate_sealed(&mut rng, &kinds, &path, i);
            let mut target = every_kind(average("user"));
            catch_unwind(AssertUnwindSafe(|| target.load_checkpoint(&path)))
        } else {
            mutate_sealed(&mut rng, &agents, &path, i);
            let mut target = agent();
            catch_unwind(AssertUnwindSafe(|| target.load_checkpoint(&path)))
        };
        match outcome {
            Ok(Ok(())) => loaded += 1,
            Ok(Err(_)) => refused += 1,
            Err(_) => panic!("mutation {i} made the checkpoint decoder panic"),
        }
    }
    assert!(
        loaded > 100 && refused > 100,
        "{loaded} loaded, {refused} refused"
    );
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

#[test]
fn mutated_checkpoints_never_panic_even_with_a_valid_checksum() {
    let dir = std::env::temp_dir().join(format!("horde-no-panic-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("good.ckpt");
    let build = || {
        let mut b = Horde::builder(workload::tile_coder()).threads(1);
        for s in workload::demons(24, 1) {
            b.add(s).unwrap();
        }
        b.build().unwrap()
    };
    let mut h = build();
    let mut sensors = workload::Sensors::new(1);
    h.start(sensors.values()).unwrap();
    for _ in 0..10 {
        h.step(sensors.step(), false).unwrap();
    }
    h.save_checkpoint(&good).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    let mut rng = Lcg(7);
    let path = dir.join("mutated.ckpt");
    for i in 0..400 {
        let mut b = bytes.clone();
        for _ in 0..1 + rng.below(8) {
            let k = 28 + rng.below(b.len() - 28);
            b[k] = (rng.next() * 256.0) as u8;
        }
        if i % 3 == 0 {
            let cut = 28 + rng.below(b.len() - 28);
            b.truncate(cut);
        }
        // Re-seal length and checksum so that the decoder itself sees the damage.
        let len = (b.len() - 28) as u64;
        b[12..20].copy_from_slice(&len.to_le_bytes());
        let sum = horde::checkpoint::checksum(&b[28..]);
        b[20..28].copy_from_slice(&sum.to_le_bytes());
        std::fs::write(&path, &b).unwrap();
        let mut target = build();
        let outcome = catch_unwind(AssertUnwindSafe(|| target.load_checkpoint(&path)));
        assert!(
            outcome.is_ok(),
            "mutation {i} made the checkpoint decoder panic"
        );
    }
}
