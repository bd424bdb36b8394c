//! The control learners compute the updates their equations say, converge to
//! q* where theory says they must, learn the synchronous stop task, and give
//! identical weights whichever order an agent calls choose, act and learn in.

use horde::control::{
    ControlLearner, ControlParams, HardWired, Policy, QLambda, SarsaLambda, Transition,
};
use horde::env::{MOVE, STOP, SyncEmergencyStop, SyncEmergencyStopParams, SyncEnv};
use horde::features::{FeatureMap, OneHot, TileCoder, TileCoderBuilder, TileGroup};
use horde::learn::{StepSize, Trace};

const EPS: f64 = 1e-12;

#[test]
fn sarsa_lambda_update_matches_the_equations_by_hand() {
    for trace in [Trace::Accumulating, Trace::Replacing] {
        let params = ControlParams {
            trace,
            ..Default::default()
        };
        let mut l = SarsaLambda::new(2, 2, params).unwrap();
        // (s0, a1, 0, s1, a0): every value is 0, so delta = 0.
        let d = l.learn(&Transition::new(&[0], 1, 0.0, &[1], 0)).unwrap();
        assert_eq!(d, 0.0);
        // (s1, a0, 1, terminal): delta = 1; e[a0][s1] = 1, e[a1][s0] = gamma lambda = 0.81.
        let d = l.learn(&Transition::terminal(&[1], 0, 1.0)).unwrap();
        assert_eq!(d, 1.0);
        assert!((l.q(&[1], 0).unwrap() - 0.1).abs() < EPS);
        assert!((l.q(&[0], 1).unwrap() - 0.081).abs() < EPS);
        assert_eq!(l.q(&[0], 0).unwrap(), 0.0);
        assert!(
            l.trace().iter().all(|&e| e == 0.0),
            "cleared after terminal"
        );
    }
    // Accumulating and replacing differ on a revisit: two visits of (s0, a0).
    let mut acc = SarsaLambda::new(1, 1, ControlParams::default()).unwrap();
    let mut rep = SarsaLambda::new(
        1,
        1,
        ControlParams {
            trace: Trace::Replacing,
            ..Default::default()
        },
    )
    .unwrap();
    for l in [&mut acc, &mut rep] {
        l.learn(&Transition::new(&[0], 0, 0.0, &[0], 0)).unwrap();
        l.learn(&Transition::new(&[0], 0, 0.0, &[0], 0)).unwrap();
    }
    assert!((acc.trace()[0] - 1.81).abs() < EPS);
    assert_eq!(rep.trace()[0], 1.0);
}

#[test]
fn per_active_step_size_divides_alpha_by_the_active_count() {
    let params = ControlParams {
        step_size: StepSize::PerActive(0.1),
        ..Default::default()
    };
    let mut l = SarsaLambda::new(1, 4, params).unwrap();
    l.learn(&Transition::terminal(&[0, 1, 3], 0, 3.0)).unwrap();
    // alpha = 0.1 / 3, delta = 3: each active weight gains 0.1; q = 0.3.
    assert!((l.q(&[0, 1, 3], 0).unwrap() - 0.3).abs() < EPS);
    assert_eq!(l.q(&[2], 0).unwrap(), 0.0);
}

#[test]
fn q_lambda_cuts_the_trace_after_an_exploratory_action_and_sarsa_does_not() {
    let mut q = QLambda::new(2, 2, ControlParams::default()).unwrap();
    let mut s = SarsaLambda::new(2, 2, ControlParams::default()).unwrap();
    // In s1, action 0 is greedy (value 1); action 1 (value 0) is exploratory.
    q.weights_mut()[1] = 1.0; // w[a0][s1]
    s.weights_mut()[1] = 1.0;

    // (s0, a1, 0, s1, a1): Q(lambda) bootstraps on the max, SARSA on a1.
    let dq = q.learn(&Transition::new(&[0], 1, 0.0, &[1], 1)).unwrap();
    let ds = s.learn(&Transition::new(&[0], 1, 0.0, &[1], 1)).unwrap();
    assert!((dq - 0.9).abs() < EPS);
    assert_eq!(ds, 0.0);
    assert!(q.trace().iter().all(|&e| e == 0.0), "cut after exploring");
    assert_eq!(s.trace()[2], 1.0, "e[a1][s0] survives in SARSA");

    // (s1, a1, 1, terminal): delta = 1 for both.
    q.learn(&Transition::terminal(&[1], 1, 1.0)).unwrap();
    s.learn(&Transition::terminal(&[1], 1, 1.0)).unwrap();
    // Q(lambda): w[a1][s0] has only the first update, 0.1 * 0.9.
    assert!((q.q(&[0], 1).unwrap() - 0.09).abs() < EPS);
    // SARSA: w[a1][s0] gets the second through its trace, 0.1 * 1 * 0.81.
    assert!((s.q(&[0], 1).unwrap() - 0.081).abs() < EPS);
    assert!((q.q(&[1], 1).unwrap() - 0.1).abs() < EPS);

    // A tie for the max counts as greedy: the trace survives.
    let mut t = QLambda::new(2, 2, ControlParams::default()).unwrap();
    t.learn(&Transition::new(&[0], 0, 0.0, &[1], 1)).unwrap();
    assert_eq!(t.trace()[0], 1.0);
}

/// A tiny deterministic MDP: states 0, 1, 2 and a terminal; action 0 "left",
/// action 1 "right". Returns (next state or None for terminal, reward).
fn tiny_mdp(s: usize, a: usize) -> (Option<usize>, f64) {
    match (s, a) {
        (0, 0) => (Some(0), -1.0),
        (0, _) => (Some(1), 0.0),
        (1, 0) => (Some(0), 0.0),
        (1, _) => (Some(2), -2.0),
        (2, 0) => (Some(1), 0.0),
        (_, _) => (None, 10.0),
    }
}

#[test]
fn sarsa0_converges_to_q_star_on_a_tiny_deterministic_mdp() {
    let gamma = 0.9;
    // q* by value iteration.
    let mut q_star = [[0.0f64; 2]; 3];
    for _ in 0..2000 {
        let mut next = q_star;
        for (s, row) in next.iter_mut().enumerate() {
            for (a, q) in row.iter_mut().enumerate() {
                let (s2, r) = tiny_mdp(s, a);
                *q = r + s2.map_or(0.0, |s2| gamma * q_star[s2][0].max(q_star[s2][1]));
            }
        }
        q_star = next;
    }
    assert!((q_star[2][1] - 10.0).abs() < 1e-9 && (q_star[0][1] - 6.3).abs() < 1e-9);

    // SARSA(0), greedy, tabular, with exploring starts: every episode begins
    // in a given (state, action), cycling through all six, then follows the
    // greedy policy (at most 50 steps).
    let params = ControlParams {
        lambda: 0.0,
        ..Default::default()
    };
    let mut l = SarsaLambda::new(2, 3, params).unwrap();
    for episode in 0..3000 {
        l.start();
        let (mut s, mut a) = (episode % 3, (episode / 3) % 2);
        for _ in 0..50 {
            let (s2, r) = tiny_mdp(s, a);
            let x = [s as u32];
            match s2 {
                None => {
                    l.learn(&Transition::terminal(&x, a, r)).unwrap();
                    break;
                }
                Some(s2) => {
                    let x2 = [s2 as u32];
                    let a2 = l.choose(&x2).unwrap();
                    l.learn(&Transition::new(&x, a, r, &x2, a2)).unwrap();
                    (s, a) = (s2, a2);
                }
            }
        }
    }
    for (s, row) in q_star.iter().enumerate() {
        for (a, &q) in row.iter().enumerate() {
            let got = l.q(&[s as u32], a).unwrap();
            assert!((got - q).abs() < 1e-6, "q({s}, {a}) = {got}, q* = {q}");
        }
    }
}

/// Runs `episodes` episodes of the synchronous stop task in the standard order
/// (observe, choose, learn, act) or the reactive order (observe, choose, act,
/// learn); returns every action taken and every episode's return.
fn run_sync_stop(
    learner: &mut dyn ControlLearner,
    features: &dyn FeatureMap,
    seed: u64,
    episodes: usize,
    reactive: bool,
) -> (Vec<usize>, Vec<f64>) {
    let mut env = SyncEmergencyStop::new(SyncEmergencyStopParams::seeded(seed)).unwrap();
    let (mut x, mut x2) = (Vec::new(), Vec::new());
    let mut actions = Vec::new();
    let mut returns = Vec::new();
    for _ in 0..episodes {
        learner.start();
        features.active(&env.reset(), &mut x);
        let mut a = learner.choose(&x).unwrap();
        let mut step = env.step(a).unwrap();
        actions.push(a);
        let mut ret = step.reward;
        loop {
            features.active(&step.observation, &mut x2);
            if step.terminated {
                learner
                    .learn(&Transition::terminal(&x, a, step.reward))
                    .unwrap();
                break;
            }
            let a2 = learner.choose(&x2).unwrap();
            let t = Transition::new(&x, a, step.reward, &x2, a2);
            let next = if reactive {
                let next = env.step(a2).unwrap();
                learner.learn(&t).unwrap();
                next
            } else {
                learner.learn(&t).unwrap();
                env.step(a2).unwrap()
            };
            actions.push(a2);
            ret += next.reward;
            (step, a) = (next, a2);
            std::mem::swap(&mut x, &mut x2);
        }
        returns.push(ret);
    }
    (actions, returns)
}

/// The paper's tabular state: the one-hot emergency flag.
fn flag() -> OneHot {
    OneHot {
        sensor: 0,
        states: 2,
        sensors: 5,
    }
}

/// Tiles over (flag, angle) jointly: 8 tilings of 2 x 6 tiles.
fn tiles() -> TileCoder {
    TileCoderBuilder::new(5, 8)
        .group(TileGroup::joint(&[(0, 0.0, 2.0, 2), (1, -1.2, 1.2, 6)]))
        .build()
        .unwrap()
}

#[test]
fn tabular_sarsa_lambda_learns_to_move_in_normal_and_stop_in_emergency() {
    for trace in [Trace::Accumulating, Trace::Replacing] {
        for seed in 0..5 {
            let params = ControlParams {
                trace,
                seed,
                ..Default::default()
            };
            let mut l = SarsaLambda::new(2, 2, params).unwrap();
            let (_, returns) = run_sync_stop(&mut l, &flag(), seed, 50, false);
            assert_eq!(l.greedy(&[0]).unwrap(), MOVE, "Normal: move");
            assert_eq!(l.greedy(&[1]).unwrap(), STOP, "Emergency: stop");
            // The optimal return is 0: never a stop in Normal, no step in Emergency.
            assert!(
                returns[40..].iter().all(|&r| r == 0.0),
                "{:?}",
                &returns[40..]
            );
        }
    }
}

#[test]
fn linear_sarsa_lambda_over_tiles_learns_the_stop_task() {
    let coder = tiles();
    for seed in 0..5 {
        let params = ControlParams {
            step_size: StepSize::PerActive(0.1),
            seed,
            ..Default::default()
        };
        let mut l = SarsaLambda::new(2, coder.len(), params).unwrap();
        let (_, returns) = run_sync_stop(&mut l, &coder, seed, 300, false);
        assert!(
            returns[290..].iter().all(|&r| r == 0.0),
            "{:?}",
            &returns[290..]
        );
        // Greedy along the range: move in Normal, stop in Emergency.
        let mut x = Vec::new();
        for angle in [-1.2, -0.8, -0.4, -0.1, 0.0] {
            coder.active(&[0.0, angle, 4.0, 0.0, 35.0], &mut x);
            assert_eq!(l.greedy(&x).unwrap(), MOVE, "Normal at {angle}");
        }
        for angle in [-0.8, -0.4, 0.0] {
            coder.active(&[1.0, angle, 4.0, 0.0, 35.0], &mut x);
            assert_eq!(l.greedy(&x).unwrap(), STOP, "Emergency at {angle}");
        }
    }
}

#[test]
fn q_lambda_learns_the_stop_task_while_exploring() {
    for seed in 0..5 {
        let params = ControlParams {
            policy: Policy::EpsilonGreedy(0.1),
            seed,
            ..Default::default()
        };
        let mut l = QLambda::new(2, 2, params).unwrap();
        run_sync_stop(&mut l, &flag(), seed, 500, false);
        assert_eq!(l.greedy(&[0]).unwrap(), MOVE, "seed {seed}: Normal: move");
        assert_eq!(
            l.greedy(&[1]).unwrap(),
            STOP,
            "seed {seed}: Emergency: stop"
        );
        // q*: stop in Emergency 0, move there one step's microseconds worse.
        assert_eq!(l.q(&[1], STOP).unwrap(), 0.0);
        assert!(l.q(&[1], MOVE).unwrap() < -5_000.0);
        let (n_move, n_stop) = (l.q(&[0], MOVE).unwrap(), l.q(&[0], STOP).unwrap());
        assert!(n_move > n_stop, "seed {seed}: q(N) = ({n_move}, {n_stop})");
    }
}

/// Makes a learner over `n` features.
type MakeLearner = fn(ControlParams, usize) -> Box<dyn ControlLearner>;

#[test]
fn standard_and_reactive_orders_choose_the_same_actions_and_end_with_identical_weights() {
    let coder = tiles();
    for seed in 0..3 {
        let params = ControlParams {
            policy: Policy::EpsilonGreedy(0.1),
            step_size: StepSize::PerActive(0.1),
            seed,
            ..Default::default()
        };
        let learners: [(&str, MakeLearner); 2] = [
            ("sarsa", |p, n| Box::new(SarsaLambda::new(2, n, p).unwrap())),
            ("q", |p, n| Box::new(QLambda::new(2, n, p).unwrap())),
        ];
        for (name, make) in learners {
            let mut standard = make(params, coder.len());
            let mut reactive = make(params, coder.len());
            let a = run_sync_stop(standard.as_mut(), &coder, seed, 100, false);
            let b = run_sync_stop(reactive.as_mut(), &coder, seed, 100, true);
            assert_eq!(a.0, b.0, "{name}: same actions");
            let bits = |w: &[f64]| w.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(standard.weights()), bits(reactive.weights()), "{name}");
            assert!(standard.weights().iter().any(|&w| w != 0.0));
        }
    }
}

#[test]
fn epsilon_greedy_explores_at_its_rate_and_is_reproducible_by_seed() {
    let params = ControlParams::default().with_policy(Policy::EpsilonGreedy(0.2));
    let mut l = SarsaLambda::new(4, 1, params).unwrap();
    l.weights_mut()[2] = 1.0; // action 2 greedy
    let picks: Vec<usize> = (0..20_000).map(|_| l.choose(&[0]).unwrap()).collect();
    let greedy = picks.iter().filter(|&&a| a == 2).count() as f64 / 20_000.0;
    // 1 - 0.2 + 0.2 / 4 = 0.85 (standard error 0.0025).
    assert!((greedy - 0.85).abs() < 0.015, "greedy share {greedy}");
    let mut again = SarsaLambda::new(4, 1, params).unwrap();
    again.weights_mut()[2] = 1.0;
    let repeat: Vec<usize> = (0..20_000).map(|_| again.choose(&[0]).unwrap()).collect();
    assert_eq!(picks, repeat);
    // Ties go to the lowest index.
    let g = SarsaLambda::new(3, 1, ControlParams::default()).unwrap();
    assert_eq!(g.greedy(&[0]).unwrap(), 0);
}

#[test]
fn hardwired_stops_on_the_emergency_feature_only() {
    let mut h = HardWired::new(
        2,
        2,
        horde::env::EMERGENCY,
        horde::env::STOP,
        horde::env::MOVE,
    )
    .unwrap();
    assert_eq!(h.choose(&[0]).unwrap(), MOVE);
    assert_eq!(h.choose(&[1]).unwrap(), STOP);
    assert!(h.choose(&[2]).is_err());
    assert_eq!(
        h.learn(&Transition::terminal(&[1], STOP, -5.0)).unwrap(),
        0.0
    );
    assert!(h.weights().is_empty());
    assert!(HardWired::new(2, 2, 5, STOP, MOVE).is_err());
}

#[test]
fn invalid_inputs_are_refused() {
    assert!(SarsaLambda::new(0, 2, ControlParams::default()).is_err());
    assert!(QLambda::new(2, 0, ControlParams::default()).is_err());
    let bad = [
        ControlParams {
            gamma: 1.5,
            ..Default::default()
        },
        ControlParams {
            lambda: -0.1,
            ..Default::default()
        },
        ControlParams {
            step_size: StepSize::Fixed(0.0),
            ..Default::default()
        },
        ControlParams::default().with_policy(Policy::EpsilonGreedy(1.2)),
    ];
    for p in bad {
        assert!(SarsaLambda::new(2, 2, p).is_err(), "{p:?}");
    }
    let mut l = SarsaLambda::new(2, 2, ControlParams::default()).unwrap();
    assert!(l.choose(&[2]).is_err(), "feature out of range");
    assert!(l.learn(&Transition::new(&[0], 2, 0.0, &[1], 0)).is_err());
    assert!(l.learn(&Transition::new(&[0], 0, 0.0, &[1], 3)).is_err());
    assert!(l.learn(&Transition::terminal(&[0], 0, f64::NAN)).is_err());
    assert!(
        l.weights().iter().all(|&w| w == 0.0),
        "nothing learned from refused input"
    );
}

#[test]
fn control_params_serialise_with_the_papers_defaults() {
    let p = ControlParams::default();
    assert_eq!(
        (p.gamma, p.lambda, p.step_size),
        (0.9, 0.9, StepSize::Fixed(0.1))
    );
    assert_eq!(p.policy, Policy::Greedy);
    let json = serde_json::to_string(&p).unwrap();
    let back: ControlParams = serde_json::from_str(&json).unwrap();
    assert_eq!(back, p);
    let partial: ControlParams =
        serde_json::from_str(r#"{"policy": {"epsilon_greedy": 0.05}}"#).unwrap();
    assert_eq!(partial.policy, Policy::EpsilonGreedy(0.05));
    assert_eq!(partial.gamma, 0.9);
}
