"""``ephe.ray.optimize``: the library's generation loop with a Ray actor pool as objective.

The loop is :func:`ephe.optimize` (the Rust runner) with a batched objective that hands the
candidates to an :class:`ActorPool`: so the seeds, the retries of invalid episodes and the
stopping rules are those of ``ephe drive`` and ``ephe.optimize``. This module adds the
checkpoint of what the state file does not hold (the observation normaliser, the curve
rows), the evaluation of the mean policy, and the progress line.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .._ephe import EpheError
from .._loop import OptimizeResult
from .._loop import optimize as _optimize
from .._optimizers import Optimizer, Report
from ._output import atomic_write
from ._pool import ActorPool, Factory, Outcome

#: The generation whose episode seeds evaluate the mean policy (no run reaches it), so
#: that every generation's mean is evaluated on the same episodes.
EVAL_GENERATION = 2**40


#: For the tests of resuming: with this variable set to G, the driver kills itself (SIGKILL)
#: at the worst moment of generation G's checkpoint, the sidecar written, the state not.
KILL_ENV = "EPHE_RAY_TEST_KILL_AT_CHECKPOINT"


class _Abort(BaseException):
    """Carries an error of the pool through the runner, which would otherwise take an
    ``Exception`` from the objective for an invalid episode."""

    def __init__(self, error: BaseException) -> None:
        super().__init__(str(error))
        self.error = error


@dataclass
class RayResult(OptimizeResult):
    """What :func:`optimize` did: an :class:`ephe.OptimizeResult` and more.

    Attributes:
        rows: one dict per generation of the run so far (resumed ones included):
            ``iteration`` (from 1), ``mean_return``, ``max_return``, ``min_return``,
            ``eval_return`` (the mean policy's mean return on the evaluation episodes, NaN
            without them), ``mean_std`` (None for FD), ``episodes`` (evaluations so far,
            invalid ones included, evaluations of the mean not).
        restarts: actors replaced during the run (deaths and timeouts).
        seconds: wall time of this call.
    """

    rows: list[dict[str, Any]] = field(default_factory=list)
    restarts: int = 0
    seconds: float = 0.0


class _Progress:
    """One line on stderr: generation, episodes done in it and in the run."""

    def __init__(self, enabled: bool, total: int | None, population: int) -> None:
        self.enabled = enabled
        self.total = total
        self.population = population
        self.start = time.monotonic()
        self.generation = 0
        self.in_generation = 0
        self.episodes = 0
        self.best = -math.inf
        self.restarts = 0

    def episode(self) -> None:
        self.in_generation += 1
        self.episodes += 1
        self.draw()

    def told(self, generation: int, report: Report, restarts: int) -> None:
        self.generation = generation
        self.in_generation = 0
        self.best = max(self.best, report.max_return)
        self.restarts = restarts
        self.draw()

    def draw(self) -> None:
        if not self.enabled:
            return
        total = "?" if self.total is None else self.total
        sys.stderr.write(
            f"\rgeneration {self.generation}/{total}  episodes {self.in_generation}/"
            f"{self.population} (run {self.episodes})  best {self.best:.6g}  restarts "
            f"{self.restarts}  {time.monotonic() - self.start:.1f} s "
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


class _Objective:
    """The batched objective the runner calls: the pool, with invalid reasons kept."""

    def __init__(self, pool: ActorPool, bar: _Progress) -> None:
        self.pool = pool
        self.bar = bar
        self.outcomes: list[Outcome] = []
        self.reasons: dict[int, str] = {}

    def __call__(self, params: np.ndarray, seeds: np.ndarray) -> list[float | None]:
        try:
            outs = self.pool.evaluate(params, seeds, on_result=lambda _k: self.bar.episode())
        except Exception as e:
            raise _Abort(e) from e
        self.outcomes.extend(outs)
        for s, o in zip(seeds, outs):
            if o.value is None:
                self.reasons[int(s)] = o.reason
        return [o.value for o in outs]

    def end_generation(self) -> None:
        self.pool.merge(self.outcomes)
        self.outcomes = []
        self.pool.end_generation()


def sidecar_path(checkpoint: str | os.PathLike[str]) -> Path:
    """Where :func:`optimize` keeps what the state file does not hold: ``<state>.ray.json``."""
    return Path(os.fspath(checkpoint) + ".ray.json")


def _read_sidecar(checkpoint: str | os.PathLike[str], generation: int) -> tuple[list, Any]:
    """The rows and normaliser of ``generation`` from the sidecar (none for a new run)."""
    path = sidecar_path(checkpoint)
    if not path.exists():
        if generation > 0:
            raise EpheError(
                f"the state file {os.fspath(checkpoint)} is at generation {generation} but "
                f"{path} is missing; ephe.ray.optimize needs both to resume"
            )
        return [], None
    data = json.loads(path.read_text(encoding="utf-8"))
    rows = data["rows"]
    norms = data.get("normalizer", {})
    if len(rows) < generation or (norms and str(generation) not in norms):
        raise EpheError(
            f"{path} holds generations up to {len(rows)}, not the state file's {generation}; "
            "they come from different runs: remove both to start over"
        )
    return rows[:generation], norms.get(str(generation))


def _mean_std(report: Report) -> float | None:
    return None if report.std is None else float(np.mean(report.std))


def optimize(
    make: Factory | ActorPool,
    optimizer: Optimizer,
    *,
    generations: int | None = 100,
    actors: int | None = None,
    timeout: float | None = None,
    on_timeout: str = "restart",
    max_restarts: int | None = None,
    chunk: int = 1,
    max_invalid: int = 3,
    checkpoint: str | os.PathLike[str] | None = None,
    eval_episodes: int = 0,
    callback: Callable[[Report, Optimizer], bool | None] | None = None,
    progress: bool | None = None,
    **stop: Any,
) -> RayResult:
    """Runs ``optimizer`` with its episodes evaluated on Ray actors.

    The loop is :func:`ephe.optimize` with ``batch=True``: candidate ``i`` of generation
    ``g`` is evaluated with the seed ``optimizer.episode_seed(i, attempt, g)``; an invalid
    episode (the evaluator raised, returned None, NaN or an infinity, or timed out with
    ``on_timeout="invalid"``) is evaluated again with the next attempt's seed and never
    told, at most ``max_invalid`` times. A dead or hung actor is replaced and its episode
    rerun with the same seed (see :class:`ActorPool`). So the results are the same for any
    number of actors, and the same as the evaluator's in-process (tested).

    With ``checkpoint``, the state file is written after every generation (atomically,
    :meth:`Optimizer.save`), after ``<checkpoint>.ray.json`` (the normaliser of the last
    two generations and the curve rows). To resume after the driver was killed, load the
    state (``ephe.load(checkpoint)``) and call again with the same ``checkpoint``: the run
    ends with the state an uninterrupted run ends with.

    Args:
        make: the evaluator factory (see :class:`ActorPool`), or a pool to use (it is not
            closed at the end).
        optimizer: the optimizer, updated in place.
        generations: the most generations in this call (None: no limit).
        actors: actors of a new pool (default: one per CPU of the cluster).
        timeout: seconds an episode may take (None: no limit).
        on_timeout: "restart" (same seed, as ``ephe drive``) or "invalid" (next seed).
        max_restarts: actor replacements allowed (default 3 per actor).
        chunk: episodes per Ray task of a new pool (see :class:`ActorPool`).
        max_invalid: re-evaluations of an invalid candidate before :class:`EpheError`.
        checkpoint: the state file to write after each generation and to resume from.
        eval_episodes: after each generation, evaluate the new mean on this many episodes
            (the same seeds every generation, their observations not recorded) for the rows'
            ``eval_return``.
        callback: ``callback(report, optimizer)`` after each generation and its checkpoint;
            returning True stops the run.
        progress: the progress line on stderr; None shows it when stderr is a terminal.
        **stop: the other stopping rules of :func:`ephe.optimize` (``target``,
            ``max_episodes``, ``max_time``, ``min_std``, ``patience``, ``tol_fun``,
            ``tol_x``, ``max_condition``).

    Returns:
        A :class:`RayResult`.

    Raises:
        EpheError: a candidate invalid more than ``max_invalid`` times (with the
            evaluator's last error), or any error of :func:`ephe.optimize`.
        PoolError: the factory failed, or more than ``max_restarts`` replacements.
    """
    start = time.monotonic()
    own = not isinstance(make, ActorPool)
    pool = ActorPool(make, actors, timeout=timeout, on_timeout=on_timeout,
                     max_restarts=max_restarts, chunk=chunk) if own else make  # fmt: skip
    assert isinstance(pool, ActorPool)
    try:
        rows: list[dict[str, Any]] = []
        if checkpoint is not None:
            rows, norm = _read_sidecar(checkpoint, optimizer.generation)
            pool.load_normalizer(norm)
        elif optimizer.generation == 0:
            pool.load_normalizer(None)  # a new run on a used pool: the initial statistics
        norms: dict[str, Any] = {}
        episodes = rows[-1]["episodes"] if rows else 0
        eval_seeds = [
            optimizer.episode_seed(k, 0, EVAL_GENERATION) for k in range(int(eval_episodes))
        ]

        def save() -> None:
            if checkpoint is None:
                return
            g = optimizer.generation
            norms[str(g)] = pool.normalizer_state()
            for key in [k for k in norms if int(k) < g - 1]:
                del norms[key]
            body = {"format": 1, "rows": rows, "normalizer": norms}
            atomic_write(sidecar_path(checkpoint), json.dumps(body) + "\n")
            if os.environ.get(KILL_ENV) == str(g):
                os.kill(os.getpid(), signal.SIGKILL)  # the tests' driver crash, see KILL_ENV
            optimizer.save(checkpoint)

        show = sys.stderr.isatty() if progress is None else bool(progress)
        total = None if generations is None else optimizer.generation + generations
        bar = _Progress(show, total, optimizer.population)
        bar.generation = optimizer.generation
        objective = _Objective(pool, bar)
        before = {"episodes": pool.episodes}

        def after(report: Report, opt: Optimizer) -> bool | None:
            nonlocal episodes
            episodes += pool.episodes - before["episodes"]
            eval_return = math.nan
            if eval_seeds:
                mean = np.tile(opt.mean, (len(eval_seeds), 1))
                outs = pool.evaluate(mean, eval_seeds, record=False)
                values = [o.value for o in outs if o.value is not None]
                eval_return = float(np.mean(values)) if values else math.nan
            before["episodes"] = pool.episodes
            rows.append(
                {
                    "iteration": report.generation + 1,
                    "mean_return": report.mean_return,
                    "max_return": report.max_return,
                    "min_return": report.min_return,
                    "eval_return": eval_return,
                    "mean_std": _mean_std(report),
                    "episodes": episodes,
                }
            )
            save()
            bar.told(opt.generation, report, pool.restarts)
            return None if callback is None else callback(report, opt)

        save()
        restarts0 = pool.restarts
        try:
            # ephe.optimize counts the whole run's generations (the state's progress);
            # this loop's `generations` counts this call's.
            done = (optimizer.progress or {}).get("generations", 0)
            out = _optimize(
                objective,
                optimizer,
                generations=None if generations is None else done + generations,
                batch=True,
                max_invalid=max_invalid,
                callback=after,
                progress=False,
                **stop,
            )
        except _Abort as a:
            raise a.error from None
        except EpheError as e:
            raise _explained(e, optimizer, objective.reasons) from None
        finally:
            bar.close()
        return RayResult(
            **{f: getattr(out, f) for f in OptimizeResult.__dataclass_fields__},
            rows=rows,
            restarts=pool.restarts - restarts0,
            seconds=time.monotonic() - start,
        )
    finally:
        if own:
            pool.close()


def _explained(e: EpheError, opt: Optimizer, reasons: dict[int, str]) -> EpheError:
    """The runner's "invalid N times" error with the evaluator's last reason."""
    m = re.search(r"candidate (\d+) of generation (\d+) was invalid (\d+)", str(e))
    if not m:
        return e
    i, g, n = (int(x) for x in m.groups())
    reason = reasons.get(opt.episode_seed(i, n - 1, g))
    if reason is None:
        return e
    return EpheError(f"{e} (the evaluator: {reason})")
