"""``ephe.optimize``: the generation loop for objectives written in Python.

It is deliberately thin: ask, evaluate with the episode seeds of the state file, retry
invalid episodes with the next attempt's seed, tell, checkpoint, stop. The seeds and the
rules are those of ``ephe drive`` (docs/protocol.md), so a run checkpointed here can go on
under the CLI and back. The stop reasons are named as the Rust ``ephe::StopReason``. The
Rust library's generation loop (``ephe::runner::Runner``: objectives, invalid episodes, stop
rules, observers, checkpoints) is to replace this loop's internals, with a Python objective
and callback behind its ``Objective`` and ``Observer`` traits; this function keeps its
signature and results then.
"""

from __future__ import annotations

import math
import numbers
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np

from ._ephe import EpheError
from ._optimizers import Optimizer, Report

#: A per-candidate objective: ``objective(params, seed) -> return``, or None (or an
#: exception) for an invalid episode.
Objective = Callable[[np.ndarray, int], Optional[float]]
#: A batched objective: ``objective(params (M, dim), seeds (M,)) -> M returns or Nones``.
BatchObjective = Callable[[np.ndarray, np.ndarray], Sequence[Optional[float]]]
#: ``callback(report, optimizer)``, after each generation; returning True stops the run.
Callback = Callable[[Report, Optimizer], Optional[bool]]


@dataclass
class OptimizeResult:
    """What :func:`optimize` did.

    Attributes:
        reports: one :class:`Report` per generation run, in order.
        stop: why the run ended, named as the Rust ``ephe::StopReason``: "max_generations",
            "episode_budget", "target_reached", or "callback" (the callback returned True).
        episodes: objective evaluations made, invalid ones included.
        invalid: evaluations that were invalid (and retried).
        mean: the optimizer's mean at the end: the policy to deploy.
        best_return: the best return so far in the run's state (None before any tell).
        best_params: its parameters (None before any tell).
    """

    reports: list[Report] = field(default_factory=list)
    stop: str = "max_generations"
    episodes: int = 0
    invalid: int = 0
    mean: np.ndarray = field(default_factory=lambda: np.zeros(0))
    best_return: float | None = None
    best_params: np.ndarray | None = None


class _Progress:
    """A one-line progress display on stderr (no dependency)."""

    def __init__(self, enabled: bool, total: int) -> None:
        self.enabled = enabled
        self.total = total
        self.start = time.monotonic()

    def update(self, done: int, report: Report) -> None:
        if not self.enabled:
            return
        elapsed = time.monotonic() - self.start
        sys.stderr.write(
            f"\rgeneration {done}/{self.total}  max {report.max_return:.6g}  "
            f"mean {report.mean_return:.6g}  {elapsed:.1f} s"
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _as_return(value: Any, generation: int, id: int) -> float | None:
    """An objective's answer as a float, None for an invalid episode."""
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise EpheError(
            f"the objective returned {value!r} for candidate {id} of generation {generation}; "
            "return a number, or None for an invalid episode"
        )
    return float(value)


def optimize(
    objective: Objective | BatchObjective,
    optimizer: Optimizer,
    *,
    generations: int = 100,
    target: float | None = None,
    max_episodes: int | None = None,
    batch: bool = False,
    max_invalid: int = 3,
    callback: Callback | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
    progress: bool | None = None,
) -> OptimizeResult:
    """Runs ``optimizer`` on ``objective`` until a stopping rule fires.

    Each candidate ``i`` of generation ``g`` is evaluated with the episode seed
    ``optimizer.episode_seed(i, attempt, g)``: attempt 0 first; an invalid episode (the
    objective raised an exception or returned None) is evaluated again with attempt 1, 2,
    ... and never told. The seeds are those ``ephe ask`` and ``ephe drive`` hand out.

    Args:
        objective: ``objective(params, seed) -> float | None`` per candidate (params is
            one row of :meth:`Optimizer.ask`), or with ``batch=True``
            ``objective(params (M, dim), seeds (M,)) -> M floats or Nones``; an exception
            from a batched objective makes its M episodes invalid. If the objective has a
            method ``end_generation()``, it is called after each told generation (the
            gymnasium adapter updates its observation normaliser there).
        optimizer: the optimizer to run; it is updated in place.
        generations: the most generations to run in this call.
        target: stop after the first generation whose best return is >= target (with
            ``minimize=True``, the reports hold negated costs: give the negated cost).
        max_episodes: an evaluation budget: a generation is started only if its N
            evaluations fit in what is left (retries of invalid episodes count, and may
            take the last generation past the budget).
        batch: call ``objective`` with the candidates to evaluate as one batch.
        max_invalid: re-evaluations of an invalid candidate before the run stops with
            :class:`EpheError` (that generation is then left pending, untold).
        callback: ``callback(report, optimizer)`` after each generation (after the
            checkpoint); returning True stops the run.
        checkpoint: a state file written atomically after each generation (read it with
            :func:`ephe.load` or ``ephe status``/``ephe drive --state``).
        progress: show a one-line progress display on stderr; None (the default) shows
            it only when stderr is a terminal.

    Returns:
        An :class:`OptimizeResult`.

    Raises:
        EpheError: a candidate invalid more than ``max_invalid`` times, a non-finite or
            non-numeric return, a batched objective returning the wrong number of
            returns, or any error of :meth:`Optimizer.tell`.
    """
    if isinstance(generations, bool) or not isinstance(generations, numbers.Integral):
        raise EpheError(f"generations must be an integer >= 0, got {generations!r}")
    if generations < 0:
        raise EpheError(f"generations must be >= 0, got {generations}")
    if isinstance(max_invalid, bool) or not isinstance(max_invalid, numbers.Integral):
        raise EpheError(f"max_invalid must be an integer >= 0, got {max_invalid!r}")
    if max_invalid < 0:
        raise EpheError(f"max_invalid must be >= 0, got {max_invalid}")
    if target is not None and not math.isfinite(target):
        raise EpheError(f"target must be a finite number, got {target}")
    if max_episodes is not None and max_episodes < 0:
        raise EpheError(f"max_episodes must be >= 0, got {max_episodes}")
    show = sys.stderr.isatty() if progress is None else bool(progress)
    bar = _Progress(show, int(generations))
    result = OptimizeResult()
    end_generation = getattr(objective, "end_generation", None)
    try:
        for done in range(int(generations)):
            n = optimizer.population
            if max_episodes is not None and result.episodes + n > max_episodes:
                result.stop = "episode_budget"
                break
            returns = _evaluate(objective, optimizer, batch, max_invalid, result)
            report = optimizer.tell(returns)
            result.reports.append(report)
            if checkpoint is not None:
                optimizer.save(checkpoint)
            if callable(end_generation):
                end_generation()
            bar.update(done + 1, report)
            if target is not None and report.max_return >= target:
                result.stop = "target_reached"
                break
            if callback is not None and callback(report, optimizer) is True:
                result.stop = "callback"
                break
    finally:
        bar.close()
        result.mean = optimizer.mean
        best = optimizer.best
        if best is not None:
            result.best_return = best["return"]
            result.best_params = best["params"]
    return result


def _evaluate(
    objective: Any,
    optimizer: Optimizer,
    batch: bool,
    max_invalid: int,
    result: OptimizeResult,
) -> np.ndarray:
    """Evaluates the current generation, retrying invalid episodes; returns the returns."""
    params = optimizer.ask()
    g = optimizer.generation
    n = params.shape[0]
    returns = np.zeros(n)
    todo = list(range(n))
    attempt = 0
    while todo:
        seeds = [optimizer.episode_seed(i, attempt, g) for i in todo]
        errors: dict[int, BaseException] = {}
        if batch:
            try:
                answers = list(objective(params[todo], np.array(seeds, dtype=np.uint64)))
            except Exception as e:
                answers = [None] * len(todo)
                errors = dict.fromkeys(todo, e)
            if len(answers) != len(todo):
                raise EpheError(
                    f"the batched objective returned {len(answers)} returns for "
                    f"{len(todo)} candidates; return one per row"
                )
        else:
            answers = []
            for i, seed in zip(todo, seeds):
                try:
                    answers.append(objective(params[i], seed))
                except Exception as e:
                    answers.append(None)
                    errors[i] = e
        result.episodes += len(todo)
        invalid = []
        for i, answer in zip(todo, answers):
            value = None if i in errors else _as_return(answer, g, i)
            if value is None:
                invalid.append(i)
            else:
                returns[i] = value
        result.invalid += len(invalid)
        if invalid and attempt >= max_invalid:
            i = invalid[0]
            cause = errors.get(i)
            why = f"last: {type(cause).__name__}: {cause}" if cause else "last: returned None"
            raise EpheError(
                f"candidate {i} of generation {g} was invalid {attempt + 1} times ({why}); "
                "raise max_invalid or fix the objective"
            ) from cause
        todo = invalid
        attempt += 1
    return returns
