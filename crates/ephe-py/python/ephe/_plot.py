"""Learning curves from Python: :func:`curve` reads a run (an :class:`OptimizeResult`, a
log of :func:`ephe.optimize`, or a run directory of ``python -m ephe.gym``) into one shape,
and :func:`plot` draws it with matplotlib (an optional extra: ``pip install ephe[plot]``).

The figures of a run directory themselves (``curves.svg``/``.png``) come from the Rust
results writer (:mod:`ephe.results`); this module is for a notebook or a quick look.
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ._loop import OptimizeResult


@dataclass
class Curve:
    """One run's learning curve, one entry per generation (and per evaluation).

    Attributes:
        generation: the generation (0 for the first).
        episodes: training episodes used after it.
        mean_return: the mean return of its episodes.
        max_return: their largest return.
        min_return: their smallest return.
        mean_std: the mean of the stds after its update (NaN for FD).
        eval_episodes: training episodes when the mean was evaluated.
        eval_generation: generations told when it was evaluated.
        eval_return: the evaluation's mean return (NaN when no episode was valid).
    """

    generation: list[int] = field(default_factory=list)
    episodes: list[int] = field(default_factory=list)
    mean_return: list[float] = field(default_factory=list)
    max_return: list[float] = field(default_factory=list)
    min_return: list[float] = field(default_factory=list)
    mean_std: list[float] = field(default_factory=list)
    eval_episodes: list[int] = field(default_factory=list)
    eval_generation: list[int] = field(default_factory=list)
    eval_return: list[float] = field(default_factory=list)

    def rows(self, not_evaluated: float | None = math.nan) -> list[dict[str, Any]]:
        """The curve as curves.csv-style rows, one dict per generation: ``iteration``
        (from 1), ``mean_return``, ``max_return``, ``min_return``, ``eval_return``,
        ``mean_std`` (None for FD) and ``episodes``.

        Args:
            not_evaluated: the ``eval_return`` of a generation whose mean was not
                evaluated (NaN, as :attr:`ephe.ray.RayResult.rows` has it; None for
                :class:`ephe.results.Row`).
        """
        evals = dict(zip(self.eval_generation, self.eval_return))
        return [
            {
                "iteration": g + 1,
                "mean_return": self.mean_return[k],
                "max_return": self.max_return[k],
                "min_return": self.min_return[k],
                "eval_return": evals.get(g + 1, not_evaluated),
                "mean_std": None if math.isnan(self.mean_std[k]) else self.mean_std[k],
                "episodes": self.episodes[k],
            }
            for k, g in enumerate(self.generation)
        ]

    def _evaluation(self, e: dict[str, Any]) -> None:
        self.eval_episodes.append(int(e["episodes"]))
        self.eval_generation.append(int(e["generation"]))
        mean = e.get("mean_return")
        self.eval_return.append(math.nan if mean is None else float(mean))


def _number(text: str) -> float:
    return math.nan if text == "" else float(text)


def _from_result(result: OptimizeResult) -> Curve:
    c = Curve()
    for r, episodes in zip(result.reports, result.episodes_at):
        c.generation.append(r.generation)
        c.episodes.append(episodes)
        c.mean_return.append(r.mean_return)
        c.max_return.append(r.max_return)
        c.min_return.append(r.min_return)
        c.mean_std.append(math.nan if r.std is None else float(np.mean(r.std)))
    for e in result.evaluations:
        c._evaluation(e)
    return c


def _from_json_lines(path: Path) -> Curve:
    c = Curve()
    with open(path, encoding="utf-8") as f:
        for line in f:
            d = json.loads(line)
            r = d["report"]
            c.generation.append(int(d["generation"]))
            c.episodes.append(int(d["episodes"]))
            c.mean_return.append(float(r["returns"]["mean"]))
            c.max_return.append(float(r["returns"]["max"]))
            c.min_return.append(float(r["returns"]["min"]))
            std = r.get("std")
            c.mean_std.append(math.nan if std is None else float(np.mean(std)))
            if d.get("evaluation") is not None:
                c._evaluation(d["evaluation"])
    return c


def _from_csv(path: Path) -> Curve:
    c = Curve()
    with open(path, encoding="utf-8", newline="") as f:
        for row in csv.DictReader(f):
            c.generation.append(int(row["generation"]))
            c.episodes.append(int(row["episodes"]))
            c.mean_return.append(_number(row["mean_return"]))
            c.max_return.append(_number(row["max_return"]))
            c.min_return.append(_number(row["min_return"]))
            c.mean_std.append(_number(row["mean_std"]))
            if row.get("eval_return"):
                c.eval_episodes.append(c.episodes[-1])
                c.eval_generation.append(c.generation[-1] + 1)
                c.eval_return.append(float(row["eval_return"]))
    return c


def curve(source: OptimizeResult | str | os.PathLike[str]) -> Curve:
    """The learning curve of ``source``.

    Args:
        source: an :class:`ephe.OptimizeResult` (this call's generations, the whole run's
            evaluations), a log of :func:`ephe.optimize` (``.csv``, or JSON lines), or a
            directory holding ``log.jsonl`` (a run directory of ``python -m ephe.gym``).

    Raises:
        FileNotFoundError: no such log.
        ValueError: a file that is not an ephe log.
    """
    from ._loop import OptimizeResult

    if isinstance(source, OptimizeResult):
        return _from_result(source)
    path = Path(os.fspath(source))
    if path.is_dir():
        path = path / "log.jsonl"
    try:
        if path.suffix.lower() == ".csv":
            return _from_csv(path)
        return _from_json_lines(path)
    except (KeyError, TypeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path} is not an ephe log ({type(e).__name__}: {e})") from e


def plot(
    source: OptimizeResult | str | os.PathLike[str],
    path: str | os.PathLike[str] | None = None,
    *,
    x: str = "episodes",
    title: str | None = None,
    threshold: float | None = None,
) -> Any:
    """Draws the learning curve of ``source`` with matplotlib: the returns of each
    generation (mean, and the band from min to max), the evaluations of the mean policy
    (markers), and the mean std on a log scale below.

    Args:
        source: see :func:`curve`.
        path: save the figure there too (the format from the suffix: .png, .svg, .pdf).
        x: "episodes" (training episodes, the default) or "generation".
        title: the figure's title.
        threshold: a dashed horizontal line (e.g. a benchmark's success return).

    Returns:
        The matplotlib ``Figure``.

    Raises:
        ImportError: matplotlib is missing (``pip install matplotlib`` or ``ephe[plot]``).
        ValueError: a bad ``x`` or a source that is not an ephe run.
    """
    if x not in ("episodes", "generation"):
        raise ValueError(f"x must be 'episodes' or 'generation', got {x!r}")
    try:
        import matplotlib

        if path is not None and os.environ.get("MPLBACKEND") is None:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError as e:
        raise ImportError("ephe.plot needs matplotlib: pip install matplotlib") from e
    c = curve(source)
    xs = c.episodes if x == "episodes" else [g + 1 for g in c.generation]
    exs = c.eval_episodes if x == "episodes" else c.eval_generation
    fig, (top, bottom) = plt.subplots(
        2, 1, sharex=True, figsize=(7, 5), gridspec_kw={"height_ratios": [3, 1]}
    )
    top.fill_between(xs, c.min_return, c.max_return, alpha=0.2, label="min-max")
    top.plot(xs, c.mean_return, label="mean return")
    if c.eval_return:
        top.plot(exs, c.eval_return, "o-", markersize=3, label="mean policy (evaluation)")
    if threshold is not None:
        top.axhline(threshold, linestyle="--", color="gray", label=f"threshold {threshold:g}")
    top.set_ylabel("return")
    top.legend(loc="best", fontsize="small")
    if title:
        top.set_title(title)
    if any(math.isfinite(s) and s > 0 for s in c.mean_std):
        bottom.semilogy(xs, c.mean_std)
    bottom.set_ylabel("mean std")
    bottom.set_xlabel("training episodes" if x == "episodes" else "generation")
    fig.tight_layout()
    if path is not None:
        fig.savefig(os.fspath(path))
    return fig
