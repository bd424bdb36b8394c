"""Shared hordes and streams for the tests."""

from __future__ import annotations

import numpy as np
import pytest

import horde

#: Two sensors in [0, 1], tile-coded each on its own and jointly.
SENSORS = 2


def two_sensor_coder() -> horde.TileCoder:
    """8 tilings of each sensor alone and of both jointly, with a bias feature."""
    return horde.TileCoder(
        SENSORS,
        8,
        [
            horde.TileGroup(0, 0.0, 1.0, 6),
            horde.TileGroup(1, 0.0, 1.0, 6),
            horde.TileGroup([0, 1], 0.0, 1.0, 4),
        ],
        bias=True,
    )


def every_kind_of_demon() -> list[horde.Demon | horde.ControlDemon]:
    """One demon of every learner and policy, and a control demon (id 6) with
    a demon whose policy is greedy in it."""
    c = horde.Cumulant
    return [
        horde.Demon("td", c.sensor(0), gamma=0.9, lambda_=0.9, step_size=0.1),
        horde.Demon("replacing", c.above(1, 0.5), gamma=0.8, lambda_=0.7, step_size=0.1,
                    learner="td_replacing"),
        horde.Demon("true online", c.sensor(1), gamma=0.95, lambda_=0.9, step_size=0.05,
                    learner="true_online"),
        horde.Demon("gtd off-policy", c.constant(1.0), gamma=0.9, lambda_=0.5, step_size=0.05,
                    learner="gtd", secondary_step_size=0.005, policy=horde.Policy.fixed(1)),
        horde.Demon("autostep", c.sensor(0), gamma=0.5, lambda_=0.9, step_size=0.1,
                    learner="autostep"),
        horde.Demon("td off-policy", c.sensor(1), gamma=0.0, lambda_=0.0, step_size=0.1,
                    policy=horde.Policy.probabilities([0.3, 0.7]), terminal=0.5),
        horde.ControlDemon("control", c.above(0, 0.6), actions=2, gamma=0.9, lambda_=0.5,
                           step_size=0.1, secondary_step_size=0.01),
        horde.Demon("greedy in control", c.constant(1.0), gamma=0.8, lambda_=0.0,
                    step_size=0.05, learner="gtd", secondary_step_size=0.005,
                    policy=horde.Policy.greedy(6)),
    ]


def every_kind_horde(**options: object) -> horde.Horde:
    """A horde of `every_kind_of_demon`, RUPEE on the first demon."""
    return horde.Horde(two_sensor_coder(), every_kind_of_demon(), rupee=[0], **options)


def stream(steps: int, seed: int = 7) -> np.ndarray:
    """`steps` observations of the two drifting sensors, one a row."""
    return horde.drifting_sensors(SENSORS, steps, seed)


def actions(steps: int, seed: int = 3) -> np.ndarray:
    """A behaviour policy's actions: uniform over two."""
    return np.random.default_rng(seed).integers(0, 2, size=steps)


@pytest.fixture
def observations() -> np.ndarray:
    return stream(200)
