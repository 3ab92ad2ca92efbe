"""The results directory of ``ephe run``, written from Python by the same Rust writer
(the crate ``ephe-report``): ``config.toml`` (with its hash), ``curves.csv`` and
``final.csv`` (the CLI's columns), ``summary.md`` (its tables), the figures as SVG and PNG
(``curves``, ``eval_curves``, ``success``, ``parameters``) and ``timing.json``.

Example::

    from ephe.results import FinalEvaluation, Row, RunRecord, write_results

    runs = [
        RunRecord(
            label="ephe",
            run=0,
            rows=[Row.from_dict(r) for r in result.rows],
            final_params=list(result.mean),
            evaluation=FinalEvaluation.from_returns(eval_returns, success_return=475.0),
        )
    ]
    write_results("results/cartpole", name="cartpole", title="CartPole-v1", task="CartPole-v1",
                  config={"seed": 1, "optimizer": {"method": "ephe"}}, runs=runs, seconds=12.5,
                  success_return=475.0)
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from . import _ephe

__all__ = ["FinalEvaluation", "Row", "RunRecord", "write_results"]


def _opt_float(x: Any) -> float | None:
    return None if x is None else float(x)


@dataclass
class Row:
    """One row of ``curves.csv``: one iteration of one run.

    Attributes:
        iteration: the iteration, from 1 (row i of a run is iteration i + 1).
        mean_return: the mean return of the iteration's episodes.
        max_return: their best return.
        min_return: their worst return.
        eval_return: the updated mean policy's return on the evaluation episodes (None: not
            evaluated, an empty cell).
        mean_std: the search distribution's mean std (None: none, an empty cell).
        diverged: the run had diverged by this iteration (None: any of the three returns is
            not finite).
    """

    iteration: int
    mean_return: float
    max_return: float
    min_return: float
    eval_return: float | None = None
    mean_std: float | None = None
    diverged: bool | None = None

    @classmethod
    def from_dict(cls, row: Mapping[str, Any]) -> Row:
        """A row from a dict with these keys (the rows of ``ephe.ray.RayResult`` or
        ``ephe.ray.rows_from_log``; other keys are ignored). A NaN ``eval_return`` (not
        evaluated) becomes None."""
        ev = _opt_float(row.get("eval_return"))
        return cls(
            iteration=int(row["iteration"]),
            mean_return=float(row["mean_return"]),
            max_return=float(row["max_return"]),
            min_return=float(row["min_return"]),
            eval_return=None if ev is None or math.isnan(ev) else ev,
            mean_std=_opt_float(row.get("mean_std")),
            diverged=None if row.get("diverged") is None else bool(row["diverged"]),
        )

    def _plain(self) -> dict[str, Any]:
        returns = (self.mean_return, self.max_return, self.min_return)
        diverged = self.diverged
        if diverged is None:
            diverged = not all(math.isfinite(float(x)) for x in returns)
        return {
            "iteration": int(self.iteration),
            "mean_return": float(self.mean_return),
            "max_return": float(self.max_return),
            "min_return": float(self.min_return),
            "eval_return": _opt_float(self.eval_return),
            "mean_std": _opt_float(self.mean_std),
            "diverged": bool(diverged),
        }


@dataclass
class FinalEvaluation:
    """The evaluation of a run's final policy.

    Attributes:
        mean: the mean return over the evaluation episodes.
        successes: the episodes that succeeded.
        episodes: the episodes evaluated.
        success: the run counts as a success.
    """

    mean: float
    successes: int
    episodes: int
    success: bool

    @classmethod
    def from_returns(
        cls, returns: Sequence[float], success_return: float | None = None
    ) -> FinalEvaluation:
        """The evaluation of these episode returns: an episode succeeds at
        ``success_return`` or more, a run when at least 9 of every 10 of its episodes do
        (the CLI's rule); no success without a ``success_return``."""
        values = [float(r) for r in returns]
        n = len(values)
        k = 0 if success_return is None else sum(r >= success_return for r in values)
        return cls(
            mean=math.fsum(values) / n if n else math.nan,
            successes=k,
            episodes=n,
            success=success_return is not None and n > 0 and k >= 0.9 * n,
        )

    def _plain(self) -> dict[str, Any]:
        return {
            "mean": float(self.mean),
            "successes": int(self.successes),
            "episodes": int(self.episodes),
            "success": bool(self.success),
        }


@dataclass
class RunRecord:
    """One run of one method.

    Attributes:
        label: the method's label (the ``method`` column; methods appear in the order of
            their first record).
        run: the run's index.
        rows: one :class:`Row` per iteration, in order (dicts are read with
            :meth:`Row.from_dict`).
        final_params: the final parameters (the mean: the policy to deploy).
        evaluation: the final policy's evaluation (None: not evaluated; ``final.csv`` then
            reads 0 and no success).
        diverged_at: the iteration at which the run diverged, if it did.
    """

    label: str
    run: int
    rows: list[Row] = field(default_factory=list)
    final_params: list[float] = field(default_factory=list)
    evaluation: FinalEvaluation | None = None
    diverged_at: int | None = None

    def _plain(self) -> dict[str, Any]:
        rows = [r if isinstance(r, Row) else Row.from_dict(r) for r in self.rows]
        return {
            "label": str(self.label),
            "run": int(self.run),
            "rows": [r._plain() for r in rows],
            "final_params": [float(x) for x in self.final_params],
            "evaluation": None if self.evaluation is None else self.evaluation._plain(),
            "diverged_at": None if self.diverged_at is None else int(self.diverged_at),
        }


def _plain_config(value: Any) -> Any:
    """Plain Python data for TOML: numpy scalars and arrays converted, tuples as lists,
    keys as strings, None entries of dicts dropped (TOML has no null)."""
    if isinstance(value, Mapping):
        return {str(k): _plain_config(v) for k, v in value.items() if v is not None}
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return _plain_config(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_plain_config(v) for v in value]
    return value


def _seed_of(config: Mapping[str, Any]) -> str:
    for key in ("seed", "optimizer.seed"):
        if config.get(key) is not None:
            return str(config[key])
    nested = config.get("optimizer")
    if isinstance(nested, Mapping) and nested.get("seed") is not None:
        return str(nested["seed"])
    return "-"


def write_results(
    out: str | os.PathLike[str],
    *,
    name: str,
    title: str,
    task: str,
    config: Mapping[str, Any],
    runs: Sequence[RunRecord],
    seconds: float,
    description: str = "",
    success_return: float | None = None,
    param_names: Sequence[str] | None = None,
    seed: Any = None,
    iterations: int | None = None,
    success_figure: bool | None = None,
    parameters_figure: bool = False,
    paper_success: Mapping[str, float] | None = None,
    final_policies_note: str | None = None,
    threads: int | None = None,
) -> None:
    """Writes the results directory ``out`` (created if missing), every file atomically,
    with the files, columns and figures of ``ephe run``'s.

    Args:
        out: the directory.
        name: the experiment's name (``config.toml``'s first comment).
        title: ``summary.md``'s title and the figures'.
        task: the task's name.
        config: the resolved configuration, flat or nested (dicts become TOML tables);
            ``config.toml`` holds it as TOML, keys sorted, and its hash is the first 16 hex
            digits of that text's SHA-256, as the CLI's. None entries are dropped.
        runs: one record per (method, run), in the files' order.
        seconds: the wall time, for ``timing.json``.
        description: a paragraph under the title.
        success_return: a return drawn dashed on the curves (a success threshold).
        param_names: ``final.csv``'s parameter columns (default ``p0`` .. ``pN-1``).
        seed: the seed the summary prints (default: ``config["seed"]``,
            ``config["optimizer.seed"]`` or ``config["optimizer"]["seed"]``, else ``-``).
        iterations: the curves' length (default: the longest run's rows); aggregates of
            later iterations are over the runs that reached them.
        success_figure: draw ``success.svg``/``.png``, success rates with 95 % Wilson
            intervals (default: when some run has an evaluation).
        parameters_figure: draw ``parameters.svg``/``.png``, each run's final parameters.
        paper_success: reference success rates by label: a ``paper`` column and marks on
            the success figure.
        final_policies_note: the paragraph above the final-policy table.
        threads: a thread count for ``timing.json`` (default: none written).

    Raises:
        ephe.EpheError: data that do not fit (a run's parameter count differs from the
            names, no iterations, a config value TOML cannot hold) or a file that cannot
            be written.
    """
    records = [r._plain() for r in runs]
    dim = max((len(r["final_params"]) for r in records), default=0)
    names = [f"p{i}" for i in range(dim)] if param_names is None else list(param_names)
    per_label: dict[str, int] = {}
    for r in records:
        per_label[r["label"]] = per_label.get(r["label"], 0) + 1
    if iterations is None:
        iterations = max((len(r["rows"]) for r in records), default=0)
    if success_figure is None:
        success_figure = any(r["evaluation"] is not None for r in records)
    spec: dict[str, Any] = {
        "name": name,
        "title": title,
        "description": description,
        "task": task,
        "seed": _seed_of(config) if seed is None else str(seed),
        "runs": max(per_label.values(), default=0),
        "iterations": int(iterations),
        "param_names": [str(n) for n in names],
        "success_return": _opt_float(success_return),
        "paper_success": None
        if paper_success is None
        else {str(k): float(v) for k, v in paper_success.items()},
        "success_figure": bool(success_figure),
        "parameters_figure": bool(parameters_figure),
        "threads": None if threads is None else int(threads),
    }
    if final_policies_note is not None:
        spec["final_policies_note"] = final_policies_note
    _ephe.write_results(os.fspath(out), spec, _plain_config(config), records, float(seconds))
