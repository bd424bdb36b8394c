"""Checkpoints from Python: the Rust crate's files, resumed bit for bit, refused whole."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import actions, every_kind_horde, stream
from test_horde import PRESET, run_off_policy

import horde


def test_round_trip_continues_bit_for_bit(tmp_path: Path) -> None:
    rows, taken = stream(301), actions(300)
    first = every_kind_horde()
    first.start(rows[0])
    run_off_policy(first, rows[1:151], taken[:150])
    path = tmp_path / "every-kind.ckpt"
    first.save(path)
    expected = run_off_policy(first, rows[151:], taken[150:])

    resumed = every_kind_horde()
    resumed.load(str(path))
    assert resumed.steps == 150
    got = run_off_policy(resumed, rows[151:], taken[150:])
    for e, g in zip(expected, got):
        assert np.array_equal(e, g)
    for demon in (0, 1, 2, 3, 5, 7):
        assert np.array_equal(first.weights(demon), resumed.weights(demon))
    assert np.array_equal(first.action_values(6), resumed.action_values(6))
    assert first.rupee(0) == resumed.rupee(0)


def test_a_corrupted_truncated_or_foreign_file_is_refused_and_changes_nothing(
    tmp_path: Path,
) -> None:
    rows = stream(60)
    h = horde.Horde.from_toml(PRESET)
    h.start(rows[0])
    h.step_rows(rows[1:30])
    good = tmp_path / "good.ckpt"
    h.save(good)
    h.step_rows(rows[30:])
    before = h.predictions()

    data = bytearray(good.read_bytes())
    flipped = tmp_path / "flipped.ckpt"
    data[len(data) // 2] ^= 0x10
    flipped.write_bytes(bytes(data))
    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes(good.read_bytes()[: len(data) // 3])
    foreign = tmp_path / "foreign.ckpt"
    horde.Horde.from_toml(PRESET, demons=11).save(foreign)
    for bad, why in [(flipped, "checksum"), (truncated, "truncated"), (foreign, "another horde")]:
        with pytest.raises(horde.CheckpointError, match=why) as refused:
            h.load(bad)
        assert str(bad) in str(refused.value)
        assert isinstance(refused.value, ValueError)
        assert np.array_equal(h.predictions(), before)
    with pytest.raises(FileNotFoundError):
        h.load(tmp_path / "missing.ckpt")
    with pytest.raises(OSError):
        h.save(tmp_path / "no such directory" / "x.ckpt")
    h.load(good)
    assert h.steps == 29
