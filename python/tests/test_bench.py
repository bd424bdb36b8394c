"""`python -m horde.bench --json`: one JSON line, Python against Rust on the same horde."""

from __future__ import annotations

import json
import subprocess
import sys


def test_prints_one_json_line_with_both_rates() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "horde.bench", "--json", "--demons", "300", "--steps", "60",
         "--warmup", "10", "--rounds", "3", "--threads", "1"],
        capture_output=True, text=True, check=True, timeout=120,
    )
    lines = done.stdout.strip().splitlines()
    assert len(lines) == 1
    report = json.loads(lines[0])
    assert report["workload"] == "nexting"
    assert (report["demons"], report["features"], report["steps"]) == (300, 5929, 60)
    assert report["steps_per_s"] > 0 and report["rust_steps_per_s"] > 0
    assert report["python_over_rust"] == report["steps_per_s"] / report["rust_steps_per_s"]
    assert report["recorded_steps_per_s"] > 0
    assert report["identical_predictions"] is True


def test_refuses_bad_arguments() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "horde.bench", "--steps", "0"],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert done.returncode == 2 and "--steps" in done.stderr
