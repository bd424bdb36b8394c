//! Soaks: periodic checkpoint round trips reload bit-identically, nothing
//! turns non-finite, and resident memory stays flat after the warm-up.

use horde::soak::{SoakOptions, soak};

fn options(steps: u64, every: u64, name: &str) -> SoakOptions {
    let mut opts = SoakOptions::new(steps, every);
    opts.checkpoint = std::env::temp_dir().join(format!(
        "horde-soak-test-{name}-{}.ckpt",
        std::process::id()
    ));
    opts
}

#[test]
fn checkpoint_round_trips_during_a_run_reload_bit_identically() {
    let mut opts = options(2_000, 500, "short");
    opts.demons = 600;
    opts.threads = 1;
    let r = soak(&opts).unwrap();
    assert_eq!(
        r.round_trips, 5,
        "the warm-up's round trip and one every 500 steps"
    );
    assert!(r.round_trips_identical);
    assert_eq!(r.nonfinite, 0);
    assert!(
        r.checkpoint_bytes > 600 * 5_929 * 4,
        "every weight is in the file"
    );
    assert!(
        !opts.checkpoint.exists(),
        "the soak cleans up its checkpoint"
    );
}

#[test]
fn a_mix_of_every_kind_of_demon_reloads_bit_identically_with_episode_ends() {
    let mut opts = options(3_000, 500, "mix");
    opts.demons = 300;
    opts.threads = 2;
    opts.mix = true;
    let r = soak(&opts).unwrap();
    assert_eq!(r.horde, "mix");
    assert_eq!(r.round_trips, 7);
    assert!(r.round_trips_identical);
    assert_eq!(r.nonfinite, 0);
    assert!(r.episodes > 10, "{} episode ends", r.episodes);
}

#[test]
fn a_soak_refuses_zero_steps_demons_threads_or_interval_by_name() {
    for (flag, set) in [
        (
            "--steps",
            (|o: &mut SoakOptions| o.steps = 0) as fn(&mut SoakOptions),
        ),
        ("--demons", |o| o.demons = 0),
        ("--threads", |o| o.threads = 0),
        ("--every", |o| o.every = 0),
    ] {
        let mut opts = options(10, 5, "zero");
        set(&mut opts);
        let e = soak(&opts).unwrap_err().to_string();
        assert!(e.contains(flag), "{flag}: {e}");
    }
}

/// The long soak of issue 7: the default nexting horde (6,156 demons) for
/// 1,000,000 steps with a round trip every 50,000, on one thread. It takes
/// about 20 minutes (18 on the project's 2-core machine):
///
/// ```sh
/// cargo test --release --test app soak:: -- --ignored --nocapture
/// # or, with the same figures printed by the binary:
/// cargo run --release -- soak --steps 1000000 --threads 1
/// ```
#[test]
#[ignore = "runs for about 20 minutes; see the doc comment for the command"]
fn a_million_step_soak_ends_with_flat_memory_and_no_non_finite_value() {
    let mut opts = options(1_000_000, 50_000, "million");
    opts.threads = 1;
    let r = soak(&opts).unwrap();
    println!("{}", r.line());
    assert_eq!(r.round_trips, 21);
    assert!(r.round_trips_identical);
    assert_eq!(r.nonfinite, 0);
    assert!(
        r.rss_growth_percent.abs() <= 5.0,
        "resident memory moved {:+.2}% after the warm-up",
        r.rss_growth_percent
    );
}
