"""The EPHE paper's three tasks, from numpy: the Rust simulators of ``ephe-envs``.

- :data:`pendulum`: swing-up with limited torque, a 16x16 RBF policy (256 parameters).
- :data:`cartpole`: cart-pole balancing, a linear policy (4 gains).
- :data:`robot`: the two-wheeled smartphone robot, a switching controller (7 parameters).

Each :class:`Task` runs the evaluation protocol of ``ephe evaluate`` (:meth:`Task.evaluate`),
training episodes from a seed, one at a time (:meth:`Task.episode`) or many at once on the
batched SIMD path with the GIL released and rayon inside (:meth:`Task.episodes`, the fast
one: use it for a whole generation), and a recorded episode with its trajectory as arrays
(:meth:`Task.simulate`). Rayon uses every core; set ``RAYON_NUM_THREADS`` before the first
call to use fewer. The constants are TASKS.md's (the defaults of the Rust configs).

Example::

    import numpy as np
    from ephe import tasks

    gains = np.array([10.0, 11.1, 66.3, 17.2])            # an LQR gain
    tasks.cartpole.evaluate(gains).mean                    # about 991
    returns = tasks.cartpole.episodes(np.tile(gains, (32, 1)), np.arange(32))
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import _ephe
from ._convert import float_matrix, float_vector, seed_vector
from ._ephe import EpheError


@dataclass(frozen=True)
class Evaluation:
    """The outcome of a task's evaluation protocol (what ``ephe evaluate`` prints).

    Attributes:
        task: the task's name.
        returns: the return of each evaluation episode (10 in each task's own protocol).
        mean: their mean.
        successes: how many episodes succeeded by the task's rule.
        success: at least the protocol's ``success_min`` succeeded (9 of the 10).
    """

    task: str
    returns: np.ndarray
    mean: float
    successes: int
    success: bool


@dataclass(frozen=True)
class ProtocolEpisode:
    """One episode of an evaluation :class:`Protocol`.

    Attributes:
        seed: the episode's seed: its noise, and its start when ``start`` is None.
        start: the true start state (one value per name in :attr:`Task.state_names`), or
            None to draw it from ``seed`` as a training episode does.
    """

    seed: int
    start: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Protocol:
    """A deterministic evaluation protocol as a value (``ephe_envs::task::Protocol``).

    :attr:`Task.protocol` is the task's own (TASKS.md); pass another to
    :meth:`Task.evaluate`: more episodes, other starts, the noise off.

    Attributes:
        episodes: the episodes, in order.
        success_min: episodes that must succeed for the evaluation to be a success.
        quiet: run with the task's noise off (the cart-pole's dynamics noise, the robot's
            observation noise; the pendulum has none).
    """

    episodes: tuple[ProtocolEpisode, ...]
    success_min: int
    quiet: bool = False

    def __post_init__(self) -> None:
        # A list given for the episodes is kept as a tuple: hashable, and equal to its round
        # trip through JSON.
        object.__setattr__(self, "episodes", tuple(self.episodes))

    def to_json(self) -> str:
        """The protocol as the JSON that the Rust ``Protocol`` reads.

        Raises:
            EpheError: a start value that is not finite.
        """
        episodes = []
        for k, e in enumerate(self.episodes):
            start = None if e.start is None else [float(v) for v in e.start]
            if start is not None and not all(math.isfinite(v) for v in start):
                raise EpheError(
                    f"evaluation protocol: episode {k}'s start {start} holds a value that is "
                    "not finite; every value must be finite"
                )
            episodes.append({"seed": int(e.seed), "start": start})
        return json.dumps(
            {"episodes": episodes, "quiet": bool(self.quiet), "success_min": int(self.success_min)}
        )

    @classmethod
    def from_json(cls, text: str) -> Protocol:
        """A protocol from the JSON of :meth:`to_json` (or of the Rust ``Protocol``)."""
        d = json.loads(text)
        episodes = tuple(
            ProtocolEpisode(
                seed=int(e["seed"]),
                start=None if e.get("start") is None else tuple(float(v) for v in e["start"]),
            )
            for e in d["episodes"]
        )
        quiet = bool(d.get("quiet", False))
        return cls(episodes=episodes, success_min=int(d["success_min"]), quiet=quiet)


@dataclass(frozen=True)
class Episode:
    """The outcome of one episode.

    Attributes:
        ret: the return, the sum of the rewards.
        steps: the steps taken.
        end: "terminated" (the task's termination rule fired) or "truncated" (step limit).
        success: success by the task's rule.
    """

    ret: float
    steps: int
    end: str
    success: bool


@dataclass(frozen=True)
class Episodes:
    """Many episodes' outcomes, one entry per episode.

    Attributes:
        returns: float64 returns.
        steps: int64 steps taken.
        success: bool successes by the task's rule.
    """

    returns: np.ndarray
    steps: np.ndarray
    success: np.ndarray


@dataclass(frozen=True)
class Simulation:
    """One recorded episode.

    Attributes:
        ret: the return.
        steps: the steps taken (T).
        end: "terminated" or "truncated".
        success: success by the task's rule.
        states: (T, S) true state before each step (columns: :attr:`Task.state_names`).
        observations: (T, O) what the controller saw at each step.
        actions: (T,) the action applied (after the policy's saturation).
        rewards: (T,) the reward of each step.
        modes: (T,) uint8 controller mode (robot: 0 stabilizer, 1 CPG; else 0).
        final_state: (S,) the state after the last step.
    """

    ret: float
    steps: int
    end: str
    success: bool
    states: np.ndarray
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    modes: np.ndarray
    final_state: np.ndarray


class Task:
    """One of the paper's tasks with its policy and horizon, as a black box: parameters and
    an episode seed in, a return out."""

    def __init__(self, name: str) -> None:
        """The task ``name``: "pendulum", "cartpole" or "robot" (TASKS.md's constants).

        Raises:
            EpheError: an unknown name.
        """
        self._task = _ephe.Task(name)

    @property
    def name(self) -> str:
        """The task's name."""
        return self._task.name

    @property
    def dim(self) -> int:
        """The number of policy parameters."""
        return self._task.dim

    @property
    def param_names(self) -> list[str]:
        """The policy parameters' names, in order (pendulum: ``w_i_j``, flat index 16 i + j)."""
        return self._task.param_names

    @property
    def state_names(self) -> list[str]:
        """The state components' names, in order (the columns of :attr:`Simulation.states`)."""
        return self._task.state_names

    @property
    def batch_lanes(self) -> int:
        """Episodes that one SIMD chunk of :meth:`episodes` steps together."""
        return self._task.batch_lanes

    @property
    def parameter_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(lo, hi) of the box the initial parameters are drawn from (robot), or None."""
        return self._task.parameter_box

    @property
    def protocol(self) -> Protocol:
        """The task's own evaluation protocol (TASKS.md), the one :meth:`evaluate` runs."""
        return Protocol.from_json(self._task.protocol_json)

    def evaluate(self, params: Any, protocol: Protocol | None = None) -> Evaluation:
        """A deterministic evaluation: the task's own protocol, bit for bit ``ephe
        evaluate``, or ``protocol``.

        Args:
            params: one parameter vector of length :attr:`dim`.
            protocol: another protocol (see :class:`Protocol`); None for :attr:`protocol`.

        Raises:
            EpheError: wrong parameters, or a protocol the task cannot run (no episodes,
                ``success_min`` above their number, a start of the wrong length or not
                finite).
        """
        text = None if protocol is None else protocol.to_json()
        d = self._task.evaluate(float_vector(params, "params"), text)
        return Evaluation(
            task=d["task"],
            returns=d["returns"],
            mean=d["mean"],
            successes=d["successes"],
            success=d["success"],
        )

    def episode(self, params: Any, seed: int = 0) -> Episode:
        """One training episode on the scalar (reference) path.

        Args:
            params: one parameter vector of length :attr:`dim`.
            seed: the episode seed: every random draw (start state, noise) comes from it.
        """
        d = self._task.episode(float_vector(params, "params"), _one_seed(seed))
        return Episode(ret=d["return"], steps=d["steps"], end=d["end"], success=d["success"])

    def episodes(self, params_batch: Any, seeds: Any, *, details: bool = False) -> Any:
        """Many training episodes on the batched SIMD path, in parallel, GIL released.

        Each episode is bit for bit :meth:`episode` with the same parameters and seed.

        Args:
            params_batch: (M, dim) array-like, one parameter vector per row.
            seeds: M episode seeds (integers in 0..2**64), one per row.
            details: also return the steps and successes.

        Returns:
            The (M,) float64 array of returns, or with ``details`` an :class:`Episodes`.
        """
        params = float_matrix(params_batch, "params_batch")
        s = seed_vector(seeds)
        if params.shape[0] != s.shape[0]:
            raise EpheError(
                f"{params.shape[0]} parameter vectors but {s.shape[0]} seeds; "
                "give one seed per row of params_batch"
            )
        returns, steps, success = self._task.episodes(params, s)
        if details:
            return Episodes(returns=returns, steps=steps, success=success)
        return returns

    def simulate(self, params: Any, seed: int = 0) -> Simulation:
        """One recorded episode (what ``ephe simulate`` plots), its trajectory as arrays.

        Args:
            params: one parameter vector of length :attr:`dim`.
            seed: the episode seed (start state and noise).
        """
        d = self._task.simulate(float_vector(params, "params"), _one_seed(seed))
        d["ret"] = d.pop("return")
        return Simulation(**d)

    def __repr__(self) -> str:
        return f"ephe.tasks.Task({self.name!r}, dim={self.dim})"


def _one_seed(seed: Any) -> int:
    """Checks one episode seed."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise EpheError(f"the seed must be an integer in 0..2**64, got {seed!r}")
    if not 0 <= int(seed) < 2**64:
        raise EpheError(f"the seed must lie in 0..2**64, got {seed}")
    return int(seed)


#: The task names.
names: tuple[str, ...] = ("pendulum", "cartpole", "robot")

#: Pendulum swing-up, 16x16 RBF policy (256 parameters).
pendulum: Task = Task("pendulum")
#: Cart-pole balancing, linear policy (4 parameters).
cartpole: Task = Task("cartpole")
#: The smartphone robot, switching controller (7 parameters).
robot: Task = Task("robot")


def get(name: str) -> Task:
    """The task named ``name`` ("pendulum", "cartpole" or "robot").

    Args:
        name: the task's name, as ``ephe evaluate --task`` takes it.
    """
    return Task(name)


__all__ = [
    "Episode",
    "Episodes",
    "Evaluation",
    "Protocol",
    "ProtocolEpisode",
    "Simulation",
    "Task",
    "cartpole",
    "get",
    "names",
    "pendulum",
    "robot",
]
