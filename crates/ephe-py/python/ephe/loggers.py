"""Callbacks for :func:`ephe.optimize` that send each generation to an experiment tracker:
:class:`TensorBoard` (event files through tensorboardX, no TensorFlow needed:
``pip install ephe[tensorboard]``) and :class:`WandB` (Weights & Biases, online or offline:
``pip install ephe[wandb]``).

Each logs, per generation, ``mean_return``, ``max_return``, ``min_return``, ``mean_std``
(methods with a std), ``best_return`` (the run's best so far), ``episodes`` and, after a
generation whose mean was evaluated (``eval_every``), ``eval_return``; the step is the
run's training episodes (``step="episodes"``, the default) or its generation count. Pass
several at once: ``ephe.optimize(..., callback=[TensorBoard("runs/x"), WandB(...)])``.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from ._optimizers import Optimizer, Report

__all__ = ["TensorBoard", "WandB", "scalars"]


def scalars(report: Report, optimizer: Optimizer) -> tuple[dict[str, float], dict[str, int]]:
    """The figures a tracker logs after ``report``'s generation, and the steps it can use.

    Args:
        report: the generation's report.
        optimizer: the optimizer after it (as the callback receives it).

    Returns:
        ``(values, steps)``: values by name (see the module doc), and ``{"episodes",
        "generation"}`` (the run's training episodes and told generations).
    """
    progress = optimizer.progress or {}
    generations = int(progress.get("generations", report.generation + 1))
    values: dict[str, float] = {
        "mean_return": float(report.mean_return),
        "max_return": float(report.max_return),
        "min_return": float(report.min_return),
    }
    if report.std is not None:
        values["mean_std"] = float(np.mean(report.std))
    if progress.get("best_return") is not None:
        values["best_return"] = float(progress["best_return"])
    evaluations = progress.get("evaluations") or []
    if evaluations and evaluations[-1]["generation"] == generations:
        mean = evaluations[-1]["mean_return"]
        if mean is not None and math.isfinite(mean):
            values["eval_return"] = float(mean)
    episodes = int(progress.get("episodes", 0))
    values["episodes"] = float(episodes)
    return values, {"episodes": episodes, "generation": generations}


def _step_kind(step: str) -> str:
    if step not in ("episodes", "generation"):
        raise ValueError(f"step must be 'episodes' or 'generation', got {step!r}")
    return step


class TensorBoard:
    """Writes each generation's figures as TensorBoard scalars (``<prefix>/<name>``).

    Args:
        logdir: the run's directory of event files (``tensorboard --logdir`` its parent),
            or None with ``writer``.
        writer: a ``tensorboardX.SummaryWriter`` (or anything with ``add_scalar`` and
            ``flush``) to use instead.
        prefix: the scalars' group.
        step: "episodes" or "generation" (see the module doc).

    Raises:
        ImportError: tensorboardX is missing (``pip install tensorboardX``).
    """

    def __init__(
        self,
        logdir: str | os.PathLike[str] | None = None,
        *,
        writer: Any = None,
        prefix: str = "ephe",
        step: str = "episodes",
    ) -> None:
        self.step = _step_kind(step)
        self.prefix = prefix
        if writer is None:
            try:
                from tensorboardX import SummaryWriter
            except ImportError as e:
                raise ImportError(
                    "ephe.loggers.TensorBoard needs tensorboardX: pip install tensorboardX"
                ) from e
            writer = SummaryWriter(None if logdir is None else os.fspath(logdir))
        #: The writer (close it with :meth:`close` when the run is over).
        self.writer = writer

    def __call__(self, report: Report, optimizer: Optimizer) -> None:
        """Logs one generation (the :func:`ephe.optimize` callback)."""
        values, steps = scalars(report, optimizer)
        for name, value in values.items():
            self.writer.add_scalar(f"{self.prefix}/{name}", value, steps[self.step])
        self.writer.flush()

    def close(self) -> None:
        """Closes the writer."""
        self.writer.close()


class WandB:
    """Logs each generation's figures to a Weights & Biases run.

    Args:
        run: a run from ``wandb.init(...)``; None starts one with ``**init`` (e.g.
            ``project="ephe", mode="offline", dir="wandb-runs"``).
        prefix: the figures' group (``<prefix>/<name>``).
        step: "episodes" or "generation": logged as ``<prefix>/step`` and declared the
            figures' x axis (``define_metric``), so a resumed run's steps stay monotone.
        **init: the keywords of ``wandb.init`` when ``run`` is None.

    Raises:
        ImportError: wandb is missing (``pip install wandb``).
    """

    def __init__(
        self, run: Any = None, *, prefix: str = "ephe", step: str = "episodes", **init: Any
    ) -> None:
        self.step = _step_kind(step)
        self.prefix = prefix
        self._own = run is None
        if run is None:
            try:
                import wandb
            except ImportError as e:
                raise ImportError("ephe.loggers.WandB needs wandb: pip install wandb") from e
            run = wandb.init(**init)
        #: The wandb run.
        self.run = run
        run.define_metric(f"{prefix}/step")
        run.define_metric(f"{prefix}/*", step_metric=f"{prefix}/step")

    def __call__(self, report: Report, optimizer: Optimizer) -> None:
        """Logs one generation (the :func:`ephe.optimize` callback)."""
        values, steps = scalars(report, optimizer)
        row = {f"{self.prefix}/{k}": v for k, v in values.items()}
        row[f"{self.prefix}/step"] = steps[self.step]
        self.run.log(row)

    def close(self) -> None:
        """Finishes the run if this logger started it."""
        if self._own:
            self.run.finish()
