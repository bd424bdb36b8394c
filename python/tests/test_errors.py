"""Bad input raises ValueError or TypeError naming the problem, and changes nothing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import every_kind_horde, stream, two_sensor_coder
from test_horde import PRESET

import horde

c = horde.Cumulant


def started(**options: object) -> horde.Horde:
    h = horde.Horde.from_toml(PRESET, **options)
    h.start([0.5, 0.5])
    return h


def test_observations_of_the_wrong_length_shape_or_dtype() -> None:
    h = started()
    for bad, kind, why in [
        ([0.5, 0.5, 0.5], ValueError, "3 sensor readings, expected 2"),
        (np.zeros((2, 1)), ValueError, "one-dimensional"),
        (0.5, ValueError, "one-dimensional"),
        (np.array([1j, 0]), TypeError, "complex128"),
        (np.array(["a", "b"]), TypeError, "dtype <U1"),
        (np.array([None, None]), TypeError, "dtype object"),
        ("0.5", TypeError, "string"),
        (None, TypeError, "None"),
        ([0.5, "x"], TypeError, "float64"),
    ]:
        with pytest.raises(kind, match=why):
            h.step(bad)
    assert h.steps == 0
    with pytest.raises(ValueError, match="sensor readings"):
        h.start([0.5])
    with pytest.raises(ValueError, match="2-D"):
        h.step_rows([0.5, 0.5])


def test_a_nan_reading_is_refused_or_skipped_per_the_sensor_policy() -> None:
    rejecting = started()
    rejecting.step([0.2, 0.3])
    before = rejecting.predictions()
    with pytest.raises(ValueError, match="sensor 1 reads NaN, which is not finite"):
        rejecting.step([0.5, np.nan])
    with pytest.raises(ValueError, match="sensor 0 reads inf"):
        rejecting.step([np.inf, 0.5])
    assert rejecting.steps == 1 and np.array_equal(rejecting.predictions(), before)

    skipping = started(sensor_policy="skip")
    skipping.step([0.2, 0.3])
    skipping.step([np.nan, 0.5])
    assert skipping.skipped_observations == 1 and skipping.steps == 1
    assert np.array_equal(skipping.predictions(), before)
    skipping.step([0.4, 0.4])  # begins a new episode: nothing learned on arrival
    assert skipping.steps == 1
    skipping.step([0.5, 0.4])
    assert skipping.steps == 2


def test_bad_demon_parameters() -> None:
    for make, why in [
        (lambda: horde.Demon("g", c.sensor(0), gamma=1.5, lambda_=0.9, step_size=0.1),
         "demon 'g': gamma: 1.5 is outside"),
        (lambda: horde.Demon("g", c.sensor(0), gamma=np.nan, lambda_=0.9, step_size=0.1),
         "gamma: NaN is outside"),
        (lambda: horde.Demon("l", c.sensor(0), gamma=0.9, lambda_=-0.1, step_size=0.1),
         "lambda: -0.1 is outside"),
        (lambda: horde.Demon("a", c.sensor(0), gamma=0.9, lambda_=0.9, step_size=0.0),
         "step size: 0 is not a positive finite number"),
        (lambda: horde.Demon("u", c.sensor(0), gamma=0.9, lambda_=0.9, step_size=0.1,
                             learner="sarsa"), "unknown learner 'sarsa'"),
        (lambda: horde.Demon("b", c.sensor(0), gamma=0.9, lambda_=0.9, step_size=0.1,
                             learner="gtd"), "needs secondary_step_size"),
        (lambda: horde.Demon("s", c.sensor(0), gamma=0.9, lambda_=0.9, step_size=0.1,
                             secondary_step_size=0.1), "for learner 'gtd' only"),
        (lambda: c.sensor(-1), "non-negative"),
        (lambda: c.constant(np.inf), "not finite"),
        (lambda: c.above(0, np.nan), "threshold NaN is not finite"),
        (lambda: horde.Policy.probabilities([0.5, 0.6]), "sum to 1.1"),
        (lambda: horde.Policy.probabilities([1.5, -0.5]), "outside"),
        (lambda: horde.Policy.epsilon_greedy(0, 2.0), "epsilon"),
        (lambda: horde.ControlDemon("q", c.sensor(0), actions=0, gamma=0.9, lambda_=0.9,
                                    step_size=0.1, secondary_step_size=0.01), "no actions"),
        (lambda: horde.TileCoder(1, 0, [horde.TileGroup(0, 0.0, 1.0, 4)]), "tilings"),
        (lambda: horde.TileGroup([0, 1], [0.0], 1.0, 4), "lo has 1 values for 2 sensors"),
        (lambda: horde.OneHot(3, 2, 2), "does not exist"),
    ]:
        with pytest.raises(ValueError, match=why):
            make()
    with pytest.raises(TypeError):
        horde.Demon("t", c.sensor(0), gamma="high", lambda_=0.9, step_size=0.1)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        horde.Demon("t", 0, gamma=0.9, lambda_=0.9, step_size=0.1)  # type: ignore[arg-type]


def test_bad_hordes() -> None:
    coder = two_sensor_coder()
    ok = horde.Demon("ok", c.sensor(0), gamma=0.9, lambda_=0.9, step_size=0.1)
    for make, kind, why in [
        (lambda: horde.Horde(coder, [ok, "demon"]), TypeError, r"demons\[1\] is a str"),
        (lambda: horde.Horde("coder", [ok]), TypeError, "TileCoder or a OneHot"),
        (lambda: horde.Horde(coder, 3), TypeError, "sequence"),
        (lambda: horde.Horde(coder, [horde.Demon("far", c.sensor(5), gamma=0.9, lambda_=0.9,
                                                 step_size=0.1)]),
         ValueError, "sensor 5 does not exist"),
        (lambda: horde.Horde(coder, [horde.Demon("t", c.sensor(0), gamma=0.9, lambda_=0.9,
                                                 step_size=0.1, learner="true_online",
                                                 policy=horde.Policy.fixed(1))]),
         ValueError, "on-policy only"),
        (lambda: horde.Horde(coder, [horde.Demon("g", c.sensor(0), gamma=0.9, lambda_=0.9,
                                                 step_size=0.1, policy=horde.Policy.greedy(0))]),
         ValueError, "not a control demon"),
        (lambda: horde.Horde(coder, [ok], sensor_policy="ignore"), ValueError, "sensor_policy"),
        (lambda: horde.Horde(coder, [ok], trace_method="fast"), ValueError, "trace_method"),
        (lambda: horde.Horde(coder, [ok], weight_store="bf16"), ValueError, "weight_store"),
        (lambda: horde.Horde.from_toml(PRESET, weight_store="f64"), ValueError, "weight_store"),
        (lambda: horde.Horde(coder, [ok], threads=0), ValueError, "threads"),
        (lambda: horde.Horde(coder, [ok], ude_rate=2.0), ValueError, "ude_rate"),
        (lambda: horde.Horde(coder, [ok], rupee=[4]), ValueError, "rupee"),
        (lambda: horde.Horde.from_toml(PRESET, demons=0), ValueError, "at least 1"),
    ]:
        with pytest.raises(kind, match=why):
            make()


def test_bad_presets_name_the_file_line_and_field(tmp_path: Path) -> None:
    bad = PRESET.replace("gamma = 0.95", "gamma = 1.95")
    with pytest.raises(horde.PresetError, match=r"two.toml:\d+: demons\[1\].gamma: 1.95 is outside"):
        horde.Horde.from_toml(bad, name="two.toml")
    with pytest.raises(horde.PresetError, match="unknown field"):
        horde.Horde.from_toml(PRESET.replace("seed = 3", "seeds = 3"))
    with pytest.raises(FileNotFoundError):
        horde.Horde.from_preset(tmp_path / "missing.toml")


def test_calls_out_of_order_and_bad_steps() -> None:
    h = every_kind_horde()
    with pytest.raises(RuntimeError, match="start"):
        h.step_after(0, 0.5, [0.5, 0.5])
    h.start([0.5, 0.5])
    with pytest.raises(ValueError, match="use step_after"):
        h.step([0.5, 0.5])
    with pytest.raises(ValueError, match=r"mu = 0 for action 1 must lie in \(0, 1\]"):
        h.step_after(1, 0.0, [0.5, 0.5])
    with pytest.raises(ValueError, match="action taken: 2 is not one of the 2 actions"):
        h.step_after(2, 0.5, [0.5, 0.5])
    with pytest.raises(ValueError, match="non-negative"):
        h.step_after(-1, 0.5, [0.5, 0.5])
    for read in (h.prediction, h.weights, h.diagnostics, h.name, h.action_values):
        with pytest.raises(ValueError, match="demon 8 does not exist"):
            read(8)
    with pytest.raises(ValueError, match="not a control demon"):
        h.action_values(0)
    with pytest.raises(ValueError, match="unbatched"):
        h.weights(4)
    with pytest.raises(ValueError, match="not monitored"):
        h.rupee(1)
    with pytest.raises(ValueError, match="out has 3 entries"):
        h.predictions(out=np.zeros(3))
    assert h.steps == 0


def test_probability_policies_must_cover_the_control_demons_actions() -> None:
    demons = [
        horde.ControlDemon("q", c.sensor(0), actions=3, gamma=0.9, lambda_=0.9, step_size=0.1,
                           secondary_step_size=0.01),
        horde.Demon("p", c.sensor(0), gamma=0.9, lambda_=0.9, step_size=0.1,
                    policy=horde.Policy.probabilities([0.5, 0.5])),
    ]
    with pytest.raises(ValueError, match="probabilities of 2 actions; the control demons have 3"):
        horde.Horde(two_sensor_coder(), demons)


def test_step_rows_refuses_at_the_first_bad_row() -> None:
    h = started()
    rows = stream(10)
    rows[5, 1] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        h.step_rows(rows)
    assert h.steps == 5
