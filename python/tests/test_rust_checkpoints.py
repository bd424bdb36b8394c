"""Checkpoints cross between the Rust command line (`horde learn`) and Python, both ways.

Runs when the command line is built (`cargo build --release` at the crate's
root, or `HORDE_BIN` naming the binary); skipped otherwise.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import horde

ROOT = Path(__file__).resolve().parents[2]
BINARY = Path(os.environ.get("HORDE_BIN", ROOT / "target" / "release" / "horde"))
ARM = ROOT / "demons" / "arm.toml"

pytestmark = pytest.mark.skipif(
    not (BINARY.is_file() and ARM.is_file()),
    reason="the horde command line is not built (cargo build --release)",
)


def learn(*args: str | Path) -> str:
    done = subprocess.run(
        [str(BINARY), "learn", "--demons-file", str(ARM), *map(str, args)],
        capture_output=True, text=True, check=True, timeout=300,
    )
    return done.stdout


def rows() -> np.ndarray:
    """The stream `horde learn` learns from: its seed 1, the arm's five sensors."""
    return horde.drifting_sensors(5, 501, seed=1)


def test_a_checkpoint_saved_by_horde_learn_continues_in_python(tmp_path: Path) -> None:
    saved = tmp_path / "rust.ckpt"
    learn("--steps", "300", "--save", saved)
    stream = rows()
    resumed = horde.Horde.from_preset(ARM)
    resumed.load(saved)
    assert resumed.steps == 300
    resumed.step_rows(stream[301:])
    straight = horde.Horde.from_preset(ARM)
    straight.start(stream[0])
    straight.step_rows(stream[1:])
    assert np.array_equal(resumed.predictions(), straight.predictions())


def test_a_checkpoint_saved_from_python_continues_in_horde_learn(tmp_path: Path) -> None:
    stream = rows()
    h = horde.Horde.from_preset(ARM)
    h.start(stream[0])
    h.step_rows(stream[1:301])
    from_python, from_rust = tmp_path / "python.ckpt", tmp_path / "rust.ckpt"
    h.save(from_python)
    assert "500 steps in all" in learn("--steps", "200", "--load", from_python, "--save", from_rust)
    h.step_rows(stream[301:])
    back = horde.Horde.from_preset(ARM)
    back.load(from_rust)
    assert back.steps == 500
    assert np.array_equal(back.predictions(), h.predictions())
