"""Reactive SARSA in Python on the wall-clock emergency stop, a horde as its learning step's load.

The paper's Experiment 1, written in Python: a joint sweeps its range on the
wall clock, an emergency begins at a random instant, and the agent must stop
the joint; every microsecond between the first observation of the emergency
and the stop's arrival costs -1. The controller is the paper's tabular
SARSA(lambda) over the emergency flag (gamma 0.9, lambda 0.9, alpha 0.1,
greedy, ties to stop). The learning step's load is a real horde: the arm
preset's predictions about the joint, scaled to ``--demons`` demons, stepped
on one thread.

Schedules (``--schedules``, reactive by default):

- ``reactive``: observe, choose, act, learn: the action leaves before the
  learning step, so a stop waits for at most the rest of one step;
- ``standard``: observe, choose, learn, act: every action waits for a step;
- ``concurrent``: an acting loop every millisecond (observe, choose, act,
  the SARSA update) while a second Python thread steps the horde on the
  latest observation; the step releases the GIL, so acting never waits.

Reports, per schedule, what ``horde stop`` reports: the median learning step,
the reaction time (onset to the stop's arrival: median and 90th percentile),
split at the first observation of the emergency, the summed reward of the
last 10 episodes (mean over trials), and the failed stops.

    python examples/reactive_stop.py --demons 100000 --episodes 20
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from typing import Any

import gymnasium as gym

import horde
import horde.gym
from horde.gym import EmergencyStopEnv

#: Seconds an episode may run before the run is abandoned (the task ends by itself well before).
EPISODE_LIMIT = 30.0


class TabularSarsa:
    """SARSA(lambda) with accumulating traces over a few discrete states; greedy, ties to action 0."""

    def __init__(self, states: int = 2, actions: int = 2, gamma: float = 0.9,
                 lambda_: float = 0.9, alpha: float = 0.1) -> None:
        self.q = [[0.0] * actions for _ in range(states)]
        self.e = [[0.0] * actions for _ in range(states)]
        self.gamma, self.lambda_, self.alpha = gamma, lambda_, alpha

    def start(self) -> None:
        """Begins an episode: clears the trace."""
        for row in self.e:
            row[:] = [0.0] * len(row)

    def choose(self, state: int) -> int:
        """The greedy action, the lowest on ties (stopping is action 0: the safe default)."""
        values = self.q[state]
        return values.index(max(values))

    def learn(self, state: int, action: int, reward: float,
              next_state: int | None = None, next_action: int = 0) -> None:
        """One transition; `next_state` None when it ended the episode."""
        target = reward
        if next_state is not None:
            target += self.gamma * self.q[next_state][next_action]
        delta = target - self.q[state][action]
        decay = self.gamma * self.lambda_
        for row in self.e:
            for a in range(len(row)):
                row[a] *= decay
        self.e[state][action] += 1.0
        for q_row, e_row in zip(self.q, self.e):
            for a, trace in enumerate(e_row):
                q_row[a] += self.alpha * delta * trace
        if next_state is None:
            self.start()


def flag(observation: Any) -> int:
    """The controller's state: the emergency flag (sensor 0)."""
    return int(observation[0])


def sequential_episode(env: EmergencyStopEnv, sarsa: TabularSarsa, load: horde.Horde,
                       reactive: bool) -> tuple[dict[str, Any], list[float]]:
    """One episode in the reactive or the standard order; returns its log and learning steps (s)."""
    obs, _ = env.reset()
    sarsa.start()
    state = flag(obs)
    action = sarsa.choose(state)
    env.act(action)
    load.start(obs)
    steps: list[float] = []
    began = time.perf_counter()
    while True:
        obs, reward, terminated, truncated, _ = env.observe()
        if terminated or truncated:
            sarsa.learn(state, action, reward)
            load.step(obs, terminated)
            return env.episode_log(), steps
        if time.perf_counter() - began > EPISODE_LIMIT:
            raise RuntimeError("the episode ran past its time limit")
        next_state = flag(obs)
        next_action = sarsa.choose(next_state)
        if reactive:
            env.act(next_action)
        learning = time.perf_counter()
        sarsa.learn(state, action, reward, next_state, next_action)
        load.step(obs)
        steps.append(time.perf_counter() - learning)
        if not reactive:
            env.act(next_action)
        state, action = next_state, next_action


class LatestObservation:
    """What the acting loop hands the learning thread: only the newest
    observation is kept, so a slow step skips the ones it could not learn."""

    def __init__(self) -> None:
        self._ready = threading.Condition()
        self._item: tuple[Any, bool] | None = None
        self.skipped = 0

    def put(self, observation: Any, terminal: bool) -> None:
        with self._ready:
            self.skipped += self._item is not None
            self._item = (observation, terminal)
            self._ready.notify()

    def take(self) -> tuple[Any, bool]:
        with self._ready:
            while self._item is None:
                self._ready.wait()
            item, self._item = self._item, None
            return item


def concurrent_episode(env: EmergencyStopEnv, sarsa: TabularSarsa, load: horde.Horde,
                       period: float = 1e-3) -> tuple[dict[str, Any], list[float]]:
    """One episode with acting every `period` seconds and the horde on its own thread."""
    mailbox = LatestObservation()
    steps: list[float] = []

    def learning_thread() -> None:
        load.start(mailbox.take()[0])
        while True:
            obs, terminal = mailbox.take()
            learning = time.perf_counter()
            load.step(obs, terminal)
            steps.append(time.perf_counter() - learning)
            if terminal:
                return

    learner = threading.Thread(target=learning_thread)
    learner.start()
    obs, _ = env.reset()
    sarsa.start()
    state = flag(obs)
    action = sarsa.choose(state)
    env.act(action)
    mailbox.put(obs, False)
    began = next_cycle = time.perf_counter()
    try:
        while True:
            next_cycle += period
            time.sleep(max(0.0, next_cycle - time.perf_counter()))
            obs, reward, terminated, truncated, _ = env.observe()
            if terminated or truncated:
                sarsa.learn(state, action, reward)
                mailbox.put(obs, True)
                break
            if time.perf_counter() - began > EPISODE_LIMIT:
                raise RuntimeError("the episode ran past its time limit")
            next_state = flag(obs)
            next_action = sarsa.choose(next_state)
            env.act(next_action)
            sarsa.learn(state, action, reward, next_state, next_action)
            mailbox.put(obs, False)
            state, action = next_state, next_action
    except BaseException:
        mailbox.put(obs, True)  # ends the learning thread
        learner.join()
        raise
    learner.join()
    return env.episode_log(), steps


def quantile(values: list[float], q: float) -> float:
    """The q-quantile by nearest rank (NaN for none), as `horde stop` computes it."""
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round((len(ordered) - 1) * q))]


def run(schedule: str, load: horde.Horde, trials: int, episodes: int, seed: int) -> dict[str, Any]:
    """Trials of episodes of one schedule, each trial with a fresh controller; returns the summary."""
    logs: list[dict[str, Any]] = []
    steps: list[float] = []
    last10: list[float] = []
    for trial in range(trials):
        env = gym.make("horde/EmergencyStop-v0").unwrapped
        assert isinstance(env, EmergencyStopEnv)
        env.reset(seed=seed * 1000 + trial)
        sarsa = TabularSarsa()
        trial_logs = []
        for _ in range(episodes):
            if schedule == "concurrent":
                log, learning = concurrent_episode(env, sarsa, load)
            else:
                log, learning = sequential_episode(env, sarsa, load, reactive=schedule == "reactive")
            trial_logs.append(log)
            steps.extend(learning)
        logs.extend(trial_logs)
        last10.append(sum(log["reward"] for log in trial_logs[-10:]))
    reacted = [log for log in logs if log["reaction_us"] is not None]
    return {
        "schedule": schedule,
        "demons": len(load),
        "episodes": len(logs),
        "learning_step_us_median": quantile(steps, 0.5) * 1e6,
        "reaction_us_median": quantile([log["reaction_us"] for log in reacted], 0.5),
        "reaction_us_p90": quantile([log["reaction_us"] for log in reacted], 0.9),
        "onset_to_observe_us_median": quantile(
            [log["onset_to_observation_us"] for log in reacted if log["onset_to_observation_us"] is not None], 0.5),
        "observe_to_act_us_median": quantile(
            [log["observation_to_action_us"] for log in reacted if log["observation_to_action_us"] is not None], 0.5),
        "failed_stops": sum(log["failed_stop"] for log in logs),
        "last10_reward_mean": sum(last10) / len(last10),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demons", type=int, default=100_000, help="demons in the load (default 100000)")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per trial (default 20)")
    parser.add_argument("--trials", type=int, default=1, help="trials per schedule, each a fresh controller (default 1)")
    parser.add_argument("--schedules", nargs="+", default=["reactive"],
                        choices=["reactive", "standard", "concurrent"], help="loop orders to run (default reactive)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the tasks (default 1)")
    parser.add_argument("--json", action="store_true", help="print one JSON line per schedule")
    args = parser.parse_args()
    if args.demons < 1 or args.episodes < 1 or args.trials < 1:
        parser.error("--demons, --episodes and --trials must be at least 1")

    load = horde.Horde.from_toml(horde.ARM_PRESET, demons=args.demons, threads=1, name="arm")
    summaries = [run(s, load, args.trials, args.episodes, args.seed) for s in args.schedules]
    if args.json:
        for summary in summaries:
            print(json.dumps(summary))
        return
    print(f"emergency stop on the wall clock, {len(load)} demons ({load.features} features), "
          f"{args.trials} trial(s) of {args.episodes} episodes")
    print(f"{'schedule':<11} {'learning step':>13} {'reaction median':>15} {'p90':>10} "
          f"{'onset to observation':>20} {'observation to action':>21} {'last10 reward':>13} {'failed stops':>12}")

    def ms(us: float) -> str:
        return f"{us / 1e3:.3f} ms"

    for s in summaries:
        print(f"{s['schedule']:<11} {ms(s['learning_step_us_median']):>13} {ms(s['reaction_us_median']):>15} "
              f"{ms(s['reaction_us_p90']):>10} {ms(s['onset_to_observe_us_median']):>20} "
              f"{ms(s['observe_to_act_us_median']):>21} {s['last10_reward_mean']:>13.0f} {s['failed_stops']:>12}")


if __name__ == "__main__":
    main()
