//! Reaction time against demon count for one schedule: the longer the
//! learning step (more demons), the later a standard agent reacts.
//!
//! Run with `cargo run --release --example scale_demons [schedule]`
//! (standard, reactive, concurrent or interruptible; default standard).

use horde::experiment::{StopOptions, arm_preset, run_stop};
use horde::schedule::Schedule;

fn main() -> horde::Result<()> {
    let schedule: Schedule = std::env::args()
        .nth(1)
        .map_or(Ok(Schedule::Standard), |s| s.parse())?;
    println!(
        "{:>8} {:>10} {:>14} {:>14}",
        "demons", "step ms", "reaction ms", "steps"
    );
    for demons in [0, 20_000, 60_000, 120_000] {
        let mut opts = StopOptions::new(demons, arm_preset());
        opts.schedules = vec![schedule];
        opts.trials = 1;
        opts.episodes = 10;
        let run = run_stop(&opts, |_, _| {})?;
        let s = &run.summaries[0];
        let step = s.step_ms;
        let reaction = s.reaction_median_ms;
        println!(
            "{demons:>8} {step:>10.2} {reaction:>14.3} {:>14.2}",
            if step > 0.0 {
                reaction / step
            } else {
                f64::NAN
            }
        );
    }
    Ok(())
}
