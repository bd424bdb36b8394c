//! Adding your own demons to a horde: a user-written cumulant and
//! continuation on the batched fast path, and a user-written learner through
//! the `Demon` trait, all learning from the same sensor stream and saved in
//! one checkpoint.
//!
//! Run with `cargo run --release --example custom_demon`.

use horde::horde::{Demon, Experience};
use horde::learn::{Answer, StepSize};
use horde::question::{Cumulant, Question, StateValue};
use horde::workload::{self, Sensors};
use horde::{DemonSpec, Horde};

/// A demon that is not TD at all: an exponential moving average of one sensor.
struct MovingAverage {
    sensor: usize,
    rate: f64,
    value: f64,
}

impl Demon for MovingAverage {
    fn name(&self) -> &str {
        "moving average of sensor 0"
    }
    fn start(&mut self, _x: &[u32], observation: &[f64]) {
        self.value = observation[self.sensor];
    }
    fn update(&mut self, t: &Experience<'_>) {
        self.value += self.rate * (t.observation[self.sensor] - self.value);
    }
    fn prediction(&self) -> f64 {
        self.value
    }
    // Without these two the horde refuses to save, naming this demon.
    fn save_state(&self) -> Option<Vec<u8>> {
        horde::checkpoint::to_bytes(&self.value).ok()
    }
    fn load_state(&mut self, state: &[u8]) -> horde::Result<()> {
        self.value = horde::checkpoint::from_bytes(state)?;
        Ok(())
    }
}

fn main() -> horde::Result<()> {
    let mut b = Horde::builder(workload::tile_coder());

    // Cumulant: how far sensor 3 is from a set point of 0.5.
    let error = Cumulant::custom(|o| (o[3] - 0.5).abs());
    // Continuation: look ~20 steps ahead, but stop counting once sensor 0 goes above 0.9.
    let until_high = StateValue::custom(|o| if o[0] > 0.9 { 0.0 } else { 0.95 });
    let far = b.add(DemonSpec::new(
        "discounted set-point error until sensor 0 is high",
        Question::new(error, until_high),
        Answer::td(0.9, StepSize::PerActive(0.1)),
    ))?;
    // Many demons can share one closure: they then share one trace.
    let near = b.add(DemonSpec::new(
        "sensor 3 over the next ~5 steps",
        Question::new(Cumulant::Sensor(3), 0.8),
        Answer::td(0.9, StepSize::PerActive(0.1)),
    ))?;
    let average = b.add_custom(Box::new(MovingAverage {
        sensor: 0,
        rate: 0.01,
        value: 0.0,
    }));

    let mut horde = b.build()?;
    let mut sensors = Sensors::new(7);
    horde.start(sensors.values())?;
    for t in 1..=5_000 {
        horde.step(sensors.step(), false)?;
        if t % 1_000 == 0 {
            println!(
                "step {t:>5}: {:.3} (set-point error ahead), {:.3} (sensor 3 ahead), {:.3} (average of sensor 0)",
                horde.prediction(far).unwrap(),
                horde.prediction(near).unwrap(),
                horde.prediction(average).unwrap(),
            );
        }
    }
    println!(
        "{} demons: {} batched groups and one user-written demon",
        horde.len(),
        horde.groups().len()
    );
    let path = std::env::temp_dir().join("custom_demon.ckpt");
    horde.save_checkpoint(&path)?;
    horde.load_checkpoint(&path)?;
    println!("saved and reloaded {}", path.display());
    std::fs::remove_file(&path).ok();
    Ok(())
}
