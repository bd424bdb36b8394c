"""The paper's tasks as Gymnasium environments."""

from __future__ import annotations

import time
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import horde.gym

IDS = [
    "horde/SyncEmergencyStop-v0",
    "horde/EmergencyStop-v0",
    "horde/ImpactPrevention-v0",
    "horde/HallwayWorld-v0",
]


@pytest.mark.parametrize("env_id", IDS)
def test_passes_the_environment_checker_without_a_warning(env_id: str) -> None:
    env = gym.make(env_id).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float64 and obs in env.observation_space
    assert isinstance(info, dict)


def test_sync_stop_is_deterministic_for_a_seed_and_costs_microseconds() -> None:
    env = gym.make("horde/SyncEmergencyStop-v0")

    def episode(seed: int, late: int) -> tuple[list[float], list[np.ndarray]]:
        """Moves until `late` steps after the emergency flag shows, then stops."""
        obs, _ = env.reset(seed=seed)
        rewards, seen, flagged = [], [obs], 0
        terminated = False
        while not terminated:
            flagged += int(obs[0] == 1.0)
            action = horde.gym.STOP if flagged > late else horde.gym.MOVE
            obs, reward, terminated, _, _ = env.step(action)
            rewards.append(float(reward))
            seen.append(obs)
        return rewards, seen

    at_once, again = episode(11, 0), episode(11, 0)
    assert at_once[0] == again[0]
    assert all(np.array_equal(a, b) for a, b in zip(at_once[1], again[1]))
    # Stopping on the first emergency observation costs nothing in discrete time;
    # each step later costs its 10,000 microseconds.
    assert all(r == 0.0 for r in at_once[0])
    late = episode(11, 2)
    assert late[0][-3:] == [-10_000.0, -10_000.0, 0.0]
    assert len(late[0]) == len(at_once[0]) + 2


def test_wall_clock_stop_reports_the_reaction_in_info() -> None:
    env = gym.make("horde/EmergencyStop-v0", onset_min=0.02, onset_max=0.05).unwrapped
    obs, info = env.reset(seed=1)
    assert info["onset"] is None and info["observations"] == 1
    while obs[0] == 0.0:
        time.sleep(0.001)
        obs, _, terminated, _, info = env.observe()
        assert not terminated
    assert info["stimulus_observed"] == info["time"] and info["onset"] <= info["time"]
    obs, reward, terminated, truncated, info = env.step(horde.gym.STOP)
    assert terminated and not truncated and reward < 0.0
    assert info["end_reason"] == "stopped" and not info["failed_stop"]
    assert info["response"] == info["action_time"]
    assert info["reaction_us"] == pytest.approx((info["response"] - info["onset"]) * 1e6)
    assert info["observation_to_action_us"] >= 0.0
    assert env.episode_log()["reaction_us"] == info["reaction_us"]
    assert env.now() >= info["action_time"]


def test_tasks_take_their_parameters_and_refuse_bad_ones() -> None:
    env = gym.make("horde/HallwayWorld-v0", width=0.4, corridor=0.3).unwrapped
    assert env.params["width"] == 0.4
    assert env.observation_space.high[1] == 0.4 and env.observation_space.low[1] == -0.3
    assert env.sensor_names == ["wall_left", "x", "y"]
    with pytest.raises(ValueError, match="unknown field `sped`"):
        gym.make("horde/EmergencyStop-v0", sped=2.0)
    with pytest.raises(ValueError, match="speed"):
        gym.make("horde/ImpactPrevention-v0", speed=-1.0)
    with pytest.raises(ValueError, match="step_secs"):
        gym.make("horde/SyncEmergencyStop-v0", step_secs=0.5)
    with pytest.raises(ValueError, match="not one of the task's 2 actions"):
        task = horde.WallClockTask("hallway")
        task.reset()
        task.act(2)
    with pytest.raises(ValueError, match="unknown task"):
        horde.WallClockTask("maze")
    with pytest.raises(RuntimeError, match="reset"):
        horde.WallClockTask("emergency_stop").observe()
