"""The horde through the Python API: building, stepping, reading, presets."""

from __future__ import annotations

import doctest
import os

import numpy as np
import pytest
from conftest import actions, every_kind_horde, two_sensor_coder

import horde


def run_off_policy(h: horde.Horde, rows: np.ndarray, taken: np.ndarray) -> list[np.ndarray]:
    """Steps `h` through `rows` with the behaviour's actions; returns the predictions of each step."""
    out = []
    for row, a in zip(rows, taken):
        h.step_after(int(a), 0.5, row)
        out.append(h.predictions())
    return out


def test_predictions_array_equals_each_demons_prediction(observations: np.ndarray) -> None:
    h = every_kind_horde()
    h.start(observations[0])
    run_off_policy(h, observations[1:100], actions(99))
    all_at_once = h.predictions()
    assert all_at_once.dtype == np.float64
    assert all_at_once.shape == (len(h),)
    assert np.any(all_at_once != 0.0)
    one_by_one = np.array([h.prediction(k) for k in range(len(h))])
    assert np.array_equal(all_at_once, one_by_one)
    out = np.empty(len(h))
    assert h.predictions(out=out) is out
    assert np.array_equal(out, all_at_once)


PRESET = """
name = "two sensors"
seed = 3
sensors = ["a", "b"]

[features]
tilings = 8
bias = true
groups = [
    { sensors = "all", lo = 0.0, hi = 1.0, tiles = 6 },
    { sensors = "all", lo = 0.0, hi = 1.0, tiles = 4, joint = true },
]

[[demons]]
name = "{sensor} at {gamma}"
cumulant = "sensor"
sensor = "all"
gamma = [0.0, 0.9]
lambda = [0.5, 0.9]
step_size = { per_active = 0.1 }

[[demons]]
name = "b above 0.4"
cumulant = "above"
sensor = "b"
threshold = 0.4
gamma = 0.95
lambda = 0.9
step_size = { fixed = 0.01 }
learner = { td = "replacing" }

[[demons]]
name = "time"
cumulant = "constant"
value = 1.0
gamma = 0.8
lambda = 0.0
step_size = { per_active = 0.2 }
learner = "true_online"
"""


def preset_in_python() -> list[horde.Demon]:
    """The preset's expansion (gamma fastest, then lambda, then sensor), written in Python."""
    c = horde.Cumulant
    demons = [
        horde.Demon(f"{s} {g} {l}", c.sensor(s), gamma=g, lambda_=l, step_size=0.1)
        for s in (0, 1)
        for l in (0.5, 0.9)
        for g in (0.0, 0.9)
    ]
    demons.append(horde.Demon("b above 0.4", c.above(1, 0.4), gamma=0.95, lambda_=0.9,
                              step_size=0.01, per_active=False, learner="td_replacing"))
    demons.append(horde.Demon("time", c.constant(1.0), gamma=0.8, lambda_=0.0,
                              step_size=0.2, learner="true_online"))
    return demons


def test_the_f16_store_predicts_near_the_exact_store(observations: np.ndarray) -> None:
    """Every write of the f16 store is rounded: over a stream its predictions
    are not the exact store's numbers, but stay within a small fraction of them."""
    exact = horde.Horde.from_toml(PRESET)
    half = horde.Horde.from_toml(PRESET, weight_store="f16")
    for h in (exact, half):
        h.start(observations[0])
        for row in observations[1:]:
            h.step(row)
    e, f = exact.predictions(), half.predictions()
    assert not np.array_equal(e, f)
    rms = float(np.sqrt(np.mean(e**2)))
    assert rms > 0.1
    assert float(np.sqrt(np.mean((e - f) ** 2))) < 0.01 * rms


def test_python_built_horde_predicts_as_the_same_preset(tmp_path, observations: np.ndarray) -> None:
    from_text = horde.Horde.from_toml(PRESET)
    path = tmp_path / "two.toml"
    path.write_text(PRESET)
    from_file = horde.Horde.from_preset(path)
    coder = two_sensor_coder()
    assert from_text.features == coder.features == from_file.features
    built = horde.Horde(coder, preset_in_python())
    assert len(built) == len(from_text) == 10
    for h in (from_text, from_file, built):
        h.start(observations[0])
        for row in observations[1:]:
            h.step(row)
    assert np.any(built.predictions() != 0.0)
    assert np.array_equal(built.predictions(), from_text.predictions())
    assert np.array_equal(built.predictions(), from_file.predictions())
    assert np.array_equal(built.weights(8), from_text.weights(8))


def test_preset_scales_to_n_demons() -> None:
    h = horde.Horde.from_toml(PRESET, demons=25)
    assert len(h) == 25
    assert h.names()[:2] == ["a at 0", "a at 0.9"]
    nexting = horde.Horde.from_toml(horde.NEXTING_PRESET, demons=12)
    assert (len(nexting), nexting.sensors, nexting.features) == (12, 57, 5929)


def test_step_rows_learns_as_steps_one_by_one(observations: np.ndarray) -> None:
    one_by_one, in_rust = horde.Horde.from_toml(PRESET), horde.Horde.from_toml(PRESET)
    for h in (one_by_one, in_rust):
        h.start(observations[0])
    for row in observations[1:]:
        one_by_one.step(row)
    in_rust.step_rows(observations[1:])
    assert in_rust.steps == one_by_one.steps == len(observations) - 1
    assert np.array_equal(in_rust.predictions(), one_by_one.predictions())


def drifting_rows(seed: int, count: int) -> np.ndarray:
    """`count` rows of nexting's 57 sensors, each a small step from the last."""
    rng = np.random.default_rng(seed)
    return np.clip(0.5 + np.cumsum(rng.normal(0.0, 0.05, (count, 57)), axis=0), 0.0, 1.0)


def stepped_row_by_row(h: horde.Horde, rows: np.ndarray) -> np.ndarray:
    """Starts `h` on the first row, steps it through the rest one call at a
    time, and returns the predictions after each (rows - 1 x demons)."""
    h.start(rows[0])
    expected = []
    for row in rows[1:]:
        h.step(row)
        expected.append(h.predictions())
    return np.array(expected)


def test_step_rows_returns_the_predictions_after_every_row(observations: np.ndarray) -> None:
    # 300 nexting demons in several blocks, more rows than a chunk holds.
    one_by_one = horde.Horde.from_toml(horde.NEXTING_PRESET, demons=300)
    in_rust = horde.Horde.from_toml(horde.NEXTING_PRESET, demons=300)
    rows = drifting_rows(3, 100)
    expected = stepped_row_by_row(one_by_one, rows)
    in_rust.start(rows[0])
    got = in_rust.step_rows(rows[1:], predictions=True)
    assert got is not None and got.shape == (99, 300) and got.dtype == np.float64
    assert np.array_equal(got, expected)
    row_by_row = horde.Horde.from_toml(horde.NEXTING_PRESET, demons=300)
    row_by_row.start(rows[0])
    assert np.array_equal(row_by_row.step_rows(rows[1:], predictions=True, chunks=False), got)
    assert np.any(got != 0.0)
    assert in_rust.step_rows(rows[:0], predictions=True).shape == (0, 300)
    bad = rows[1:4].copy()
    bad[2, 5] = np.nan
    with pytest.raises(ValueError, match="sensor 5"):
        in_rust.step_rows(bad, predictions=True)
    assert in_rust.steps == one_by_one.steps + 2


def resident_bytes() -> int:
    """This process's resident memory (Linux)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="reads /proc/self/statm")
def test_make_resident_faults_the_weights_in_and_changes_no_number() -> None:
    # 2,000 nexting demons: 5,929 features x 2,000 lanes of f32, 47 MB.
    def nexting() -> horde.Horde:
        return horde.Horde.from_toml(horde.NEXTING_PRESET, demons=2000)

    resident, lazy = nexting(), nexting()
    before = resident_bytes()
    resident.make_resident()
    assert resident_bytes() - before >= 0.9 * 5929 * 2000 * 4
    rows = drifting_rows(9, 40)
    assert np.array_equal(stepped_row_by_row(resident, rows), stepped_row_by_row(lazy, rows))


def test_step_rows_skips_missing_readings_as_steps_do() -> None:
    # NaN rows alone, in a run and at a chunk's edges: skipped, and the next row begins an episode.
    def skipping() -> horde.Horde:
        return horde.Horde.from_toml(horde.NEXTING_PRESET, demons=300, sensor_policy="skip")

    one_by_one, in_rust = skipping(), skipping()
    rows = drifting_rows(5, 120)
    for k in (3, 31, 32, 33, 64, 90, 91):
        rows[k, k % 57] = np.nan
    expected = stepped_row_by_row(one_by_one, rows)
    in_rust.start(rows[0])
    got = in_rust.step_rows(rows[1:], predictions=True)
    assert got is not None and np.array_equal(got, expected)
    assert in_rust.skipped_observations == one_by_one.skipped_observations == 7
    assert in_rust.steps == one_by_one.steps


def test_observations_convert_from_lists_and_other_real_dtypes(observations: np.ndarray) -> None:
    as_float = horde.Horde.from_toml(PRESET)
    as_other = horde.Horde.from_toml(PRESET)
    rows = np.round(observations * 8) / 8  # exact in float32
    as_float.start(rows[0])
    as_other.start(rows[0].tolist())
    for k, row in enumerate(rows[1:]):
        as_float.step(row)
        as_other.step(row.astype(np.float32) if k % 2 else row[::-1][::-1].copy(order="F"))
    strided = np.repeat(rows[1], 2)[::2]
    as_float.step(rows[1])
    as_other.step(strided)
    assert np.array_equal(as_float.predictions(), as_other.predictions())
    as_other.step(np.array([1, 0], dtype=np.int64))
    as_float.step(np.array([1.0, 0.0]))
    assert np.array_equal(as_float.predictions(), as_other.predictions())


def test_off_policy_and_control_demons(observations: np.ndarray) -> None:
    h = every_kind_horde()
    h.start(observations[0])
    run_off_policy(h, observations[1:], actions(len(observations) - 1))
    q = h.action_values(6)
    assert q.shape == (2,) and q.dtype == np.float64 and np.all(np.isfinite(q))
    # The control demon's value is that of its greedy action.
    assert h.prediction(6) == pytest.approx(q.max())
    assert h.weights(0).shape == (h.features,)
    assert np.any(h.weights(0) != 0.0)
    d = h.diagnostics(0)
    assert d.ude >= 0.0 and d.delta_sd > 0.0 and not d.nonfinite
    assert d.rupee is not None and d.rupee == h.rupee(0) and d.rupee >= 0.0
    ude = h.ude()
    assert ude[0] == d.ude
    assert np.isnan(ude[4]) and np.isnan(ude[6])  # autostep and control run unbatched
    assert not h.nonfinite().any()
    learners = sorted(g["learner"] for g in h.groups())
    assert learners == ["gtd", "gtd", "td", "td", "td_replacing", "true_online"]


def test_equal_probability_policies_share_a_trace() -> None:
    c, p = horde.Cumulant, horde.Policy
    demons = [
        horde.Demon(f"d{k}", c.sensor(k % 2), gamma=0.9, lambda_=0.9, step_size=0.1,
                    policy=p.probabilities([0.25, 0.75]))
        for k in range(4)
    ]
    demons.append(horde.Demon("other", c.sensor(0), gamma=0.9, lambda_=0.9, step_size=0.1,
                              policy=p.probabilities([0.5, 0.5])))
    groups = horde.Horde(two_sensor_coder(), demons).groups()
    assert sorted(g["demons"] for g in groups) == [1, 4]


def test_a_diverging_demon_is_flagged_frozen_and_reset(observations: np.ndarray) -> None:
    c = horde.Cumulant
    h = horde.Horde(two_sensor_coder(), [
        horde.Demon("calm", c.sensor(0), gamma=0.9, lambda_=0.9, step_size=0.1),
        horde.Demon("wild", c.constant(1e300), gamma=0.99, lambda_=0.9, step_size=1e10,
                    per_active=False),
    ])
    h.start(observations[0])
    for row in observations[1:50]:
        h.step(row)
    assert h.nonfinite().tolist() == [False, True]
    assert h.diagnostics(1).nonfinite_since is not None
    assert np.isfinite(h.prediction(0))
    h.reset_demon(1)
    assert h.nonfinite().tolist() == [False, False]
    assert h.prediction(1) == 0.0


def test_properties_and_names(observations: np.ndarray) -> None:
    h = every_kind_horde(threads=1)
    assert (h.sensors, len(h), h.steps, h.sensor_policy) == (2, 8, 0, "reject")
    assert h.names()[6] == "control" and h.name(3) == "gtd off-policy"
    h.start(observations[0])
    h.step_after(0, 0.5, observations[1])
    assert h.steps == 1
    assert h.active().dtype == np.uint32
    assert np.array_equal(h.active(), two_sensor_coder().active(observations[1]))
    assert "8 demons" in repr(h)


def test_tile_coder_and_one_hot() -> None:
    coder = horde.TileCoder(1, 4, [horde.TileGroup(0, 0.0, 1.0, 2, wrap=True)])
    assert (coder.features, coder.max_active, coder.tilings, len(coder)) == (8, 4, 4, 8)
    assert coder.active([0.3]).tolist() == sorted(coder.active([1.3]).tolist())
    hashed = horde.TileCoder(2, 8, [horde.TileGroup([0, 1], [0, -1], [1, 1], [4, 8])],
                             hashed_size=64, hash_seed=5, bias=True)
    assert hashed.features == 65 and hashed.active([0.5, 0.0])[-1] == 64
    flag = horde.OneHot(0, 2, 5)
    assert flag.active([1.0, 0, 0, 0, 0]).tolist() == [1]
    assert (flag.features, flag.sensors) == (2, 5)


def test_the_package_docstring_example_runs() -> None:
    failures, tried = doctest.testmod(horde)
    assert tried > 0 and failures == 0
