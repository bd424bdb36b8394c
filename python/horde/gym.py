"""The paper's tasks as Gymnasium environments.

Importing this module registers them:

- ``horde/SyncEmergencyStop-v0``: the emergency stop in discrete time; it
  waits for the agent (deterministic for a seed).
- ``horde/EmergencyStop-v0``: a joint sweeping its range on the wall clock;
  at a random instant an emergency begins and the agent must stop it.
- ``horde/ImpactPrevention-v0``: an arm approaching an egg; a simulated
  participant presses a button, and the stop must arrive before contact.
- ``horde/HallwayWorld-v0``: move up a hallway and turn left into an opening
  as soon as it appears.

The three wall-clock tasks do not wait: their state is a function of the
time, so it moves on while the agent computes. ``step(action)`` sends the
action at once and returns the observation read right after it arrived
(Gymnasium's order); ``observe()`` and ``act(action)`` let an agent order its
own loop (observe, choose, act, learn for reactive SARSA; an acting thread
beside a learning one for the concurrent order). Rewards are in the tasks'
units: minus the microseconds spent in the emergency, -1 per stop in Normal.
Every ``info`` holds the event times in seconds on the task's clock
(``time`` of the observation, ``onset``, ``stimulus_observed``,
``response``, ``end_time`` and ``end_reason``), the episode's reaction time
in microseconds once there is one (``reaction_us``), and ``action_time``
for a step. They are registered ``nondeterministic``: the same seed and
actions give different observations at different speeds of the agent.

Keyword arguments of the environments are the tasks' parameters (for
example ``gym.make("horde/EmergencyStop-v0", speed=2.0)``); the task's seed
comes from ``reset(seed=...)``.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from horde._horde import SyncStopTask, WallClockTask

__all__ = [
    "LEFT",
    "MOVE",
    "STOP",
    "UP",
    "EmergencyStopEnv",
    "HallwayWorldEnv",
    "ImpactPreventionEnv",
    "SyncEmergencyStopEnv",
]

#: Observations are float64 arrays; `Any` matches the dtype parameter of `spaces.Box`.
Observation = NDArray[Any]

#: The arm tasks' actions: stop, and keep moving.
STOP, MOVE = 0, 1
#: Hallway World's actions: move up, and move left.
UP, LEFT = 0, 1

#: Bounds are widened by this much where a reading is a product of clock
#: time and speed, which rounds to the nanosecond.
_ROUNDING = 1e-6

#: The largest seed the tasks take, drawn from the environment's generator.
_SEED_BOUND = 2**63


def _box(low: list[float], high: list[float]) -> spaces.Box:
    return spaces.Box(
        np.array(low, dtype=np.float64),
        np.array(high, dtype=np.float64),
        dtype=np.float64,
    )


def _arm_space(arm: dict[str, Any]) -> spaces.Box:
    """Emergency flag, angle, angular velocity, load, temperature."""
    lo, hi = sorted((arm["start_angle"], arm["end_angle"]))
    speed = arm["speed"]
    return _box([0.0, lo, -speed, -0.9, 33.0], [1.0, hi, speed, 0.9, 37.0])


class SyncEmergencyStopEnv(gym.Env[Observation, np.int64]):
    """The emergency stop in discrete time (``horde/SyncEmergencyStop-v0``).

    Actions: 0 stops, 1 keeps moving. Each step advances ``step_secs``
    simulated seconds (0.01 by default). Stopping in Normal costs -1; every
    step in the emergency costs its microseconds; a stop in the emergency
    ends the episode, reaching the end of the range ends it as a failed stop.
    Keyword arguments: ``step_secs`` and ``arm``, a dictionary of the arm's
    parameters (``start_angle``, ``end_angle``, ``speed``, ``onset_min``,
    ``onset_max``).
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, render_mode: str | None = None, **params: Any) -> None:
        self.render_mode = render_mode
        self._params = params
        probe = SyncStopTask(params or None)
        self.params: dict[str, Any] = probe.params
        self.sensor_names: list[str] = probe.sensor_names
        self.observation_space = _arm_space(self.params["arm"])
        self.action_space = spaces.Discrete(2)
        self._task: SyncStopTask | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None or self._task is None:
            arm = {**self._params.get("arm", {}), "seed": self._draw_seed()}
            self._task = SyncStopTask({**self._params, "arm": arm})
        return self._task.reset(), {}

    def step(
        self, action: np.int64 | int
    ) -> tuple[Observation, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._task is None:
            raise RuntimeError("call reset before step")
        observation, reward, terminated, truncated = self._task.step(int(action))
        return observation, reward, terminated, truncated, {}

    def _draw_seed(self) -> int:
        return int(self.np_random.integers(_SEED_BOUND))


class _WallClockEnv(gym.Env[Observation, np.int64]):
    """A wall-clock task as a Gymnasium environment; see the module docs."""

    metadata: dict[str, Any] = {"render_modes": []}
    task: str

    def __init__(self, render_mode: str | None = None, **params: Any) -> None:
        self.render_mode = render_mode
        self._params = params
        probe = WallClockTask(self.task, params or None)
        self.params: dict[str, Any] = probe.params
        self.sensor_names: list[str] = probe.sensor_names
        self.observation_space = self._space(self.params)
        self.action_space = spaces.Discrete(probe.actions)
        self._task: WallClockTask | None = None

    @staticmethod
    def _space(params: dict[str, Any]) -> spaces.Box:
        raise NotImplementedError

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None or self._task is None:
            seed_for_task = int(self.np_random.integers(_SEED_BOUND))
            self._task = WallClockTask(self.task, {**self._params, "seed": seed_for_task})
        self._task.reset()
        observation, _, _, _, info = self.observe()
        return observation, info

    def step(
        self, action: np.int64 | int
    ) -> tuple[Observation, SupportsFloat, bool, bool, dict[str, Any]]:
        arrived = self.act(action)
        observation, reward, terminated, truncated, info = self.observe()
        info["action_time"] = arrived
        return observation, reward, terminated, truncated, info

    def observe(self) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        """The state now: ``(observation, reward, terminated, truncated, info)``.

        The reward is what accrued since the previous observation.
        """
        task = self._running()
        sensors, reward, terminated, truncated, time, control_state = task.observe()
        info = task.log()
        info["time"] = time
        info["control_state"] = control_state
        return sensors, reward, terminated, truncated, info

    def act(self, action: np.int64 | int) -> float:
        """Sends ``action`` now; returns the instant it arrived (seconds)."""
        return self._running().act(int(action))

    def now(self) -> float:
        """The time now on the task's clock, in seconds."""
        return self._running().now()

    def episode_log(self) -> dict[str, Any]:
        """The current (or just ended) episode's record: event times, reward,
        counts and reaction time (see ``WallClockTask.log``)."""
        return self._running().log()

    def _running(self) -> WallClockTask:
        if self._task is None:
            raise RuntimeError("call reset first")
        return self._task


class EmergencyStopEnv(_WallClockEnv):
    """The paper's Experiment 1 on the wall clock (``horde/EmergencyStop-v0``).

    A joint sweeps from ``start_angle`` to ``end_angle`` at ``speed`` rad/s;
    between ``onset_min`` and ``onset_max`` seconds after the reset the
    emergency begins. Actions: 0 stops, 1 keeps moving. Sensors: emergency
    flag, angle, angular velocity, load, temperature.
    """

    task = "emergency_stop"

    @staticmethod
    def _space(params: dict[str, Any]) -> spaces.Box:
        return _arm_space(params)


class ImpactPreventionEnv(_WallClockEnv):
    """The paper's Experiment 2 (``horde/ImpactPrevention-v0``): stop the arm
    before it reaches the egg, after a simulated participant's button press.

    Actions: 0 stops, 1 keeps moving. Sensors: button pressed, distance to
    the object (m, negative past contact), approach speed (m/s).
    """

    task = "impact_prevention"

    @staticmethod
    def _space(params: dict[str, Any]) -> spaces.Box:
        distance, overtravel, speed = params["distance"], params["overtravel"], params["speed"]
        return _box([0.0, -overtravel - _ROUNDING, 0.0], [1.0, distance, speed])


class HallwayWorldEnv(_WallClockEnv):
    """The paper's Hallway World (``horde/HallwayWorld-v0``): move up (action
    0) and turn left (action 1) into the opening as soon as it appears.

    Sensors: wall on the left (0 or 1), x and y (m).
    """

    task = "hallway"

    @staticmethod
    def _space(params: dict[str, Any]) -> spaces.Box:
        return _box(
            [0.0, -params["corridor"], 0.0],
            [1.0, params["width"], params["length"]],
        )


def _register() -> None:
    environments = [
        ("horde/SyncEmergencyStop-v0", "SyncEmergencyStopEnv", False),
        ("horde/EmergencyStop-v0", "EmergencyStopEnv", True),
        ("horde/ImpactPrevention-v0", "ImpactPreventionEnv", True),
        ("horde/HallwayWorld-v0", "HallwayWorldEnv", True),
    ]
    for env_id, name, nondeterministic in environments:
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=f"horde.gym:{name}",
                nondeterministic=nondeterministic,
            )


_register()
