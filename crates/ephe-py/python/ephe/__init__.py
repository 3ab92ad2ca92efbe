"""ephe: black-box policy search (EPHE, PGPE, finite differences, CMA-ES) from a Rust core.

The optimizers are ask/tell objects, one class per method, with keyword arguments named as
in the TOML experiment files of the ``ephe`` command line::

    import numpy as np
    import ephe

    opt = ephe.EPHE(initial_mean=np.zeros(4), initial_std=1.0, seed=7)
    for _ in range(50):
        thetas = opt.ask()                       # (N, dim) float64, a copy
        returns = np.exp(-((thetas - 0.5) ** 2).sum(axis=1))
        report = opt.tell(returns)               # any 1-D array-like of length N
    opt.save("run.json")                         # the CLI's state file (`ephe status`)

- :class:`EPHE`, :class:`EPHEFull`, :class:`PGPE`, :class:`FD`, :class:`CMAES`: the methods,
  generated from the Rust registry (:func:`methods` lists them with every setting and
  default); :class:`Restarts` restarts any of them (IPOP);
  :func:`from_json` and :func:`load` restore any of them from a state file.
- :mod:`ephe.tasks`: the paper's pendulum, cart-pole and robot, on numpy arrays.
- :func:`optimize`: a generation loop for Python objectives (invalid episodes, stopping
  rules, callbacks, checkpoints).
- :mod:`ephe.gym`: a gymnasium adapter (``pip install ./crates/ephe-py[gym]``).
- :func:`plot` and :func:`curve`: a run's learning curve (matplotlib, ``ephe[plot]``);
  :mod:`ephe.loggers`: TensorBoard and Weights & Biases callbacks.

Every invalid setting or input raises :class:`EpheError`, a :class:`ValueError` whose
message is the Rust library's and says what to change; its subclasses carry the error's
fields: :class:`SettingError` (``key``), :class:`TellError` (``generation``, ``index``,
``value``), :class:`UpdateError` (``method``), :class:`InvalidEpisode` (``candidate``,
``generation``, ``attempts``, ``reason``), :class:`StateInUse` (``path``, ``pid``) and
:class:`StateError`.
"""

from __future__ import annotations

from typing import Any

from . import _ephe, _methods, tasks
from ._ephe import (
    EpheError,
    InvalidEpisode,
    SettingError,
    StateError,
    StateInUse,
    TellError,
    UpdateError,
    __version__,
)
from ._loop import OptimizeResult, optimize
from ._methods import *  # noqa: F403  (the method classes, generated from the registry)
from ._optimizers import (
    Best,
    Optimizer,
    Report,
    Restarts,
    from_json,
    load,
    open,
)
from ._plot import Curve, curve, plot

__all__ = [
    *_methods.__all__,
    "Best",
    "Curve",
    "EpheError",
    "InvalidEpisode",
    "OptimizeResult",
    "Optimizer",
    "Report",
    "Restarts",
    "SettingError",
    "StateError",
    "StateInUse",
    "TellError",
    "UpdateError",
    "__version__",
    "curve",
    "from_json",
    "load",
    "methods",
    "open",
    "optimize",
    "plot",
    "tasks",
]


def methods() -> list[dict[str, Any]]:
    """The library's methods: for each its ``name`` (the ``method`` key of configs and state
    files), Python ``class``, ``summary``, positional ``arguments`` and ``settings`` (each
    with ``key``, ``doc``, ``default``, ``required``, ``kind`` and its JSON ``schema``)."""
    return _ephe.methods()


def __dir__() -> list[str]:
    """The public API (``__all__``), so ``dir()`` shows it and not the imports."""
    return list(__all__)
