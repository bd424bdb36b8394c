"""The step releases the GIL: a Python acting loop keeps cycling while the horde learns."""

from __future__ import annotations

import threading

import horde


def test_an_acting_loop_keeps_cycling_during_long_steps() -> None:
    # 60,000 demons of the arm's preset on one thread, each updating every
    # traced feature (the direct trace method): steps of about 10 ms.
    h = horde.Horde.from_toml(horde.ARM_PRESET, demons=60_000, threads=1, trace_method="direct")
    rows = horde.drifting_sensors(h.sensors, 21, seed=5)
    h.start(rows[0])
    for row in rows[1:6]:
        h.step(row)  # lets the traces grow to their working length

    cycles = 0
    cycles_while_learning = 0
    stop = threading.Event()

    def acting_loop() -> None:
        # `busy` is true only while the step holds the horde; a thread can
        # see it true only if the step has let go of the GIL.
        nonlocal cycles, cycles_while_learning
        while not stop.is_set():
            cycles += 1
            if h.busy:
                cycles_while_learning += 1

    acting = threading.Thread(target=acting_loop)
    acting.start()
    grew = []
    try:
        for row in rows[6:]:
            before = cycles, cycles_while_learning
            h.step(row)
            grew.append((cycles - before[0], cycles_while_learning - before[1]))
    finally:
        stop.set()
        acting.join()
    assert not h.busy
    assert sum(during for _, during in grew) > 100, f"cycles in each step, and while learning: {grew}"
    assert sum(1 for total, during in grew if total > 0 and during > 0) >= len(grew) // 2, grew
