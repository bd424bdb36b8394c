//! Agent checkpoints: the control learner (weights, trace, random generator)
//! and the horde are saved together, and a resumed agent continues exactly as
//! an uninterrupted one; a checkpoint of another agent is refused.

use horde::agent::{Agent, AgentParams};
use horde::control::{ControlLearner, ControlParams, Policy, QLambda, SarsaLambda};
use horde::env::{ARM_SENSORS, SyncEmergencyStop, SyncEmergencyStopParams};
use horde::experiment::{arm_preset, build_load};
use horde::features::OneHot;
use horde::schedule::Schedule;

const DEMONS: usize = 300;

fn dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("horde-agent-ckpt-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Epsilon-greedy control from `seed`: what it does depends on its generator.
fn params(seed: u64) -> ControlParams {
    ControlParams {
        policy: Policy::EpsilonGreedy(0.2),
        seed,
        ..ControlParams::default()
    }
}

fn agent(controller: Box<dyn ControlLearner>, demons: usize) -> Agent {
    let flag = OneHot {
        sensor: 0,
        states: 2,
        sensors: ARM_SENSORS.len(),
    };
    let params = AgentParams {
        schedule: Schedule::Reactive,
        ..AgentParams::default()
    };
    Agent::new(
        controller,
        Box::new(flag),
        build_load(&arm_preset(), demons, 1).unwrap(),
        params,
    )
    .unwrap()
}

fn sarsa(seed: u64) -> Agent {
    agent(
        Box::new(SarsaLambda::new(2, 2, params(seed)).unwrap()),
        DEMONS,
    )
}

fn q_lambda(seed: u64) -> Agent {
    agent(Box::new(QLambda::new(2, 2, params(seed)).unwrap()), DEMONS)
}

/// The controller's and the horde's weights, as bits.
fn weights(a: &Agent) -> (Vec<u64>, Vec<u64>) {
    let c = a
        .controller()
        .weights()
        .iter()
        .map(|w| w.to_bits())
        .collect();
    let h = (0..a.horde().len())
        .flat_map(|i| a.horde().weights(a.horde().id(i).unwrap()).unwrap())
        .map(f64::to_bits)
        .collect();
    (c, h)
}

fn episodes(a: &mut Agent, env: &mut SyncEmergencyStop, n: usize) -> Vec<Vec<usize>> {
    (0..n)
        .map(|_| a.run_sync_episode(env).unwrap().actions)
        .collect()
}

#[test]
fn an_agent_resumed_from_a_checkpoint_takes_the_same_actions_and_ends_with_identical_weights() {
    for (name, make) in [("sarsa", sarsa as fn(u64) -> Agent), ("q", q_lambda)] {
        let path = dir(name).join("agent.ckpt");
        let mut straight = make(7);
        let mut env = SyncEmergencyStop::new(SyncEmergencyStopParams::seeded(3)).unwrap();
        episodes(&mut straight, &mut env, 15);
        straight.save_checkpoint(&path).unwrap();
        let saved_at = straight.horde().steps();
        // The environment is not the agent's: the resumed agent gets a copy of it.
        let mut env_copy = env.clone();
        let mut other_env = env.clone();
        let after = episodes(&mut straight, &mut env, 15);
        let end = weights(&straight);
        assert!(
            after.iter().map(Vec::len).sum::<usize>() > 100,
            "{name}: the episodes had substance"
        );

        // Another seed: the generator's state must come from the checkpoint.
        let mut resumed = make(99);
        resumed.load_checkpoint(&path).unwrap();
        assert_eq!(resumed.horde().steps(), saved_at);
        assert_eq!(
            episodes(&mut resumed, &mut env_copy, 15),
            after,
            "{name}: the same actions"
        );
        assert!(weights(&resumed) == end, "{name}: bit-identical weights");

        // The check can fail: an agent that did not load acts otherwise.
        let mut fresh = make(99);
        assert_ne!(episodes(&mut fresh, &mut other_env, 15), after, "{name}");
    }
}

#[test]
fn a_checkpoint_of_another_agent_is_refused_and_leaves_the_agent_untouched() {
    let d = dir("refused");
    let path = d.join("sarsa.ckpt");
    let mut source = sarsa(1);
    let mut env = SyncEmergencyStop::new(SyncEmergencyStopParams::seeded(4)).unwrap();
    episodes(&mut source, &mut env, 5);
    source.save_checkpoint(&path).unwrap();

    let check = |target: &mut Agent, path: &std::path::Path, needle: &str| {
        let before = weights(target);
        let rng = target.controller().save_state().unwrap();
        let steps = target.horde().steps();
        let e = target.load_checkpoint(path).unwrap_err().to_string();
        assert!(
            e.contains(&path.display().to_string()) && e.contains(needle),
            "'{needle}' not in: {e}"
        );
        assert!(weights(target) == before, "{e}: the weights changed");
        assert_eq!(
            target.controller().save_state().unwrap(),
            rng,
            "{e}: the learner changed"
        );
        assert_eq!(target.horde().steps(), steps);
    };
    // Another algorithm.
    let mut q = q_lambda(1);
    episodes(&mut q, &mut env, 2);
    check(&mut q, &path, "SARSA(lambda) learner");
    // Other parameters.
    let mut slow = agent(
        Box::new(
            SarsaLambda::new(
                2,
                2,
                ControlParams {
                    gamma: 0.5,
                    ..params(1)
                },
            )
            .unwrap(),
        ),
        DEMONS,
    );
    check(&mut slow, &path, "other parameters");
    // Another horde: refused before the controller is touched.
    let mut bigger = agent(
        Box::new(SarsaLambda::new(2, 2, params(1)).unwrap()),
        2 * DEMONS,
    );
    episodes(&mut bigger, &mut env, 2);
    check(&mut bigger, &path, "another horde");
    // A horde's checkpoint is not an agent's, and the other way round.
    let horde_only = d.join("horde.ckpt");
    source.horde().save_checkpoint(&horde_only).unwrap();
    let mut other = sarsa(1);
    check(&mut other, &horde_only, "holds a horde, not an agent");
    let mut h = build_load(&arm_preset(), DEMONS, 1).unwrap();
    let e = h.load_checkpoint(&path).unwrap_err().to_string();
    assert!(e.contains("holds an agent"), "{e}");
}
