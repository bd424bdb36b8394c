"""``python -m horde.bench``: the horde step from Python, against the same step from Rust.

Two identical hordes of the ``nexting`` workload (the preset
``horde.NEXTING_PRESET``: 57 drifting sensors, threshold demons at six
timescales over 5,929 tile-coded features) learn from one sensor stream. One
is stepped by a Python loop calling ``Horde.step`` with a NumPy row per
step; the other by ``Horde.step_rows(rows, chunks=False)``, the same step in
a Rust loop in this process; a third learns the rows as a recording
(``step_rows`` in chunks, each block of demons taking a chunk's steps in a
row). All start on the same observation and take the same warm-up steps;
the timed steps are then run in rounds, the first two alternating which
goes first, so that a change in the machine's load falls on both. At the end
all three hordes must predict the same, bit for bit.

``--json`` prints one line: ``steps_per_s`` (through Python),
``rust_steps_per_s`` (from Rust) and their ratio, ``recorded_steps_per_s``
(the recording), with the workload's size.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import numpy as np

import horde


def available_cores() -> int:
    """Cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def run(
    demons: int = 6_156,
    steps: int = 2_000,
    warmup: int = 200,
    rounds: int = 10,
    threads: int | None = None,
    seed: int = 1,
) -> dict[str, Any]:
    """Times `steps` steps of the nexting horde from Python and from Rust; returns the figures."""
    if steps < 1 or rounds < 1 or warmup < 0:
        raise ValueError("steps and rounds must be at least 1, warmup at least 0")
    threads = threads or available_cores()

    def nexting() -> horde.Horde:
        return horde.Horde.from_toml(
            horde.NEXTING_PRESET, demons=demons, threads=threads, name="nexting"
        )

    through_python, from_rust, recorded = nexting(), nexting(), nexting()
    stream = horde.drifting_sensors(through_python.sensors, 1 + warmup + steps, seed)
    warm, timed = stream[1 : 1 + warmup], stream[1 + warmup :]
    for h in (through_python, from_rust, recorded):
        h.start(stream[0])
    step = through_python.step
    for row in warm:
        step(row)
    from_rust.step_rows(warm, chunks=False)
    recorded.step_rows(warm)

    python_secs = rust_secs = recorded_secs = 0.0

    def python_loop(rows: np.ndarray) -> float:
        began = time.perf_counter()
        for row in rows:
            step(row)
        return time.perf_counter() - began

    def rust_loop(rows: np.ndarray) -> float:
        began = time.perf_counter()
        from_rust.step_rows(rows, chunks=False)
        return time.perf_counter() - began

    def recorded_loop(rows: np.ndarray) -> float:
        began = time.perf_counter()
        recorded.step_rows(rows)
        return time.perf_counter() - began

    for k, rows in enumerate(np.array_split(timed, min(rounds, steps))):
        if k % 2 == 0:
            python_secs += python_loop(rows)
            rust_secs += rust_loop(rows)
        else:
            rust_secs += rust_loop(rows)
            python_secs += python_loop(rows)
        recorded_secs += recorded_loop(rows)

    identical = bool(
        np.array_equal(through_python.predictions(), from_rust.predictions())
        and np.array_equal(through_python.predictions(), recorded.predictions())
    )
    python_rate, rust_rate = steps / python_secs, steps / rust_secs
    return {
        "workload": "nexting",
        "demons": len(through_python),
        "features": through_python.features,
        "sensors": through_python.sensors,
        "threads": threads,
        "steps": steps,
        "warmup": warmup,
        "rounds": min(rounds, steps),
        "steps_per_s": python_rate,
        "rust_steps_per_s": rust_rate,
        "python_over_rust": python_rate / rust_rate,
        "recorded_steps_per_s": steps / recorded_secs,
        "python_step_us": 1e6 / python_rate,
        "rust_step_us": 1e6 / rust_rate,
        "identical_predictions": identical,
    }


def main(argv: list[str] | None = None) -> int:
    """The command line; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m horde.bench",
        description="Time the nexting horde's step through the Python API and from Rust.",
    )
    parser.add_argument("--demons", type=int, default=6_156, help="demons in the horde (default 6156)")
    parser.add_argument("--steps", type=int, default=2_000, help="timed steps (default 2000)")
    parser.add_argument("--warmup", type=int, default=200, help="steps before timing (default 200)")
    parser.add_argument("--rounds", type=int, default=10, help="rounds the timed steps are split into (default 10)")
    parser.add_argument("--threads", type=int, default=None, help="threads of the step (default: all cores)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the sensor stream (default 1)")
    parser.add_argument("--json", action="store_true", help="print one JSON line")
    args = parser.parse_args(argv)
    if args.demons < 1 or args.steps < 1 or args.rounds < 1 or args.warmup < 0:
        parser.error("--demons, --steps and --rounds must be at least 1, --warmup at least 0")
    if args.threads is not None and args.threads < 1:
        parser.error("--threads must be at least 1")
    report = run(args.demons, args.steps, args.warmup, args.rounds, args.threads, args.seed)
    if args.json:
        print(json.dumps(report))
    else:
        print(
            f"nexting: {report['demons']} demons, {report['features']} features, "
            f"{report['threads']} threads, {report['steps']} steps after {report['warmup']}"
        )
        print(f"through Python  {report['steps_per_s']:10.1f} steps/s  {report['python_step_us']:8.1f} us/step")
        print(f"from Rust       {report['rust_steps_per_s']:10.1f} steps/s  {report['rust_step_us']:8.1f} us/step")
        print(f"Python / Rust   {report['python_over_rust']:10.3f}")
        print(f"identical predictions: {report['identical_predictions']}")
    return 0 if report["identical_predictions"] else 1


if __name__ == "__main__":
    sys.exit(main())
