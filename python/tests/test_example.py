"""The example runs reactive, standard and concurrent SARSA on the wall-clock stop task."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "reactive_stop.py"


def test_reports_reaction_times_for_each_schedule() -> None:
    done = subprocess.run(
        [sys.executable, str(EXAMPLE), "--demons", "5000", "--episodes", "3", "--json",
         "--schedules", "reactive", "standard", "concurrent"],
        capture_output=True, text=True, check=True, timeout=120,
    )
    summaries = [json.loads(line) for line in done.stdout.splitlines()]
    assert [s["schedule"] for s in summaries] == ["reactive", "standard", "concurrent"]
    for s in summaries:
        assert s["demons"] == 5000 and s["episodes"] == 3
        assert s["learning_step_us_median"] > 0.0
        assert math.isfinite(s["reaction_us_median"]) and s["reaction_us_median"] > 0.0
        assert s["reaction_us_p90"] >= s["reaction_us_median"]
        assert s["failed_stops"] in range(4)
