"""A compiled Horde of general value functions, learning online from NumPy arrays.

A Horde is a crowd of *demons*: thousands of predictions about a stream of
sensor readings, each learning online with TD(lambda) and its relatives
(true online TD, GTD, Autostep) or, for control demons, GQ(lambda). The
learning runs in Rust, with the GIL released; observations go in and
predictions come out as NumPy float64 arrays.

>>> import numpy as np
>>> import horde
>>> coder = horde.TileCoder(1, 8, [horde.TileGroup(0, 0.0, 1.0, 10)], bias=True)
>>> h = horde.Horde(coder, [
...     horde.Demon("sensor 0 soon", horde.Cumulant.sensor(0),
...                 gamma=0.9, lambda_=0.9, step_size=0.1),
... ])
>>> h.start(np.array([0.5]))
>>> h.step(np.array([0.6]))
>>> h.predictions().shape
(1,)

``horde.gym`` registers the paper's tasks as Gymnasium environments, and
``python -m horde.bench`` times the step from Python against the same horde
stepped from Rust.
"""

from horde._horde import (
    ARM_PRESET,
    NEXTING_PRESET,
    CheckpointError,
    ControlDemon,
    Cumulant,
    Demon,
    Diagnostics,
    Horde,
    OneHot,
    Policy,
    PresetError,
    SyncStopTask,
    TileCoder,
    TileGroup,
    WallClockTask,
    drifting_sensors,
)

__version__ = "0.1.0"

__all__ = [
    "ARM_PRESET",
    "NEXTING_PRESET",
    "CheckpointError",
    "ControlDemon",
    "Cumulant",
    "Demon",
    "Diagnostics",
    "Horde",
    "OneHot",
    "Policy",
    "PresetError",
    "SyncStopTask",
    "TileCoder",
    "TileGroup",
    "WallClockTask",
    "drifting_sensors",
]
