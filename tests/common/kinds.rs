//! A horde holding every kind of demon, for the checkpoint tests.

use horde::checkpoint;
use horde::features::{TileCoder, TileCoderBuilder, TileGroup};
use horde::horde::{ControlSpec, Demon, Experience, PlainDemon, RupeeParams, SensorPolicy};
use horde::learn::{Answer, Learner, StepSize, Trace};
use horde::question::Target;
use horde::question::{ActionTaken, Cumulant, Question, StateValue, TargetPolicy};
use horde::{DemonSpec, Horde};

use super::Lcg;

/// A user-written demon with state of its own: a moving average and a step count.
pub struct Average {
    pub name: String,
    pub value: f64,
    pub seen: u64,
}

impl Demon for Average {
    fn name(&self) -> &str {
        &self.name
    }
    fn start(&mut self, _x: &[u32], observation: &[f64]) {
        self.value = observation[0];
    }
    fn update(&mut self, t: &Experience<'_>) {
        self.seen += 1;
        self.value += 0.05 * (t.observation[0] - self.value);
    }
    fn prediction(&self) -> f64 {
        self.value + self.seen as f64 * 1e-6
    }
    fn save_state(&self) -> Option<Vec<u8>> {
        checkpoint::to_bytes(&(self.value, self.seen)).ok()
    }
    fn load_state(&mut self, state: &[u8]) -> horde::Result<()> {
        (self.value, self.seen) = checkpoint::from_bytes(state)?;
        Ok(())
    }
}

/// The same demon without save and load: the trait's defaults.
pub struct Forgetful(pub Average);

impl Demon for Forgetful {
    fn name(&self) -> &str {
        self.0.name()
    }
    fn start(&mut self, x: &[u32], observation: &[f64]) {
        self.0.start(x, observation)
    }
    fn update(&mut self, t: &Experience<'_>) {
        self.0.update(t)
    }
    fn prediction(&self) -> f64 {
        self.0.prediction()
    }
}

pub fn coder() -> TileCoder {
    TileCoderBuilder::new(3, 4)
        .group(TileGroup::single(0, 0.0, 1.0, 6))
        .group(TileGroup::joint(&[(1, 0.0, 1.0, 4), (2, 0.0, 1.0, 4)]))
        .bias(true)
        .build()
        .unwrap()
}

/// Every built-in kind (TD with both traces, true online, off-policy TD,
/// GTD, a greedy-GQ control demon and a GTD demon about its greedy policy,
/// Autostep, a plain reference demon), a user-written demon and a RUPEE
/// monitor. `user` is the user-written demon.
pub fn every_kind(user: Box<dyn Demon>) -> Horde {
    every_kind_with(user, SensorPolicy::Reject)
}

/// [`every_kind`] with the given sensor policy.
pub fn every_kind_with(user: Box<dyn Demon>, policy: SensorPolicy) -> Horde {
    let features = coder();
    let (n, m) = (
        horde::features::FeatureMap::len(&features),
        horde::features::FeatureMap::max_active(&features),
    );
    let mut b = Horde::builder(features).threads(1).sensor_policy(policy);
    let a = StepSize::PerActive(0.1);
    let q = |c: usize, g: f64| Question::new(Cumulant::Sensor(c), g);
    let td = b
        .add(DemonSpec::new("td", q(0, 0.9), Answer::td(0.8, a)))
        .unwrap();
    b.add(DemonSpec::new(
        "replacing",
        q(1, 0.8),
        Answer::td(0.7, a).with_learner(Learner::Td(Trace::Replacing)),
    ))
    .unwrap();
    b.add(DemonSpec::new(
        "true online",
        q(2, 0.7),
        Answer::td(0.9, a).with_learner(Learner::TrueOnline),
    ))
    .unwrap();
    b.add(DemonSpec::new(
        "off-policy td",
        q(0, 0.5).with_policy(TargetPolicy::Fixed(1)),
        Answer::td(0.5, a),
    ))
    .unwrap();
    b.add(DemonSpec::new(
        "gtd",
        q(1, 0.9).with_policy(TargetPolicy::Fixed(0)),
        Answer::gtd(0.6, a, StepSize::PerActive(0.01)),
    ))
    .unwrap();
    let control = b
        .add_control(ControlSpec {
            name: "control".into(),
            cumulant: Cumulant::Sensor(2),
            continuation: StateValue::Constant(0.9),
            lambda: StateValue::Constant(0.5),
            target: Target::Greedy,
            alpha: a,
            beta: StepSize::PerActive(0.01),
            actions: 2,
        })
        .unwrap();
    b.add(DemonSpec::new(
        "under the greedy policy",
        Question::new(Cumulant::Constant(1.0), 0.8).with_policy(TargetPolicy::Control {
            demon: control.index(),
            target: Target::Greedy,
        }),
        Answer::gtd(0.3, a, StepSize::PerActive(0.01)),
    ))
    .unwrap();
    b.add(DemonSpec::new(
        "autostep",
        q(0, 0.8),
        Answer::td(0.9, a).with_learner(Learner::Autostep),
    ))
    .unwrap();
    b.add_custom(Box::new(
        PlainDemon::with_active(
            DemonSpec::new(
                "plain gtd",
                q(2, 0.6).with_policy(TargetPolicy::Fixed(1)),
                Answer::gtd(0.4, a, StepSize::PerActive(0.02)),
            ),
            n,
            m,
        )
        .unwrap(),
    ));
    b.add_custom(user);
    b.monitor_rupee(td, RupeeParams::default()).build().unwrap()
}

/// A seeded stream of observations, actions and episode ends.
pub fn stream(seed: u64, steps: usize) -> Vec<(Vec<f64>, ActionTaken, bool)> {
    let mut rng = Lcg(seed);
    (0..steps)
        .map(|t| {
            let o = vec![rng.next(), rng.next(), rng.next()];
            let taken = ActionTaken {
                action: rng.below(2),
                probability: 0.5,
            };
            (o, taken, t % 97 == 96)
        })
        .collect()
}

pub fn average(name: &str) -> Box<dyn Demon> {
    Box::new(Average {
        name: name.into(),
        value: 0.0,
        seen: 0,
    })
}

/// Every prediction and action value, and the batched weights, as bits.
pub fn bits(h: &Horde) -> Vec<u64> {
    let mut v: Vec<u64> = h.predictions().iter().map(|p| p.to_bits()).collect();
    for i in 0..h.len() {
        if let Some(w) = h.weights(h.id(i).unwrap()) {
            v.extend(w.iter().map(|w| w.to_bits()));
        }
        if let Some(q) = h.action_values(h.id(i).unwrap()) {
            v.extend(q.iter().map(|q| q.to_bits()));
        }
    }
    v.extend(h.rupee(h.id(0).unwrap()).map(f64::to_bits));
    v
}
