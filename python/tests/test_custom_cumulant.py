"""Custom cumulants: one vectorised Python call per step, its values learned."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import stream, two_sensor_coder

import horde

c = horde.Cumulant


def tabular() -> horde.OneHot:
    """One state: every demon learns a single value."""
    return horde.OneHot(0, 1, 2)


def constant_demons(name: str, cumulant: horde.Cumulant) -> list[horde.Demon]:
    return [
        horde.Demon(f"{name} {k}", cumulant, gamma=0.9, lambda_=0.0, step_size=0.1, per_active=False)
        for k in range(2)
    ]


def test_called_once_per_step_and_learned_as_a_constant_would_be() -> None:
    calls: list[np.ndarray] = []

    def cumulants(observation: np.ndarray) -> np.ndarray:
        calls.append(observation.copy())
        return np.array([1.0, 2.0])

    demons = [
        horde.Demon("custom 1", c.custom(), gamma=0.9, lambda_=0.0, step_size=0.5, per_active=False),
        horde.Demon("constant 1", c.constant(1.0), gamma=0.9, lambda_=0.0, step_size=0.5,
                    per_active=False),
        horde.Demon("custom 2", c.custom(), gamma=0.9, lambda_=0.0, step_size=0.5, per_active=False),
    ]
    h = horde.Horde(tabular(), demons, custom_cumulant=cumulants)
    assert h.custom_cumulants == 2
    rows = stream(401)
    h.start(rows[0])
    assert calls == []
    for k, row in enumerate(rows[1:], start=1):
        h.step(row)
        assert len(calls) == k
    assert np.array_equal(calls[-1], rows[-1])
    v = h.predictions()
    # c / (1 - gamma): 10 and 20.
    assert v[0] == pytest.approx(10.0, abs=1e-3) and v[2] == pytest.approx(20.0, abs=2e-3)
    assert v[0] == v[1]  # the same arithmetic as the built-in constant


def test_each_demon_learns_its_own_value_of_the_observation() -> None:
    """Custom cumulants of the observation learn exactly what sensor cumulants
    learn from observations that carry the same values as extra sensors."""

    def cumulants(observation: np.ndarray) -> list[float]:
        return [observation[0] + observation[1], observation[0] * observation[1]]

    def demons(first: horde.Cumulant, second: horde.Cumulant) -> list[horde.Demon]:
        return [
            horde.Demon("sum", first, gamma=0.8, lambda_=0.9, step_size=0.1),
            horde.Demon("product", second, gamma=0.5, lambda_=0.9, step_size=0.1),
        ]

    custom = horde.Horde(two_sensor_coder(), demons(c.custom(), c.custom()), custom_cumulant=cumulants)
    groups = [horde.TileGroup(0, 0.0, 1.0, 6), horde.TileGroup(1, 0.0, 1.0, 6),
              horde.TileGroup([0, 1], 0.0, 1.0, 4)]
    widened = horde.TileCoder(4, 8, groups, bias=True)
    reference = horde.Horde(widened, demons(c.sensor(2), c.sensor(3)))
    rows = stream(201)
    extended = np.column_stack([rows, rows[:, 0] + rows[:, 1], rows[:, 0] * rows[:, 1]])
    custom.start(rows[0])
    reference.start(extended[0])
    for row, wide in zip(rows[1:], extended[1:]):
        custom.step(row)
        reference.step(wide)
    assert custom.prediction(0) > custom.prediction(1) > 0.0
    assert np.array_equal(custom.predictions(), reference.predictions())


def test_a_bad_result_refuses_the_step_and_changes_nothing() -> None:
    results: list[object] = []

    def cumulants(observation: np.ndarray) -> object:
        return results.pop()

    h = horde.Horde(tabular(), constant_demons("custom", c.custom()), custom_cumulant=cumulants)
    h.start([0.0, 0.0])
    for result, kind, why in [
        ([1.0], ValueError, "returned 1 values; the horde has 2"),
        ([1.0, np.nan], ValueError, r"NaN at index 1 \(demon 1\)"),
        (np.array(["a", "b"]), TypeError, "custom_cumulant's result has dtype"),
        (np.ones((2, 2)), ValueError, "one-dimensional"),
    ]:
        results.append(result)
        with pytest.raises(kind, match=why):
            h.step([0.0, 0.0])
    assert h.steps == 0

    def failing(observation: np.ndarray) -> np.ndarray:
        raise KeyError("no such signal")

    broken = horde.Horde(tabular(), constant_demons("custom", c.custom()), custom_cumulant=failing)
    broken.start([0.0, 0.0])
    with pytest.raises(KeyError, match="no such signal"):
        broken.step([0.0, 0.0])
    assert broken.steps == 0


def test_not_called_for_observations_the_core_refuses() -> None:
    calls = []

    def cumulants(observation: np.ndarray) -> np.ndarray:
        calls.append(1)
        return np.zeros(2)

    h = horde.Horde(tabular(), constant_demons("custom", c.custom()), custom_cumulant=cumulants)
    h.start([0.0, 0.0])
    with pytest.raises(ValueError, match="sensor readings"):
        h.step([0.0])
    with pytest.raises(ValueError, match="not finite"):
        h.step([np.nan, 0.0])
    assert calls == []


def test_custom_cumulants_need_their_callable() -> None:
    demons = constant_demons("custom", c.custom())
    with pytest.raises(ValueError, match=r"demons \[0, 1\] have custom cumulants"):
        horde.Horde(tabular(), demons)
    with pytest.raises(ValueError, match="no demon has Cumulant.custom"):
        horde.Horde(tabular(), constant_demons("c", c.constant(1.0)), custom_cumulant=len)
    with pytest.raises(TypeError, match="callable"):
        horde.Horde(tabular(), demons, custom_cumulant=3)
    with pytest.raises(ValueError, match="custom cumulant"):
        horde.Demon("z", c.sensor(0), gamma=0.9, lambda_=0.0, step_size=0.1, terminal=c.custom())
    h = horde.Horde(tabular(), demons, custom_cumulant=lambda o: np.zeros(2))
    with pytest.raises(ValueError, match="step_rows"):
        h.step_rows(np.zeros((3, 2)))
