"""Type stubs of ``horde._horde``, the compiled core of the package ``horde``."""

from collections.abc import Callable, Sequence
from os import PathLike
from typing import Any, Literal, final

import numpy as np
from numpy.typing import ArrayLike, NDArray
from typing_extensions import TypeAlias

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

#: The ``nexting`` workload's preset (TOML): 57 drifting sensors, 6,156
#: threshold demons at six timescales over 5,929 tile-coded features.
NEXTING_PRESET: str
#: Predictions about the arm of the wall-clock stop task (TOML).
ARM_PRESET: str

class PresetError(ValueError):
    """A demon preset is malformed; the message names the file, the line and the field."""

class CheckpointError(ValueError):
    """A checkpoint is corrupt, truncated, of another format version, or of a horde of
    another shape; the horde that tried to load it is left as it was."""

@final
class TileGroup:
    """Sensors tile-coded jointly, each over its own range.

    ``sensors`` is one sensor index or a sequence of them (coded jointly);
    ``lo``, ``hi``, ``tiles`` and ``wrap`` are one value for every sensor of
    the group or a sequence of one value per sensor. A wrapping input is
    periodic over ``[lo, hi)`` (an angle).
    """

    def __new__(
        cls,
        sensors: int | Sequence[int],
        lo: float | Sequence[float],
        hi: float | Sequence[float],
        tiles: int | Sequence[int],
        wrap: bool | Sequence[bool] | None = None,
    ) -> TileGroup: ...
    @property
    def sensors(self) -> list[int]:
        """The sensor indices coded jointly."""
    @property
    def lo(self) -> list[float]:
        """Lower end of each sensor's range."""
    @property
    def hi(self) -> list[float]:
        """Upper end of each sensor's range."""
    @property
    def tiles(self) -> list[int]:
        """Tiles across each sensor's range."""
    @property
    def wrap(self) -> list[bool]:
        """Whether each sensor wraps around."""

@final
class TileCoder:
    """Tile coding of observations, exactly as Sutton's ``tiles3``: ``tilings``
    offset tilings over each group of sensors, plus an always-on bias feature
    if ``bias``. Dense by default; ``hashed_size`` hashes the tiles into that
    many indices with a fixed hash keyed by ``hash_seed``."""

    def __new__(
        cls,
        sensors: int,
        tilings: int,
        groups: Sequence[TileGroup],
        *,
        bias: bool = False,
        hashed_size: int | None = None,
        hash_seed: int = 0,
    ) -> TileCoder: ...
    @property
    def features(self) -> int:
        """Length of the feature vector."""
    @property
    def max_active(self) -> int:
        """The most features active for one observation."""
    @property
    def sensors(self) -> int:
        """Sensor readings an observation has."""
    @property
    def tilings(self) -> int:
        """Number of tilings."""
    def active(self, observation: ArrayLike) -> NDArray[np.uint32]:
        """The sorted indices of the features active for ``observation``, as uint32."""
    def __len__(self) -> int: ...

@final
class OneHot:
    """One-hot coding of a discrete state carried in one sensor (tabular
    learning): the reading is rounded and clamped into ``0..states``."""

    def __new__(cls, sensor: int, states: int, sensors: int) -> OneHot: ...
    @property
    def features(self) -> int:
        """Length of the feature vector (the number of states)."""
    @property
    def sensors(self) -> int:
        """Sensor readings an observation has."""
    def active(self, observation: ArrayLike) -> NDArray[np.uint32]:
        """The index of the active feature for ``observation``, as a uint32 array of one."""
    def __len__(self) -> int: ...

@final
class Cumulant:
    """The signal a demon predicts the discounted sum of: a sensor's reading, 1
    when a sensor reads above a threshold, a constant, or a custom value
    computed in Python (see ``Horde``'s ``custom_cumulant``)."""

    @staticmethod
    def sensor(index: int) -> Cumulant:
        """The reading of sensor ``index``."""
    @staticmethod
    def above(sensor: int, threshold: float) -> Cumulant:
        """1 when sensor ``sensor`` reads strictly above ``threshold``, else 0."""
    @staticmethod
    def constant(value: float) -> Cumulant:
        """The same ``value`` every step (1 predicts the discounted time to termination)."""
    @staticmethod
    def custom() -> Cumulant:
        """A value computed in Python each step: the horde's ``custom_cumulant``
        callable returns one value for every demon with a custom cumulant, in
        the order of the demons."""
    @property
    def kind(self) -> Literal["sensor", "above", "constant", "custom"]:
        """``"sensor"``, ``"above"``, ``"constant"`` or ``"custom"``."""
    def __eq__(self, value: object, /) -> bool: ...

@final
class Policy:
    """The policy a demon's prediction is about.

    Off-policy demons (every policy but ``on_policy``) learn from steps taken
    with ``Horde.step_after``, which reports the action the agent took and the
    probability its behaviour policy gave that action.
    """

    @staticmethod
    def on_policy() -> Policy:
        """Whatever the agent does (the default): no action needs reporting."""
    @staticmethod
    def fixed(action: int) -> Policy:
        """Always action ``action``."""
    @staticmethod
    def probabilities(probabilities: Sequence[float]) -> Policy:
        """The same probability of each action in every state: ``probabilities[a]``
        is pi(a), each in [0, 1], summing to 1."""
    @staticmethod
    def greedy(control: int) -> Policy:
        """Greedy in the action values of the control demon at index ``control``
        of the horde's demon list (ties to the lowest action)."""
    @staticmethod
    def epsilon_greedy(control: int, epsilon: float) -> Policy:
        """Epsilon-greedy in the action values of the control demon at index ``control``."""
    def __eq__(self, value: object, /) -> bool: ...

_Learner: TypeAlias = Literal["td", "td_replacing", "true_online", "gtd", "autostep"]

@final
class Demon:
    """A prediction demon: a question (cumulant, continuation ``gamma``, terminal
    value, target policy) and an answer (learner, trace decay ``lambda_``, step
    size).

    ``step_size`` is divided by the number of active features each step unless
    ``per_active`` is false. Learners: ``"td"`` (TD(lambda), accumulating
    traces), ``"td_replacing"``, ``"true_online"`` (dutch traces), ``"gtd"``
    (GTD(lambda); needs ``secondary_step_size``, the step size of its second
    weights), and ``"autostep"`` (per-weight step sizes, starting from
    ``step_size``). ``true_online`` and ``autostep`` are on-policy only.
    """

    def __new__(
        cls,
        name: str,
        cumulant: Cumulant,
        *,
        gamma: float,
        lambda_: float,
        step_size: float,
        learner: _Learner | str = "td",
        per_active: bool = True,
        secondary_step_size: float | None = None,
        policy: Policy | None = None,
        terminal: Cumulant | float | None = None,
    ) -> Demon: ...
    @property
    def name(self) -> str:
        """The demon's name."""
    @property
    def cumulant(self) -> Cumulant:
        """What it sums."""
    @property
    def gamma(self) -> float:
        """Its continuation."""
    @property
    def lambda_(self) -> float:
        """Its trace decay."""
    @property
    def step_size(self) -> float:
        """Its step size alpha (before division by the active features when ``per_active``)."""
    @property
    def per_active(self) -> bool:
        """Whether the step size is divided by the number of active features."""
    @property
    def learner(self) -> _Learner:
        """The learner's name."""
    @property
    def policy(self) -> Policy:
        """The target policy."""

@final
class ControlDemon:
    """A control demon: action values q(s, a) over the horde's features, learned
    off-policy by GQ(lambda), greedy in its own estimates (Greedy-GQ), or
    epsilon-greedy if ``epsilon`` is given.

    Its ``cumulant`` is the reward it maximises. A horde with control demons
    must be stepped with ``Horde.step_after``, and every control demon of a
    horde has the same number of ``actions``.
    """

    def __new__(
        cls,
        name: str,
        cumulant: Cumulant,
        *,
        actions: int,
        gamma: float,
        lambda_: float,
        step_size: float,
        secondary_step_size: float,
        per_active: bool = True,
        epsilon: float | None = None,
    ) -> ControlDemon: ...
    @property
    def name(self) -> str:
        """The demon's name."""
    @property
    def actions(self) -> int:
        """Number of actions."""

@final
class Diagnostics:
    """A batched demon's diagnostics (see ``Horde.diagnostics``)."""

    @property
    def ude(self) -> float:
        """Unexpected demon error: |mean delta| / (sd delta + 1e-12) over recent
        steps; large when the demon is surprised in a consistent direction."""
    @property
    def delta_mean(self) -> float:
        """The exponential average of the TD error."""
    @property
    def delta_sd(self) -> float:
        """The exponential standard deviation of the TD error."""
    @property
    def nonfinite_since(self) -> int | None:
        """The step at which the TD error first became NaN or infinite, or None."""
    @property
    def nonfinite(self) -> bool:
        """Whether the TD error became NaN or infinite (the demon is frozen)."""
    @property
    def rupee(self) -> float | None:
        """RUPEE, if the demon is monitored; else None."""

_SensorPolicy: TypeAlias = Literal["reject", "skip"]
_TraceMethod: TypeAlias = Literal["auto", "deferred", "direct"]
_WeightStore: TypeAlias = Literal["f32", "f16"]

@final
class Horde:
    """A Horde of demons learning online from one stream of observations.

    Build one from a feature construction and a list of ``Demon`` and
    ``ControlDemon`` specifications (a demon's id is its index in the list), or
    from a preset with ``Horde.from_preset`` / ``Horde.from_toml``.

    Observations are one-dimensional arrays of real numbers (float64, or
    anything NumPy converts to it); predictions come back as one float64
    array. Steps, checkpoint saves and loads release the GIL.
    """

    def __new__(
        cls,
        features: TileCoder | OneHot,
        demons: Sequence[Demon | ControlDemon],
        *,
        custom_cumulant: Callable[[NDArray[np.float64]], ArrayLike] | None = None,
        threads: int | None = None,
        sensor_policy: _SensorPolicy | str = "reject",
        trace_method: _TraceMethod | str = "auto",
        weight_store: _WeightStore | str = "f32",
        rupee: Sequence[int] = ...,
        ude_rate: float = 0.01,
    ) -> Horde:
        """A horde over ``features`` (a ``TileCoder`` or a ``OneHot``) of ``demons``, a
        sequence of ``Demon`` and ``ControlDemon`` specifications.

        ``custom_cumulant(observation) -> array`` is called once per step with
        the new observation (a float64 array) and returns one value for each
        demon whose cumulant is ``Cumulant.custom()``, in demon order.
        ``threads`` sizes the step's own thread pool (default: all cores),
        ``sensor_policy`` says what a NaN or infinite reading does
        (``"reject"``: the step raises ``ValueError``; ``"skip"``: it is skipped
        and counted), ``trace_method`` how traces are held (``"auto"``,
        ``"deferred"``, ``"direct"``; all exact), ``weight_store`` how the
        weights are held (``"f32"``, exact; ``"f16"``, half the memory, each
        write rounded stochastically), ``rupee`` lists demons to track RUPEE
        for, and ``ude_rate`` is the rate of the averages behind UDE.
        """
    @staticmethod
    def from_preset(
        path: str | PathLike[str],
        *,
        demons: int | None = None,
        threads: int | None = None,
        sensor_policy: _SensorPolicy | str = "reject",
        trace_method: _TraceMethod | str = "auto",
        weight_store: _WeightStore | str = "f32",
        ude_rate: float = 0.01,
    ) -> Horde:
        """A horde of the demons of the preset file at ``path`` (the TOML format of
        the Rust crate's ``demons/*.toml``), scaled to ``demons`` demons if given
        (its expansion cycled with fresh draws)."""
    @staticmethod
    def from_toml(
        text: str,
        *,
        demons: int | None = None,
        threads: int | None = None,
        sensor_policy: _SensorPolicy | str = "reject",
        trace_method: _TraceMethod | str = "auto",
        weight_store: _WeightStore | str = "f32",
        ude_rate: float = 0.01,
        name: str = "<string>",
    ) -> Horde:
        """``from_preset`` for preset text; ``name`` stands for the file in error messages."""
    def start(self, observation: ArrayLike) -> None:
        """Begins an episode (or the stream) at ``observation``, without learning."""
    def step(self, observation: ArrayLike, terminal: bool = False) -> None:
        """Learns from the transition to ``observation``; ``terminal`` ends the
        episode there. Runs with the GIL released.

        A wrong length, a NaN or infinite reading (under the ``"reject"``
        policy) or a step before ``start`` raises, and nothing changes.
        """
    def step_after(
        self, action: int, probability: float, observation: ArrayLike, terminal: bool = False
    ) -> None:
        """``step`` after the agent took ``action`` with behaviour probability
        ``probability`` = mu(action | previous observation), in (0, 1]: what
        off-policy and control demons learn from."""
    def step_rows(
        self, observations: ArrayLike, *, predictions: bool = False, chunks: bool = True
    ) -> NDArray[np.float64] | None:
        """Steps once per row of the 2-D array ``observations``, with the GIL
        released: a recorded stream learned without a Python call per step,
        in chunks whose steps each block of demons takes in a row (the
        numbers of stepping row by row, fewer trips to memory). With
        ``predictions=True``, returns every demon's prediction after each row
        (rows x demons, float64); else None. ``chunks=False`` steps row by row
        instead (the same numbers; for timing the step itself). Stops at the
        first row refused (raising), having learned the rows before it. Not
        for hordes with custom cumulants."""
    def predictions(self, out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Every demon's prediction for the latest observation, indexed by demon
        id, as a new float64 array (or written into ``out``, a float64 array of
        one entry per demon, which is returned)."""
    def prediction(self, demon: int) -> float:
        """One demon's prediction for the latest observation."""
    def action_values(self, demon: int) -> NDArray[np.float64]:
        """A control demon's action values q(S, .) for the latest observation."""
    def weights(self, demon: int) -> NDArray[np.float64]:
        """A demon's weights, one per feature (batched demons: every learner but
        autostep, and not control demons)."""
    def diagnostics(self, demon: int) -> Diagnostics:
        """What a batched demon's recent TD errors say about its learning: UDE,
        the average and spread of its TD error, when it turned non-finite,
        and its RUPEE if it is monitored."""
    def ude(self) -> NDArray[np.float64]:
        """Every demon's UDE as one float64 array (NaN for unbatched demons)."""
    def nonfinite(self) -> NDArray[np.bool_]:
        """Which demons' TD errors turned NaN or infinite (they are frozen at
        their last finite weights until ``reset_demon``), as one bool array."""
    def rupee(self, demon: int) -> float:
        """RUPEE of a demon monitored with the ``rupee`` argument."""
    def reset_demon(self, demon: int) -> None:
        """Zeroes a batched demon's weights and diagnostics and lets a frozen demon learn again."""
    def make_resident(self) -> None:
        """Faults every page of the weights in, so that no later step pays the
        page fault of a first write to a page (2 MiB of columns): call it once
        before the steps whose time matters, as a reactive agent does. The
        numbers are unchanged. Runs with the GIL released."""
    def save(self, path: str | PathLike[str]) -> None:
        """Saves everything the horde has learned to ``path``, atomically, in the
        checkpoint format of the Rust crate. Runs with the GIL released."""
    def load(self, path: str | PathLike[str]) -> None:
        """Replaces what the horde has learned with the checkpoint at ``path``,
        made by a horde of the same shape. A corrupt, truncated or foreign
        file raises ``CheckpointError`` and leaves the horde as it was; a
        missing one raises ``FileNotFoundError``. Runs with the GIL released."""
    def names(self) -> list[str]:
        """Every demon's name, in id order."""
    def name(self, demon: int) -> str:
        """One demon's name."""
    def groups(self) -> list[dict[str, Any]]:
        """The trace-sharing groups of batched demons, in order of their first
        demon: learner, constant gamma and lambda, demons, trace entries now,
        and how the trace is held."""
    def active(self) -> NDArray[np.uint32]:
        """The active features of the latest observation, sorted, as uint32."""
    @property
    def busy(self) -> bool:
        """Whether another thread is using the horde at this instant (a step, a
        checkpoint): a read now would wait for it. Never waits itself."""
    @property
    def sensors(self) -> int:
        """Sensor readings an observation has."""
    @property
    def features(self) -> int:
        """Length of the shared feature vector."""
    @property
    def steps(self) -> int:
        """Learning steps taken."""
    @property
    def skipped_observations(self) -> int:
        """Observations skipped for a NaN or infinite reading (``sensor_policy="skip"``)."""
    @property
    def sensor_policy(self) -> _SensorPolicy:
        """``"reject"`` or ``"skip"``."""
    @property
    def custom_cumulants(self) -> int:
        """Demons whose cumulant is ``Cumulant.custom()``: the length of the
        array ``custom_cumulant`` must return."""
    @property
    def last_coding_ns(self) -> int:
        """Nanoseconds the latest step spent checking and coding the observation."""
    def __len__(self) -> int: ...

_Task: TypeAlias = Literal["emergency_stop", "impact_prevention", "hallway"]

@final
class WallClockTask:
    """One of the wall-clock tasks: ``"emergency_stop"``, ``"impact_prevention"`` or
    ``"hallway"``, with parameters ``params`` (the defaults where not given).

    ``observe`` and ``act`` read the clock at the instant of the call; nothing
    waits for the agent. Every call is short and safe from any thread.
    """

    def __new__(cls, task: _Task | str, params: dict[str, Any] | None = None) -> WallClockTask: ...
    def reset(self) -> None:
        """Ends the current episode (if it has not ended) and begins a new one now."""
    def observe(self) -> tuple[NDArray[np.float64], float, bool, bool, float, int]:
        """The state now: ``(sensors, reward, terminated, truncated, time, control_state)``,
        with the reward accrued since the previous observation and the time
        of the reading in seconds."""
    def act(self, action: int) -> float:
        """Applies ``action`` now; returns the instant it arrived, in seconds."""
    def now(self) -> float:
        """The time now on the task's clock, in seconds."""
    def log(self) -> dict[str, Any]:
        """The current (or just ended) episode's record: onset, first
        observation of the stimulus, response, end and its reason (seconds),
        reward, counts, and the reaction time split at the observation (us)."""
    @property
    def task(self) -> _Task:
        """The task's name."""
    @property
    def params(self) -> dict[str, Any]:
        """The parameters, defaults filled in."""
    @property
    def sensor_names(self) -> list[str]:
        """Names of the sensors, in order."""
    @property
    def actions(self) -> int:
        """Number of actions."""

@final
class SyncStopTask:
    """The emergency stop in discrete time: it waits for the agent, and
    ``step`` advances simulated time by one step (10 ms by default)."""

    def __new__(cls, params: dict[str, Any] | None = None) -> SyncStopTask: ...
    def reset(self) -> NDArray[np.float64]:
        """Begins an episode and returns its first observation."""
    def step(self, action: int) -> tuple[NDArray[np.float64], float, bool, bool]:
        """Applies ``action`` for one step: ``(observation, reward, terminated, truncated)``."""
    @property
    def params(self) -> dict[str, Any]:
        """The parameters, defaults filled in."""
    @property
    def sensor_names(self) -> list[str]:
        """Names of the sensors, in order."""

def drifting_sensors(sensors: int, steps: int, seed: int = 1) -> NDArray[np.float64]:
    """``steps`` successive readings of ``sensors`` sensors drifting in [0, 1] like
    the nexting workload's (independent Gaussian steps of sd 0.02, reflected),
    one observation a row: the first row is the initial readings (all 0.5),
    each next one a step of the drift. The same ``seed`` gives the same stream."""
