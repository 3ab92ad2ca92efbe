"""``ephe.optimize``: the generation loop for objectives written in Python.

The loop is the Rust library's, ``ephe::runner::Runner`` (``ephe._ephe.run``): ask,
evaluate with the episode seeds of the state file, retry invalid episodes with the next
attempt's seed, tell, checkpoint, check the stopping rules. It runs without the GIL, taking
it only to call the objective and the callback. The seeds and the rules are those of
``ephe drive`` (docs/protocol.md), so a run checkpointed here can go on under the CLI and
back. This module only checks the arguments, wraps the callback (with ``end_generation``
and the progress display) and builds the :class:`OptimizeResult`.
"""

from __future__ import annotations

import json
import numbers
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np

from . import _ephe
from ._ephe import EpheError
from ._optimizers import Best, Optimizer, Report

#: A per-candidate objective: ``objective(params, seed) -> return``, or None (or an
#: exception) for an invalid episode.
Objective = Callable[[np.ndarray, int], Optional[float]]
#: A batched objective: ``objective(params (M, dim), seeds (M,)) -> M returns or Nones``.
BatchObjective = Callable[[np.ndarray, np.ndarray], Sequence[Optional[float]]]
#: ``callback(report, optimizer)``, after each generation; returning True stops the run.
Callback = Callable[[Report, Optimizer], Optional[bool]]
#: ``evaluate(mean, seeds (K,) uint64) -> K returns or Nones``: one episode of the mean per
#: seed, its observations not recorded.
Evaluator = Callable[[np.ndarray, np.ndarray], Sequence[Optional[float]]]


@dataclass
class OptimizeResult:
    """What :func:`optimize` did.

    Attributes:
        reports: one :class:`Report` per generation run, in order.
        stop: why the run ended, the serde name of the Rust ``ephe::StopReason``:
            "max_generations", "episode_budget", "target_reached", "wall_clock" (max_time),
            "sigma_below" (min_std), "no_improvement" (patience), "tol_fun", "tol_x",
            "condition_number" (max_condition), or "observer" (the callback returned True).
        episodes: objective evaluations made, invalid ones included.
        invalid: evaluations that were invalid (and retried).
        mean: the optimizer's mean at the end: the policy to deploy.
        best: the best episode so far in the run's state, a :class:`ephe.Best` (``value``,
            ``params``, ``generation``, ``candidate``; None before any tell).
        message: the stop reason in words (the Rust ``StopReason``'s text).
        generations: the generations the run's progress counts, this call's and those
            of the runs it resumed (``len(reports)`` counts this call's).
        episodes_at: the run's training episodes after each report's generation (the x
            axis of a learning curve; one per report).
        evaluations: the evaluations of the mean policy of the whole run (``eval_every``),
            oldest first: dicts with ``generation`` (generations told before it),
            ``episodes`` (training episodes used by then), ``mean_return`` (None when no
            evaluation episode was valid), ``runs`` and ``valid`` (episodes).

    ``episodes`` and ``invalid`` count the whole run, as its progress does: on a resumed run
    they include the episodes before the checkpoint.
    """

    reports: list[Report] = field(default_factory=list)
    stop: str = "max_generations"
    episodes: int = 0
    invalid: int = 0
    mean: np.ndarray = field(default_factory=lambda: np.zeros(0))
    best: Best | None = None
    message: str = ""
    generations: int = 0
    episodes_at: list[int] = field(default_factory=list)
    evaluations: list[dict[str, Any]] = field(default_factory=list)

    def episodes_to(self, threshold: float) -> int | None:
        """The training episodes used when an evaluation of the mean first reached
        ``threshold`` (None if none did): a benchmark's "episodes to threshold".

        Args:
            threshold: the return to reach (e.g. 325 on Swimmer-v5).
        """
        for e in self.evaluations:
            if e["mean_return"] is not None and e["mean_return"] >= threshold:
                return int(e["episodes"])
        return None

    def plot(self, path: str | os.PathLike[str] | None = None, **kwargs: Any) -> Any:
        """Draws this run's learning curve with matplotlib (see :func:`ephe.plot`) and
        returns the ``Figure``; with ``path``, saves it there too."""
        from ._plot import plot

        return plot(self, path, **kwargs)

    def to_dataframe(self) -> Any:
        """The reports as a pandas ``DataFrame``, one row per generation of this call:
        ``generation``, ``mean_return``, ``max_return``, ``min_return``,
        ``best_candidate`` (the index of the generation's best candidate), ``mean_std``
        (NaN for FD) and the method's scalar ``details`` (e.g. EPHE's
        ``elite_threshold``).

        Raises:
            ImportError: pandas is not installed (``pip install pandas``).
        """
        try:
            import pandas as pd
        except ImportError as e:
            raise ImportError("OptimizeResult.to_dataframe needs pandas: pip install pandas") from e
        rows = []
        for r in self.reports:
            row: dict[str, Any] = {
                "generation": r.generation,
                "mean_return": r.mean_return,
                "max_return": r.max_return,
                "min_return": r.min_return,
                "best_candidate": r.best.candidate,
                "mean_std": float("nan") if r.std is None else float(np.mean(r.std)),
            }
            for key, value in (r.details or {}).items():
                if isinstance(value, numbers.Real) and not isinstance(value, bool):
                    row[key] = value
            rows.append(row)
        columns = [
            "generation",
            "mean_return",
            "max_return",
            "min_return",
            "best_candidate",
            "mean_std",
        ]
        return pd.DataFrame(
            rows, columns=list(dict.fromkeys(columns + [k for r in rows for k in r]))
        )


class _Progress:
    """A one-line progress display on stderr (no dependency)."""

    def __init__(self, enabled: bool, total: int | None) -> None:
        self.enabled = enabled
        self.total = total
        self.start = time.monotonic()

    def update(self, done: int, report: Report) -> None:
        if not self.enabled:
            return
        elapsed = time.monotonic() - self.start
        total = "?" if self.total is None else self.total
        sys.stderr.write(
            f"\rgeneration {done}/{total}  max {report.max_return:.6g}  "
            f"mean {report.mean_return:.6g}  {elapsed:.1f} s"
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _count(name: str, value: Any, optional: bool = True) -> int | None:
    """An integer argument >= 0 (or None when optional), else EpheError."""
    if value is None and optional:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise EpheError(f"{name} must be an integer >= 0, got {value!r}")
    if value < 0:
        raise EpheError(f"{name} must be >= 0, got {value}")
    return int(value)


def _real(name: str, value: Any) -> float | None:
    """A real-number argument (or None), else EpheError; the Rust rules check its range."""
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise EpheError(f"{name} must be a number, got {value!r}")
    return float(value)


def _trim_log(path: str, told: int) -> None:
    """Drops the lines of a log that are not generations the state has told
    (``generation >= told``: written after its last checkpoint, or of another run), and a
    torn last line; rewrites the file atomically only if a line goes. A ``.csv`` log keeps
    its header line and reads the generation from the first column; any other log is JSON
    lines."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        return
    except OSError as e:
        raise EpheError(f"cannot read the log {path}: {e}") from e
    csv = path.lower().endswith(".csv")
    lines = data.split(b"\n")
    complete, tail = lines[:-1], lines[-1]
    keep = []
    if csv and complete:
        if not complete[0].startswith(b"generation,"):
            raise EpheError(f"{path} is not an ephe CSV log (no header); give another log path")
        keep.append(complete[0])
        complete = complete[1:]
    for number, line in enumerate(complete, 1 + csv):
        try:
            if csv:
                generation = int(line.split(b",", 1)[0])
            else:
                generation = json.loads(line)["generation"]
            if not isinstance(generation, int):
                raise TypeError("generation is not an integer")
        except (ValueError, KeyError, TypeError) as e:
            raise EpheError(
                f"{path} is not an ephe log (line {number}: {e}); give another log path"
            ) from e
        if generation < told:
            keep.append(line)
    if len(keep) == len(complete) + (csv and bool(keep)) and not tail:
        return
    if csv and len(keep) == 1:
        keep = []  # only the header is left: the log starts again, header included
    write_atomically(path, b"".join(line + b"\n" for line in keep))


def write_atomically(path: str | os.PathLike[str], data: bytes) -> None:
    """``data`` to a hidden temporary file beside ``path``, synced, then renamed over it
    (a crash leaves the old file or the new one, never a torn one)."""
    path = os.fspath(path)
    head, name = os.path.split(path)
    tmp = os.path.join(head, f".{name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _evaluator(objective: Any, batch: bool, given: Evaluator | None) -> Evaluator:
    """How the mean is evaluated: ``given``, else the objective's ``evaluate_policy``
    (a gymnasium objective: the normaliser frozen, nothing recorded), else the objective
    itself, once per seed (an ``Exception`` or a non-finite return is an invalid episode)."""
    if given is not None:
        return given
    own = getattr(objective, "evaluate_policy", None)
    if callable(own):
        return own
    if batch:

        def batched(mean: np.ndarray, seeds: np.ndarray) -> Sequence[float | None]:
            try:
                return list(objective(np.tile(mean, (len(seeds), 1)), seeds))
            except Exception:
                return [None] * len(seeds)

        return batched

    def each(mean: np.ndarray, seeds: np.ndarray) -> Sequence[float | None]:
        out: list[float | None] = []
        for s in seeds:
            try:
                out.append(objective(mean.copy(), int(s)))
            except Exception:
                out.append(None)
        return out

    return each


def optimize(
    objective: Objective | BatchObjective,
    optimizer: Optimizer,
    *,
    generations: int | None = 100,
    target: float | None = None,
    max_episodes: int | None = None,
    max_time: float | None = None,
    min_std: float | None = None,
    patience: int | None = None,
    tol_fun: float | None = None,
    tol_x: float | None = None,
    max_condition: float | None = None,
    batch: bool = False,
    max_invalid: int = 3,
    callback: Callback | Sequence[Callback] | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
    progress: bool | None = None,
    log: str | os.PathLike[str] | None = None,
    resume: bool = True,
    eval_every: int = 0,
    eval_episodes: int = 10,
    evaluate: Evaluator | None = None,
    overwrite: bool = False,
) -> OptimizeResult:
    """Runs ``optimizer`` on ``objective`` until a stopping rule fires.

    The loop is the Rust ``ephe::runner::Runner`` on the optimizer's state. Each candidate
    ``i`` of generation ``g`` is evaluated with the episode seed
    ``optimizer.episode_seed(i, attempt=attempt, generation=g)``: attempt 0 first; an
    invalid episode (the objective raised an ``Exception``, returned None or a number
    that is not finite: NaN, an infinity) is evaluated again with attempt 1, 2, ... and
    never told. The seeds are those ``ephe ask`` and ``ephe drive`` hand out.

    Every stopping rule is off unless given; they are checked in the order below (the
    budgets before each generation, the rest after it, after the callback) and the first
    that holds ends the run. At least one budget (``generations``, ``max_episodes`` or
    ``max_time``) must be set.

    Args:
        objective: ``objective(params, seed) -> float | None`` per candidate (params is
            one row of :meth:`Optimizer.ask`, a new array), or with ``batch=True``
            ``objective(params (M, dim), seeds (M,) uint64) -> M floats or Nones``; an
            exception from a batched objective makes its M episodes invalid. If the
            objective has a method ``end_generation()``, it is called after each told
            generation (the gymnasium adapter updates its observation normaliser there).
            If it has ``state_dict()`` (plain data: dicts, lists, numbers, strings; None
            for no state) and ``load_state_dict(d)``, its state goes into the state's
            ``objective`` section after each generation (after ``end_generation``, before
            the checkpoint) and comes back from it when a run resumes.
        optimizer: the optimizer to run; it is updated in place.
        generations: the most generations of the run (None: no limit), counted as the
            state's progress counts them: a run resumed from a checkpoint (or an optimizer
            that :func:`optimize` already ran) at generation 30 of ``generations=100`` runs
            70 more, so re-running the same script after a crash stops where the
            uninterrupted run stops. (``ephe drive --generations`` counts that call's.)
        target: stop after the first generation whose best return is >= target (with
            ``minimize=True``, the reports hold negated costs: give the negated cost).
        max_episodes: an evaluation budget: a generation is started only if its N
            evaluations fit in what is left (retries of invalid episodes count, and may
            take the last generation past the budget).
        max_time: seconds of wall-clock time: no generation is started after it (0 runs
            none).
        min_std: stop when the mean of the stds falls below this (EPHE's collapse;
            methods without a std never stop by it).
        patience: stop when the best return of this call has not improved for this many
            generations.
        tol_fun: stop when the generation's returns and the best returns of the last 10
            generations each span less than this (pycma's TolFun).
        tol_x: stop when every coordinate's step scale is below this (the std; for CMA-ES
            sigma * max(|p_c,i|, sqrt(C_ii)), pycma's TolX).
        max_condition: stop when the covariance's condition number exceeds this (CMA-ES).
        batch: call ``objective`` with the candidates to evaluate as one batch.
        max_invalid: re-evaluations of an invalid candidate before the run stops with
            :class:`EpheError` (that generation is then left pending, untold).
        callback: ``callback(report, optimizer)`` after each generation (after the
            objective's ``end_generation`` and the checkpoint); returning True stops the
            run (stop "observer"). A sequence of callbacks is called in order, each every
            generation (e.g. :class:`ephe.loggers.TensorBoard` and a stop rule of yours).
            The optimizer is read-only there: changing it raises EpheError.
        checkpoint: a state file written atomically after each generation, as
            :meth:`Optimizer.save` (read it with :func:`ephe.load` or
            ``ephe status``/``ephe drive --state``). Its lock is held for the whole run,
            so an ``ephe`` command on it fails as in use until the run returns; a file the
            optimizer was read from must not have changed since (as for ``save``).
        progress: show a one-line progress display on stderr; None (the default) shows
            it only when stderr is a terminal.
        log: a log file, one line per generation, flushed per line, before the
            checkpoint: a path ending in ``.csv`` gets the Rust ``ephe::runner::Csv``
            observer's rows (``generation, episodes, mean_return, max_return, min_return,
            mean_std, best_return, eval_return``), any other path the
            ``ephe::runner::JsonLines`` observer's objects (``{"generation", "episodes",
            "best_return", "report"}`` and ``"evaluation"`` after an evaluated
            generation). It is appended to; lines of generations the state has not told
            (written after its last checkpoint, or of an earlier run when the optimizer is
            fresh) are dropped first, so a resumed run's log is the uninterrupted run's,
            byte for byte.
        resume: go on from the state's progress and objective section (the default):
            budgets, ``patience`` and ``tol_fun`` continue where the last run left them and
            the objective's ``load_state_dict`` gets its saved state. False starts the
            loop's counters afresh (the optimizer still continues from its state).
        eval_every: evaluate the mean policy after every ``eval_every``-th generation of
            the run (0: never), on ``eval_episodes`` episodes whose seeds are the same at
            every evaluation (``ephe::seed::evaluation_episode``). Evaluation episodes
            count in no budget, are not retried, and (with a gymnasium objective) leave
            the normaliser as training left it. The evaluations go to the log, the
            checkpoint and :attr:`OptimizeResult.evaluations`.
        eval_episodes: episodes per evaluation.
        evaluate: ``evaluate(mean, seeds) -> returns`` (one float or None per seed);
            default: the objective's ``evaluate_policy(mean, seeds)`` if it has one (as
            :class:`ephe.gym.GymObjective` does), else the objective itself on the mean,
            once per seed.
        overwrite: let ``checkpoint`` replace a file this optimizer was not read from (an
            older run's checkpoint; refused by default, so a fresh optimizer never silently
            destroys a run: load the file to go on from it instead), or one that changed
            since it was read.

    Returns:
        An :class:`OptimizeResult`.

    Raises:
        EpheError: a candidate invalid more than ``max_invalid`` times, a non-numeric
            return, a batched objective returning the wrong number of
            returns, a bad stopping rule, no budget, or any error of :meth:`Optimizer.tell`
            or of the checkpoint.
        BaseException: a ``KeyboardInterrupt`` or other exception that is not an
            ``Exception``, raised in the objective, and any exception of the callback or
            ``end_generation``, end the run and are raised as they are.
    """
    generations = _count("generations", generations)
    max_invalid = _count("max_invalid", max_invalid, optional=False)
    max_episodes = _count("max_episodes", max_episodes)
    patience = _count("patience", patience)
    eval_every = _count("eval_every", eval_every, optional=False)
    eval_episodes = _count("eval_episodes", eval_episodes, optional=False)
    if generations is None and max_episodes is None and max_time is None:
        raise EpheError("the run has no budget: give generations, max_episodes or max_time")
    show = sys.stderr.isatty() if progress is None else bool(progress)
    bar = _Progress(show, generations)

    def method(name: str) -> Callable[..., Any] | None:
        f = getattr(objective, name, None)
        return f if callable(f) else None

    start = (optimizer.progress or {}).get("generations", 0) if resume else 0

    callbacks: list[Callback] = []
    if callable(callback):
        callbacks = [callback]
    elif callback is not None:
        callbacks = list(callback)
        if not all(callable(c) for c in callbacks):
            raise EpheError("callback must be a callable or a sequence of callables")

    def after(report: Report) -> bool:
        progress_now = optimizer.progress
        bar.update(start if progress_now is None else progress_now["generations"], report)
        # Every callback sees the generation; any True stops the run.
        stops = [c(report, optimizer) is True for c in callbacks]
        return any(stops)

    hook = after if (show or callbacks) else None
    if log is not None:
        log = os.fspath(log)
        _trim_log(log, optimizer.generation)
    try:
        out = _ephe.run(
            optimizer._state,
            objective,
            batch=bool(batch),
            max_generations=generations,
            max_episodes=max_episodes,
            target_return=_real("target", target),
            max_time=_real("max_time", max_time),
            min_std=_real("min_std", min_std),
            patience=patience,
            tol_fun=_real("tol_fun", tol_fun),
            tol_x=_real("tol_x", tol_x),
            max_condition=_real("max_condition", max_condition),
            max_invalid=max_invalid,
            checkpoint=None if checkpoint is None else os.fspath(checkpoint),
            callback=hook,
            resume=bool(resume),
            log=log,
            end_generation=method("end_generation"),
            state_dict=method("state_dict"),
            load_state_dict=method("load_state_dict"),
            evaluate_mean=_evaluator(objective, bool(batch), evaluate) if eval_every else None,
            eval_every=eval_every,
            eval_episodes=eval_episodes,
            overwrite=bool(overwrite),
        )
    finally:
        bar.close()
    best = optimizer.best
    return OptimizeResult(
        reports=out["reports"],
        stop=out["stop"],
        episodes=out["episodes"],
        invalid=out["invalid"],
        mean=optimizer.mean,
        best=best,
        message=out["message"],
        generations=out["generations"],
        episodes_at=list(out["episodes_at"]),
        evaluations=list(out["evaluations"]),
    )
