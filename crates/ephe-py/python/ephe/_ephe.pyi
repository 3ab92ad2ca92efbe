"""Type stub of the native module ``ephe._ephe`` (Rust, PyO3). Use the ``ephe`` package."""

import os
from pathlib import Path
from typing import Any, Callable

import numpy as np
import numpy.typing as npt

from ephe._optimizers import Report

__version__: str

def methods() -> list[dict[str, Any]]:
    """The registry of methods (``ephe::methods``): name, class, summary, arguments, settings."""

class EpheError(ValueError):
    """An invalid setting, input or state; the message is the Rust library's."""

class SettingError(EpheError):
    """A setting out of its range or missing; ``key`` names it where known."""

    key: str | None
    index: int
    value: float

class TellError(EpheError):
    """A tell the optimizer cannot take; the optimizer is unchanged."""

    generation: int | None
    index: int | None
    value: float | None

class UpdateError(EpheError):
    """An update that diverged or overflowed; the optimizer is unchanged."""

    method: str

class InvalidEpisode(EpheError):
    """A candidate's episode was invalid on every attempt."""

    candidate: int
    generation: int
    attempts: int
    reason: str

class StateInUse(EpheError):
    """Another process holds the state file's lock."""

    path: str
    pid: int | None

class StateError(EpheError):
    """Not a state file, an inconsistent state, or a file that failed; ``kind`` is the
    operating system's kind of error (Rust's ``io::ErrorKind`` name: ``"NotFound"``,
    ``"PermissionDenied"``, ...) when an I/O call failed, else None."""

    kind: str | None

class State:
    """The CLI's run state (``ephe::state::State``) with ask/tell on numpy arrays."""

    def __init__(self, settings: dict[str, Any], episode_seed: int = 0) -> None: ...
    @staticmethod
    def from_json(text: str) -> State: ...
    def to_json(self) -> str: ...
    @staticmethod
    def load(path: str | os.PathLike[str]) -> State: ...
    @staticmethod
    def open(path: str | os.PathLike[str], wait: bool = False) -> State: ...
    def release(self) -> None: ...
    @property
    def locked(self) -> bool: ...
    @property
    def path(self) -> Path | None: ...
    def save(self, path: str | os.PathLike[str] | None = None, overwrite: bool = False) -> None: ...
    def ask(self) -> npt.NDArray[np.float64]: ...
    def seeds(self) -> npt.NDArray[np.uint64] | None: ...
    def ask_output(self) -> dict[str, Any]: ...
    def tell(self, returns: npt.NDArray[np.float64]) -> Report: ...
    def episode_seed(self, generation: int, id: int, attempt: int) -> int: ...
    def copy(self) -> State: ...
    def status(self) -> dict[str, Any]: ...
    def __eq__(self, other: object) -> bool: ...
    @property
    def method(self) -> str: ...
    @property
    def config(self) -> dict[str, Any]: ...
    @property
    def root_seed(self) -> int: ...
    @property
    def generation(self) -> int: ...
    @property
    def population(self) -> int: ...
    @property
    def dim(self) -> int: ...
    @property
    def pending(self) -> bool: ...
    @property
    def mean(self) -> npt.NDArray[np.float64]: ...
    @property
    def std(self) -> npt.NDArray[np.float64] | None: ...
    @property
    def last_report(self) -> Report | None: ...
    @property
    def best(self) -> dict[str, Any] | None: ...
    @property
    def progress(self) -> dict[str, Any] | None: ...
    @property
    def objective(self) -> Any: ...

class Task:
    """One of the paper's tasks (``ephe_envs::Task``)."""

    def __init__(self, name: str) -> None: ...
    @property
    def name(self) -> str: ...
    @property
    def dim(self) -> int: ...
    @property
    def param_names(self) -> list[str]: ...
    @property
    def state_names(self) -> list[str]: ...
    @property
    def batch_lanes(self) -> int: ...
    @property
    def parameter_box(
        self,
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]] | None: ...
    @property
    def protocol_json(self) -> str: ...
    def evaluate(
        self, params: npt.NDArray[np.float64], protocol_json: str | None = None
    ) -> dict[str, Any]: ...
    def episodes(
        self, params: npt.NDArray[np.float64], seeds: npt.NDArray[np.uint64]
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.bool_]]: ...
    def episode(self, params: npt.NDArray[np.float64], seed: int) -> dict[str, Any]: ...
    def simulate(self, params: npt.NDArray[np.float64], seed: int) -> dict[str, Any]: ...

def run(
    state: State,
    objective: Any,
    *,
    batch: bool = False,
    max_generations: int | None = None,
    max_episodes: int | None = None,
    target_return: float | None = None,
    max_time: float | None = None,
    min_std: float | None = None,
    patience: int | None = None,
    tol_fun: float | None = None,
    tol_x: float | None = None,
    max_condition: float | None = None,
    max_invalid: int = 3,
    checkpoint: str | None = None,
    callback: Callable[[Report], bool] | None = None,
    resume: bool = True,
    log: str | None = None,
    end_generation: Callable[[], Any] | None = None,
    state_dict: Callable[[], Any] | None = None,
    load_state_dict: Callable[[Any], Any] | None = None,
) -> dict[str, Any]:
    """The loop of ``ephe.optimize``: the Rust ``ephe::runner::Runner`` on ``state``.

    Returns ``{"reports", "stop", "message", "episodes", "invalid"}``, ``reports`` a list
    of :class:`ephe.Report`.
    """

def write_results(
    out: str | os.PathLike[str],
    spec: dict[str, Any],
    config: dict[str, Any],
    runs: list[dict[str, Any]],
    seconds: float,
) -> None:
    """The results directory of ``ephe run`` (the crate ``ephe-report``); use
    ``ephe.results.write_results``.

    ``spec``: the fields of ``ephe_report::ResultsSpec`` but ``config_toml`` (``config`` is
    rendered as TOML); ``runs``: dicts of ``RunRecord``'s fields.
    """

def _bench_ask_tell(method: str, dim: int, iterations: int) -> float: ...
def _bench_episodes(
    task: Task,
    params: npt.NDArray[np.float64],
    seeds: npt.NDArray[np.uint64],
    repeats: int,
) -> float: ...
