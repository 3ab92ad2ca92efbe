"""``ephe.ray.optimize``: the library's generation loop with a Ray actor pool as objective.

The loop is :func:`ephe.optimize` (the Rust runner) with a batched objective that hands the
candidates to an :class:`ActorPool`: so the seeds, the retries of invalid episodes, the
stopping rules, the evaluation of the mean and the checkpoint (the state file, with the
pool's observation normaliser in its ``objective`` section) are those of ``ephe drive`` and
``ephe.optimize``. This module adds the pool, the curve rows and the progress line.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .._ephe import EpheError, InvalidEpisode
from .._loop import OptimizeResult
from .._loop import optimize as _optimize
from .._optimizers import Optimizer, Report
from .._plot import curve
from ._pool import ActorPool, Factory, Outcome

#: The generation whose episode seeds evaluate the mean policy (no run reaches it), so
#: that every generation's mean is evaluated on the same episodes
#: (``ephe::seed::EVALUATION_GENERATION``).
EVAL_GENERATION = 2**40


#: For the tests of resuming: with this variable set to G, the driver kills itself (SIGKILL)
#: at the worst moment of generation G's checkpoint: its log line written, the state not.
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
        rows: one dict per generation: ``iteration`` (from 1), ``mean_return``,
            ``max_return``, ``min_return``, ``eval_return`` (the mean policy's mean return
            on the evaluation episodes, NaN where it was not evaluated), ``mean_std`` (None
            for FD), ``episodes`` (training episodes so far, invalid ones included,
            evaluations of the mean not). With a ``log`` they are the whole run's, read
            from it (resumed generations included); without, this call's.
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
    """The batched objective the runner calls: the pool, with invalid reasons kept; the
    pool's normaliser is its state (``state_dict``), and the mean is evaluated on it with
    the normaliser frozen (``evaluate_policy``)."""

    def __init__(self, pool: ActorPool, bar: _Progress, kill_at: int | None) -> None:
        self.pool = pool
        self.bar = bar
        self.outcomes: list[Outcome] = []
        self.reasons: dict[int, str] = {}
        self.kill_at = kill_at
        self.told = 0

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
        self.told += 1

    def evaluate_policy(self, mean: np.ndarray, seeds: np.ndarray) -> list[float | None]:
        try:
            outs = self.pool.evaluate(
                np.tile(mean, (len(seeds), 1)), [int(s) for s in seeds], record=False
            )
        except Exception as e:
            raise _Abort(e) from e
        return [o.value for o in outs]

    def state_dict(self) -> dict[str, Any] | None:
        # Called after the generation's log line, before its checkpoint: the tests' crash.
        if self.kill_at is not None and self.told == self.kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
        # A pool without a normaliser has no state (no objective section, as in process).
        norm = self.pool.normalizer_state()
        return None if norm is None else {"normalizer": norm}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        if not isinstance(d, dict) or "normalizer" not in d:
            raise EpheError(
                "the state's objective section is not an ephe.ray pool's ({'normalizer': "
                "...}); was it written by another kind of objective?"
            )
        self.pool.load_normalizer(d["normalizer"])


def _mean_std(std: Any) -> float | None:
    return None if std is None else float(np.mean(std))


def rows_from_log(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The curve rows (see :attr:`RayResult.rows`) of a JSON-lines log of
    :func:`ephe.optimize`."""
    return curve(path).rows()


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
    log: str | os.PathLike[str] | None = None,
    eval_episodes: int = 0,
    eval_every: int = 1,
    callback: Callable[[Report, Optimizer], bool | None] | None = None,
    progress: bool | None = None,
    **stop: Any,
) -> RayResult:
    """Runs ``optimizer`` with its episodes evaluated on Ray actors.

    The loop is :func:`ephe.optimize` with ``batch=True``: candidate ``i`` of generation
    ``g`` is evaluated with the seed ``optimizer.episode_seed(i, attempt=attempt,
    generation=g)``; an invalid episode (the evaluator raised, returned None, NaN or an
    infinity, or timed out with ``on_timeout="invalid"``) is evaluated again with the next
    attempt's seed and never told, at most ``max_invalid`` times. A dead or hung actor is
    replaced and its episode rerun with the same seed (see :class:`ActorPool`). So the
    results are the same for any number of actors, and the same as the evaluator's
    in-process (tested).

    With ``checkpoint``, the state file is written after every generation (atomically, as
    :func:`ephe.optimize` writes it: the pool's observation normaliser in its ``objective``
    section). To resume after the driver was killed, load the state
    (``ephe.load(checkpoint)``) and call again with the same ``checkpoint`` (and ``log``):
    the run ends with the state and log an uninterrupted run ends with.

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
        log: the run's JSON-lines log (as :func:`ephe.optimize`'s); the rows are read from
            it, so a resumed run's rows are the whole run's.
        eval_episodes: evaluate the mean on this many episodes (the same seeds every time,
            the normaliser frozen, not counted in any budget) for the rows'
            ``eval_return`` (0: never).
        eval_every: ... after every ``eval_every``-th generation.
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
        if optimizer.generation == 0:
            pool.load_normalizer(None)  # a new run on a used pool: the initial statistics
        show = sys.stderr.isatty() if progress is None else bool(progress)
        total = None if generations is None else optimizer.generation + generations
        bar = _Progress(show, total, optimizer.population)
        bar.generation = optimizer.generation
        kill = os.environ.get(KILL_ENV)
        objective = _Objective(
            pool, bar, None if kill is None else int(kill) - optimizer.generation
        )

        rows: list[dict[str, Any]] = []

        def after(report: Report, opt: Optimizer) -> bool | None:
            run = opt.progress or {}
            last = (run.get("evaluations") or [None])[-1]
            mean = None
            if last is not None and last["generation"] == run["generations"]:
                mean = last["mean_return"]
            rows.append(
                {
                    "iteration": report.generation + 1,
                    "mean_return": report.mean_return,
                    "max_return": report.max_return,
                    "min_return": report.min_return,
                    "eval_return": math.nan if mean is None else mean,
                    "mean_std": _mean_std(report.std),
                    "episodes": run["episodes"],
                }
            )
            bar.told(opt.generation, report, pool.restarts)
            return None if callback is None else callback(report, opt)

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
                checkpoint=checkpoint,
                log=log,
                eval_every=eval_every if eval_episodes else 0,
                eval_episodes=eval_episodes,
                **stop,
            )
        except _Abort as a:
            raise a.error from None
        except EpheError as e:
            raise _explained(e, optimizer, objective.reasons) from None
        finally:
            bar.close()
        if log is not None:
            rows = rows_from_log(log)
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
    """The runner's :class:`InvalidEpisode` with the evaluator's last reason added."""
    if not isinstance(e, InvalidEpisode):
        return e
    seed = opt.episode_seed(e.candidate, attempt=e.attempts - 1, generation=e.generation)
    reason = reasons.get(seed)
    if reason is None:
        return e
    out = InvalidEpisode(f"{e} (the evaluator: {reason})")
    out.candidate, out.generation, out.attempts = e.candidate, e.generation, e.attempts
    out.reason = reason
    return out
