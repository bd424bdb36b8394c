//! Criterion benchmark of one reactive choose-and-act cycle on the
//! emergency-stop task: observe, code the control features, choose with
//! SARSA(lambda), send the action. In the reactive schedule this is all that
//! stands between an observation and its action; the horde learns afterwards.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use horde::clock::Clock;
use horde::control::{ControlLearner, ControlParams, SarsaLambda};
use horde::env::{ARM_SENSORS, AsyncEnv, EmergencyStop, EmergencyStopParams, Observation};
use horde::features::{FeatureMap, OneHot};

fn reactive_cycle(c: &mut Criterion) {
    let mut env = EmergencyStop::new(EmergencyStopParams::default(), Clock::new()).unwrap();
    env.reset().unwrap();
    let mut controller = SarsaLambda::new(2, 2, ControlParams::default()).unwrap();
    let features = OneHot {
        sensor: 0,
        states: 2,
        sensors: ARM_SENSORS.len(),
    };
    let mut obs = Observation::default();
    let mut x = Vec::with_capacity(features.max_active());
    c.bench_function("reactive_choose_and_act_emergency_stop", |b| {
        b.iter(|| {
            env.observe_into(&mut obs).unwrap();
            if obs.done() {
                env.reset().unwrap();
                env.observe_into(&mut obs).unwrap();
            }
            features.active(&obs.sensors, &mut x);
            let a = controller.choose(&x).unwrap();
            black_box(env.act(a).unwrap())
        })
    });
}

criterion_group!(benches, reactive_cycle);
criterion_main!(benches);
