//! A short soak: periodic checkpoint round trips reload bit-identically and
//! nothing turns non-finite. (`horde soak --steps 1000000` is the long one.)

#[test]
fn checkpoint_round_trips_during_a_run_reload_bit_identically() {
    let path = std::env::temp_dir().join(format!("horde-soak-test-{}.ckpt", std::process::id()));
    let mut opts = horde::soak::SoakOptions::new(2_000, 500);
    opts.demons = 600;
    opts.threads = 1;
    opts.checkpoint = path.clone();
    let r = horde::soak::soak(&opts).unwrap();
    assert_eq!(r.round_trips, 4);
    assert!(r.round_trips_identical);
    assert_eq!(r.nonfinite, 0);
    assert!(!path.exists(), "the soak cleans up its checkpoint");
}
