//! The horde as an agent's knowledge backbone: a control learner whose only
//! input features are demon predictions.
//!
//! On the synchronous stop task, three demons predict the emergency flag at
//! three timescales from the raw sensors; SARSA(lambda) acts on a tile coding
//! of those three predictions and never sees the flag itself. Run with
//! `cargo run --release --example backbone`.

use horde::control::{ControlLearner, ControlParams, SarsaLambda, Transition};
use horde::env::{ARM_SENSORS, STOP, SyncEmergencyStop, SyncEmergencyStopParams, SyncEnv};
use horde::features::{FeatureMap, TileCoderBuilder, TileGroup};
use horde::learn::{Answer, StepSize};
use horde::question::{Cumulant, Question};
use horde::{DemonSpec, Horde};

fn main() -> horde::Result<()> {
    // The knowledge: is there an emergency, now and soon?
    let sensors = TileCoderBuilder::new(ARM_SENSORS.len(), 8)
        .groups((0..ARM_SENSORS.len()).map(|k| match k {
            0 => TileGroup::single(0, 0.0, 1.0, 2),
            1 => TileGroup::single(1, -1.2, 1.2, 8),
            _ => TileGroup::single(k, -4.0, 40.0, 4),
        }))
        .bias(true)
        .build()?;
    let mut b = Horde::builder(sensors);
    let gammas = [0.0, 0.5, 0.9];
    let ids: Vec<_> = gammas
        .iter()
        .map(|&g| {
            b.add(DemonSpec::new(
                format!("emergency at gamma {g}"),
                Question::new(Cumulant::Sensor(0), g),
                Answer::td(0.9, StepSize::PerActive(0.3)),
            ))
        })
        .collect::<horde::Result<_>>()?;
    let mut horde = b.build()?;

    // The controller sees only the demons' predictions, tile-coded.
    let knowledge = TileCoderBuilder::new(gammas.len(), 4)
        .groups((0..gammas.len()).map(|k| TileGroup::single(k, 0.0, 1.0 / (1.0 - gammas[k]), 4)))
        .bias(true)
        .build()?;
    let params = ControlParams {
        step_size: StepSize::PerActive(0.1),
        ..ControlParams::default()
    };
    let mut control = SarsaLambda::new(2, knowledge.len(), params)?;
    let mut env = SyncEmergencyStop::new(SyncEmergencyStopParams::seeded(1))?;
    let (mut x, mut x_next) = (Vec::new(), Vec::new());
    let mut predictions = vec![0.0; gammas.len()];
    let mut read = |horde: &Horde, out: &mut Vec<u32>| {
        for (p, id) in predictions.iter_mut().zip(&ids) {
            *p = horde.prediction(*id).unwrap_or(0.0); // the ids are this horde's
        }
        knowledge.active(&predictions, out);
    };

    for episode in 1..=60 {
        let o = env.reset();
        horde.start(&o)?;
        control.start();
        read(&horde, &mut x);
        let mut a = control.choose(&x)?;
        let mut ret = 0.0;
        loop {
            let step = env.step(a)?;
            ret += step.reward;
            horde.step(&step.observation, step.terminated)?;
            if step.terminated || step.truncated {
                control.learn(&Transition::terminal(&x, a, step.reward))?;
                break;
            }
            read(&horde, &mut x_next);
            let a_next = control.choose(&x_next)?;
            control.learn(&Transition::new(&x, a, step.reward, &x_next, a_next))?;
            std::mem::swap(&mut x, &mut x_next);
            a = a_next;
        }
        if episode % 10 == 0 {
            println!("episode {episode:>3}: return {ret:>9.0}");
        }
    }
    let stop_when_alarmed = {
        let mut x = Vec::new();
        knowledge.active(&[1.0, 2.0, 10.0], &mut x);
        control.greedy(&x)? == STOP
    };
    println!(
        "with every demon predicting an emergency, the greedy action is stop: {stop_when_alarmed}"
    );
    Ok(())
}
