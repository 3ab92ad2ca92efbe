"""The optimizers: one class per method, each a thin shell around the Rust run state.

An optimizer *is* a state file of the ``ephe`` command line (``ephe.state.State`` in Rust):
the method's config, the optimizer with its generation counter and pending candidates, the
root of the episode seeds, the best episode so far and the last report. :meth:`to_json`
gives the file's exact text, so a run moves between Python, ``ephe ask``/``ephe tell`` and
``ephe drive`` at any generation.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from . import _ephe
from ._convert import float_vector, setting
from ._ephe import EpheError


@dataclass(frozen=True)
class Best:
    """The best episode of a generation or of a run: one shape wherever a best appears
    (:attr:`Report.best`, :attr:`Optimizer.best`, :attr:`ephe.OptimizeResult.best`).

    Attributes:
        value: its return.
        params: the candidate's parameters.
        generation: the generation it was told in (0 for the first).
        candidate: its index in that generation (its row in :meth:`Optimizer.ask`).
    """

    value: float
    params: np.ndarray
    generation: int
    candidate: int


@dataclass(frozen=True)
class Report:
    """What one :meth:`Optimizer.tell` did.

    Attributes:
        generation: the index of the generation that was told (0 for the first); after
            it, :attr:`Optimizer.generation` (generations told) is ``generation + 1``.
        mean_return: the mean of its returns.
        max_return: the largest return.
        min_return: the smallest return.
        best: the generation's best candidate (the largest return, the first on ties), a
            :class:`Best`.
        mean: the distribution's mean after the update (the policy to deploy).
        std: its standard deviations after the update, or None (finite differences).
        details: method-specific figures, e.g. ``{"method": "ephe", "elite_threshold": ...,
            "weight_sum": ...}`` (see the Rust ``ephe::Details``).
    """

    generation: int
    mean_return: float
    max_return: float
    min_return: float
    best: Best
    mean: np.ndarray
    std: np.ndarray | None
    details: dict[str, Any]


class Optimizer:
    """Base of the method classes; build one with :class:`EPHE`, :class:`EPHEFull`,
    :class:`PGPE`, :class:`FD` or :class:`CMAES`, or restore one with :func:`from_json` or
    :func:`load`.

    One generation is one :meth:`ask` followed by one :meth:`tell`. Asking again before
    telling gives the same candidates; a rejected tell leaves the optimizer unchanged.
    Returns are maximised.
    """

    #: The method's name in the state file and TOML configs.
    method: ClassVar[str] = ""
    _state: _ephe.State

    def __init__(self, *, episode_seed: int = 0, **settings: Any) -> None:
        """Builds the optimizer of :attr:`method` from TOML-named settings.

        Args:
            episode_seed: root of the candidates' episode seeds (see :meth:`episode_seed`).
            **settings: the method's config keys; ``None`` values are left to the Rust
                defaults. Unknown keys and invalid values raise :class:`EpheError`.
        """
        if not self.method:
            raise TypeError(
                "Optimizer is abstract: use ephe.EPHE, EPHEFull, PGPE, FD or CMAES, "
                "or ephe.from_json / ephe.load for a saved state"
            )
        config: dict[str, Any] = {"method": self.method}
        for name, value in settings.items():
            if value is None:
                continue
            if name == "bounds":
                config[name] = _bounds(value)
            else:
                config[name] = setting(name, value)
        self._state = _ephe.State(config, _seed(episode_seed, "episode_seed"))

    @staticmethod
    def _wrap(state: _ephe.State) -> Optimizer:
        """The optimizer of the right class around a native state."""
        cls = _classes()[state.method]
        opt = cls.__new__(cls)
        opt._state = state
        return opt

    # --- ask/tell -------------------------------------------------------------------------

    def ask(self) -> np.ndarray:
        """The candidates of the current generation.

        Returns:
            A new, writable float64 array of shape (N, dim), one candidate per row: a copy,
            so changing it does not change the optimizer. Until :meth:`tell`, every call
            returns the same values. Candidate ``i`` should be evaluated with the episode
            seed ``seeds[i]`` (see :attr:`seeds`).
        """
        return self._state.ask()

    def tell(self, returns: Any) -> Report:
        """Takes one return per candidate, in the order of :meth:`ask`, and updates.

        Args:
            returns: any 1-D array-like of N real numbers (a list, a float32 or
                non-contiguous array, ...). Larger is better.

        Returns:
            The generation's :class:`Report`.

        Raises:
            EpheError: no pending ask, a wrong length or shape, a NaN or infinite return, a
                string or other non-number, or a return the method cannot use (EPHE with
                raw weights needs positive returns). The optimizer is then unchanged.
        """
        return self._state.tell(float_vector(returns, "the returns"))

    def episode_seed(
        self, candidate: int, *, attempt: int = 0, generation: int | None = None
    ) -> int:
        """The episode seed of ``candidate`` (what ``ephe ask`` and ``ephe drive`` hand out):
        ``ephe::seed::episode(root, generation, candidate, attempt)``. ``attempt`` and
        ``generation`` are keywords, so no call can swap them.

        Args:
            candidate: the candidate's index in its generation (its row in :meth:`ask`).
            attempt: 0 for the first evaluation; an invalid episode is evaluated again with
                the seed of the next attempt.
            generation: the generation; the current one when None.
        """
        g = self.generation if generation is None else generation
        return self._state.episode_seed(g, candidate, attempt)

    # --- what it holds --------------------------------------------------------------------

    @property
    def seeds(self) -> np.ndarray | None:
        """The episode seeds (uint64, attempt 0) of the pending candidates, row for row, or
        None when nothing is pending (call :meth:`ask` first)."""
        return self._state.seeds()

    @property
    def mean(self) -> np.ndarray:
        """The mean of the search distribution: the deterministic policy to deploy (a copy)."""
        return self._state.mean

    @property
    def std(self) -> np.ndarray | None:
        """The standard deviations (a copy), or None for finite differences."""
        return self._state.std

    @property
    def generation(self) -> int:
        """The current generation: the number of generations told so far."""
        return self._state.generation

    @property
    def population(self) -> int:
        """N, candidates per generation."""
        return self._state.population

    @property
    def dim(self) -> int:
        """The number of parameters."""
        return self._state.dim

    @property
    def pending(self) -> bool:
        """True when candidates have been asked for and not yet told."""
        return self._state.pending

    @property
    def last_report(self) -> Report | None:
        """The report of the last generation told, or None before the first."""
        return self._state.last_report

    @property
    def best(self) -> Best | None:
        """The best episode so far (a :class:`Best`), or None before the first tell."""
        d = self._state.best
        if d is None:
            return None
        return Best(float(d["return"]), np.asarray(d["params"]), int(d["generation"]), int(d["id"]))

    @property
    def progress(self) -> dict[str, Any] | None:
        """The loop's progress as :func:`ephe.optimize` (or ``ephe drive``) last recorded it
        in the state: ``generations``, ``episodes``, ``invalid_episodes``, ``best_return``,
        ``best_params``, ``best_generation``, ``recent_best`` (TolFun's history); None for
        a state no loop ran. ``generations`` counts the loop's generations, while
        :attr:`generation` counts every tell (by hand ones too). Read-only."""
        return self._state.progress

    @property
    def objective(self) -> Any:
        """The objective's own state as the state file holds it (what its ``state_dict()``
        returned after the last generation of :func:`ephe.optimize`, e.g. a
        :class:`ephe.gym.GymObjective`'s normaliser), or None. Read-only."""
        return self._state.objective

    @property
    def config(self) -> dict[str, Any]:
        """The config as the state file holds it (TOML keys, with ``method``)."""
        return self._state.config

    @property
    def root_seed(self) -> int:
        """The root of the episode seeds (``episode_seed`` at construction)."""
        return self._state.root_seed

    def status(self) -> dict[str, Any]:
        """What ``ephe status`` prints for this state, as a dict."""
        return self._state.status()

    # --- state that travels ---------------------------------------------------------------

    def to_json(self) -> str:
        """The state file's text, exactly as ``ephe init``/``tell`` write a ``.json`` state
        (``ephe ask`` records its candidates beside the state instead)."""
        return self._state.to_json()

    @classmethod
    def from_json(cls, text: str) -> Optimizer:
        """Restores an optimizer from a state file's text (checked as the CLI checks it).

        Args:
            text: what :meth:`to_json` or the CLI wrote. On a method class the state must be
                of that method; on :class:`Optimizer` any method is accepted.
        """
        return cls._check_class(Optimizer._wrap(_ephe.State.from_json(text)))

    def save(self, path: str | os.PathLike[str] | None = None, *, overwrite: bool = False) -> None:
        """Writes the state file at ``path`` atomically and durably (a temporary file in the
        same directory, fsync, rename), holding the CLI's lock ``<path>.lock`` meanwhile
        (or the lock :func:`ephe.open` holds).

        A symbolic link is written through to its target (the link stays), so every name
        of a state file reaches the same file and the same lock.

        A path ending in ``.cbor`` is written as CBOR (the same state, its matrices as raw
        bytes: smaller and faster to read and write for CMA-ES and ``EPHEFull`` with many
        parameters); any other as JSON. Loading reads either, whatever the name.

        Args:
            path: the state file; ``ephe status --state path`` reads it. Default: the file
                this optimizer was loaded from (or last saved to). Fails with
                :class:`EpheError` if an ``ephe`` command is working on it.
            overwrite: replace the file even if this optimizer was not read from it (it
                holds another run) or it changed since this optimizer loaded or saved it.
                Without it such a save is refused, so neither an older run nor a concurrent
                ``ephe tell`` is ever silently undone (load the file to continue from it).
        """
        self._state.save(None if path is None else os.fspath(path), overwrite)

    @property
    def path(self) -> str | None:
        """The resolved path of the state file this optimizer was loaded from or last saved
        to, or None."""
        p = self._state.path
        return None if p is None else os.fspath(p)

    @property
    def locked(self) -> bool:
        """True while this optimizer holds its state file's lock (from :func:`ephe.open`)."""
        return self._state.locked

    def release(self) -> None:
        """Releases the lock :func:`ephe.open` took (nothing without one)."""
        self._state.release()

    def __enter__(self) -> Optimizer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Optimizer:
        """Reads a state file (from :meth:`save`, ``ephe init`` or ``ephe drive``), JSON or
        CBOR.

        Args:
            path: the state file. On a method class the state must be of that method.
        """
        return cls._check_class(Optimizer._wrap(_ephe.State.load(os.fspath(path))))

    @classmethod
    def _check_class(cls, opt: Optimizer) -> Optimizer:
        if cls is not Optimizer and opt.method != cls.method:
            raise EpheError(
                f"the state is of method {opt.method!r}, not {cls.method!r}; "
                f"load it with ephe.{type(opt).__name__} or ephe.from_json / ephe.load"
            )
        return opt

    def copy(self) -> Optimizer:
        """An independent copy (same state, same next candidates)."""
        return Optimizer._wrap(self._state.copy())

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        """Pickles through the state file's JSON (Ray and multiprocessing need pickling)."""
        return (from_json, (self.to_json(),))

    def __copy__(self) -> Optimizer:
        return self.copy()

    def __deepcopy__(self, memo: dict[int, Any]) -> Optimizer:
        return self.copy()

    def __eq__(self, other: object) -> bool:
        """Equal when both hold the same state, value for value."""
        if not isinstance(other, Optimizer):
            return NotImplemented
        return self._state == other._state

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (
            f"ephe.{type(self).__name__}(dim={self.dim}, population={self.population}, "
            f"generation={self.generation})"
        )


def _bounds(value: Any) -> dict[str, Any]:
    """Box bounds as the Rust config reads them: ``{"lower": ..., "upper": ...}``, from a
    ``(lower, upper)`` pair or such a dict."""
    if isinstance(value, dict):
        if set(value) != {"lower", "upper"}:
            raise EpheError(f"bounds as a dict needs the keys lower and upper, got {sorted(value)}")
        lower, upper = value["lower"], value["upper"]
    elif isinstance(value, (tuple, list)) and len(value) == 2:
        lower, upper = value
    else:
        raise EpheError("bounds must be a pair (lower, upper) of numbers or per-parameter arrays")
    return {"lower": setting("bounds.lower", lower), "upper": setting("bounds.upper", upper)}


def _seed(value: int, name: str) -> int:
    """Checks a seed: an integer in 0..2**64."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise EpheError(f"{name} must be an integer in 0..2**64, got {value!r}")
    if not 0 <= int(value) < 2**64:
        raise EpheError(f"{name} must lie in 0..2**64, got {value}")
    return int(value)


class Restarts(Optimizer):
    """Restarts of another method: IPOP (``population_factor=2``, the default), BIPOP
    (``bipop=True``) or plain restarts (``population_factor=1``), each run started from the
    best run's final mean (``start="best"``) or the base's initial mean (``"initial"``),
    with the base's initial std (BIPOP's small runs: a smaller one).

    Batches keep the base's population N (a run of population f N updates every f
    batches); :attr:`mean` is the deployed mean, the best run's by its best generation's
    mean training return. See the Rust module ``ephe::restart``.
    """

    method = "restarts"

    def __init__(
        self,
        base: Optimizer,
        *,
        population_factor: int | None = None,
        max_restarts: int | None = None,
        min_std_ratio: float | None = None,
        patience: int | None = None,
        tol_fun: float | None = None,
        tol_fun_generations: int | None = None,
        start: str | None = None,
        bipop: bool | None = None,
        episode_seed: int = 0,
    ) -> None:
        """Builds restarts around ``base``, which gives the method and its first run.

        Args:
            base: an optimizer of any other method, as built (its config is used; a
                ``Restarts`` cannot be nested).
            population_factor: each run's population relative to the previous (default 2).
            max_restarts: at most this many restarts (default 9).
            min_std_ratio: restart when the largest std falls below this fraction of its
                start (default 1e-2; 0 turns it off).
            patience: restart after this many generations of a run without a better
                generation mean return (default off).
            tol_fun: restart when recent best returns span less than this (default off).
            tol_fun_generations: the window of ``tol_fun`` (default 10).
            start: ``"best"`` (default) or ``"initial"``: where a restarted run starts.
            bipop: alternate large (IPOP) and small runs by their episode budgets (BIPOP;
                default False).
            episode_seed: root of the candidates' episode seeds (default 0).
        """
        if not isinstance(base, Optimizer) or isinstance(base, Restarts):
            raise TypeError("base must be an ephe optimizer of another method (e.g. ephe.CMAES)")
        super().__init__(
            base=base.config,
            population_factor=population_factor,
            max_restarts=max_restarts,
            min_std_ratio=min_std_ratio,
            patience=patience,
            tol_fun=tol_fun,
            tol_fun_generations=tol_fun_generations,
            bipop=bipop,
            episode_seed=episode_seed,
            **({} if start is None else {"from": start}),
        )

    @property
    def restarts(self) -> int:
        """Restarts so far (the last report's count; 0 before the first tell)."""
        report = self.last_report
        return 0 if report is None else int(report.details.get("restarts", 0))


def _classes() -> dict[str, type[Optimizer]]:
    """Every method's class by its name: the generated ones (``_methods``) and Restarts."""
    from . import _methods

    classes = [getattr(_methods, name) for name in _methods.__all__] + [Restarts]
    return {c.method: c for c in classes}


def from_json(text: str) -> Optimizer:
    """Restores the optimizer of any method from a state file's text.

    Args:
        text: what :meth:`Optimizer.to_json`, ``ephe init``, ``ephe ask``/``tell`` or
            ``ephe drive`` wrote.
    """
    return Optimizer.from_json(text)


def load(path: str | os.PathLike[str]) -> Optimizer:
    """Reads the state file at ``path`` into the optimizer of its method.

    Args:
        path: a state file (from :meth:`Optimizer.save` or the CLI).
    """
    return Optimizer.load(path)


def open(path: str | os.PathLike[str], *, wait: bool = False) -> Optimizer:
    """Takes the state file's lock and reads it; the lock is held until the ``with`` block
    ends (or :meth:`Optimizer.release`), so no ``ephe`` command or other process can tell
    in between::

        with ephe.open("run.json") as opt:
            returns = evaluate(opt.ask())
            opt.tell(returns)
            opt.save()

    Args:
        path: a state file (from :meth:`Optimizer.save` or the CLI).
        wait: when another process holds the lock, wait for it instead of failing.
    """
    return Optimizer._wrap(_ephe.State.open(os.fspath(path), wait))
