"""The actor pool: a generation's episodes on Ray actors, each holding its environment.

Every task carries (parameters, episode seed); the actor builds its evaluator once, with the
user's factory, and runs ``evaluator(params, seed)``. A result is a return, an invalid
episode (the evaluator raised, returned None, NaN or an infinity) or a fault of the
infrastructure (the actor died, or gave no answer within the timeout), after which the
actor is replaced and the episode rerun with the same seed.
"""

from __future__ import annotations

import atexit
import math
import os
import secrets
import sys
import tempfile
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

#: The factory of an actor's evaluator: called once per actor, on the actor.
Factory = Callable[[], Callable[[np.ndarray, int], Optional[float]]]

_LOCAL_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}


class PoolError(RuntimeError):
    """The pool cannot go on: the factory failed, or too many actors died or hung."""


def import_ray(local: bool) -> Any:
    """Imports ray; for a local cluster first sets what keeps every listener on loopback.

    ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` (read when ray is imported) makes a local Ray
    bind its services to 127.0.0.1 only; ``RAY_USAGE_STATS_ENABLED=0`` keeps it from
    reporting usage. Both are set only if the user has not set them.

    Args:
        local: the caller will start a local cluster (not join one).

    Raises:
        ImportError: ray is not installed (``pip install "ephe[ray]"``).
        PoolError: ray was already imported without the loopback setting and a local
            cluster is wanted (it would listen on the machine's routable address).
    """
    already = "ray" in sys.modules
    if local and not already:
        for k, v in _LOCAL_ENV.items():
            os.environ.setdefault(k, v)
    try:
        import ray
        from ray._private import ray_constants
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            "ephe.ray needs ray: pip install 'ray>=2.9' (or install ephe with the [ray] extra)"
        ) from e
    if local and ray_constants.ENABLE_RAY_CLUSTER and not ray.is_initialized():
        raise PoolError(
            "ray was imported before ephe.ray without RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0, so "
            "a local cluster would listen on this machine's routable address; import ephe.ray "
            "first, or set the variable before importing ray, or start a cluster yourself "
            "(ray start --head) and pass its address"
        )
    return ray


#: The token file init_local made (its path, and its private directory), or None.
_token: tuple[Path, Path] | None = None


def _new_token_file(parent: str | os.PathLike[str] | None = None) -> Path:
    """Writes a fresh token to ``<new private directory>/auth_token`` and returns its path.

    The directory comes from ``mkdtemp`` (mode 0700, a name nobody can guess), and the file
    is created with ``O_EXCL | O_NOFOLLOW`` (mode 0600), so neither a planted symlink nor a
    pre-created, readable file can receive the token. :func:`_remove_token_file` deletes
    both (at :func:`shutdown_local`, at the next :func:`init_local`, at the latest at exit).

    Args:
        parent: where the directory goes (created if missing; default: the system's
            temporary directory).
    """
    global _token
    if parent is not None:
        Path(parent).mkdir(parents=True, exist_ok=True)
    folder = Path(tempfile.mkdtemp(prefix="ephe-ray-", dir=parent))
    path = folder / "auth_token"
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(path, flags, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(32))
    _token = (path, folder)
    return path


def _remove_token_file() -> None:
    """Deletes the token file of :func:`_new_token_file` and its directory, if still there,
    and unsets ``RAY_AUTH_TOKEN_PATH`` if it names that file."""
    global _token
    if _token is None:
        return
    path, folder = _token
    _token = None
    if os.environ.get("RAY_AUTH_TOKEN_PATH") == str(path):
        del os.environ["RAY_AUTH_TOKEN_PATH"]
    for remove, target in ((os.unlink, path), (os.rmdir, folder)):
        try:
            remove(target)  # neither follows a link
        except OSError:
            pass


# Registered before ray is imported (it imports lazily), so that at exit it runs after
# ray's own shutdown handler: a session that was never shut down leaves no token behind.
atexit.register(_remove_token_file)


def init_local(num_cpus: int | None = None, temp_dir: str | os.PathLike[str] | None = None) -> Any:
    """Starts a private, loopback-only Ray cluster in this process (``ray.init``).

    No dashboard, every listener on 127.0.0.1, and the token of Ray's authentication in a
    file of the session (``RAY_AUTH_TOKEN_PATH``, unless set) instead of ``~/.ray``: a new
    private directory (0700) holding the file (0600), deleted by :func:`shutdown_local`
    (after ``ray.shutdown()`` alone, at the next ``init_local`` or at exit).

    Args:
        num_cpus: CPUs the cluster offers (default: the machine's).
        temp_dir: Ray's session folder (default: Ray's, under /tmp/ray); the token's
            directory goes there too (default: the system's temporary directory).

    Returns:
        The ``ray`` module.
    """
    ray = import_ray(local=True)
    if ray.is_initialized():
        return ray
    current = os.environ.get("RAY_AUTH_TOKEN_PATH")
    if current is None or (_token is not None and current == str(_token[0])):
        _remove_token_file()  # a previous session's, if any
        os.environ["RAY_AUTH_TOKEN_PATH"] = str(_new_token_file(temp_dir))
    ray.init(
        num_cpus=num_cpus,
        include_dashboard=False,
        _temp_dir=None if temp_dir is None else os.fspath(temp_dir),
        logging_level="ERROR",
        log_to_driver=True,
    )
    return ray


def shutdown_local() -> None:
    """Stops the Ray of :func:`init_local` (``ray.shutdown()``) and deletes its token file
    and the file's directory."""
    ray = import_ray(local=False)
    try:
        ray.shutdown()
    finally:
        _remove_token_file()


def _moments(batch: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """(n, mean, m2) of a batch of observations, computed as RunningNormalizer.update does."""
    mean = batch.mean(axis=0)
    return batch.shape[0], mean, ((batch - mean) ** 2).sum(axis=0)


def _normalizer_of(obj: Any) -> Any:
    """The evaluator's :class:`ephe.gym.RunningNormalizer`, or None."""
    norm = getattr(obj, "normalizer", None)
    if norm is None or not hasattr(norm, "load_state_dict") or not hasattr(norm, "_pending"):
        return None
    return norm


class _Worker:
    """The actor's body: one evaluator, built once, reused for every episode."""

    def __init__(self, make: Factory) -> None:
        self.obj = make()
        self.norm = _normalizer_of(self.obj)
        self.version = -1

    def ready(self) -> dict[str, Any]:
        """The actor's pid and its evaluator's initial normaliser (or None)."""
        return {
            "pid": os.getpid(),
            "normalizer": None if self.norm is None else self.norm.state_dict(),
        }

    def evaluate_many(
        self,
        params: np.ndarray,
        seeds: list[int],
        norm: tuple[int, dict[str, Any]] | None,
        record: bool,
    ) -> list[tuple[float | None, str, list[tuple[int, np.ndarray, np.ndarray]]]]:
        """Several evaluations in one task (rows of ``params`` with ``seeds``), in order."""
        return [
            self.evaluate(p, s, norm if j == 0 else None, record)
            for j, (p, s) in enumerate(zip(params, seeds))
        ]

    def evaluate(
        self, params: np.ndarray, seed: int, norm: tuple[int, dict[str, Any]] | None, record: bool
    ) -> tuple[float | None, str, list[tuple[int, np.ndarray, np.ndarray]]]:
        """One evaluation: (return or None, reason if invalid, observation moments)."""
        if self.norm is not None:
            if norm is not None and norm[0] != self.version:
                # load_state_dict freezes the loaded statistics alone (the identity for an
                # initial, empty state), so a reset to the initial state resets.
                self.norm.load_state_dict(norm[1])
                self.version = norm[0]
            self.norm._pending = []
        try:
            value = self.obj(params, int(seed))
        except Exception as e:
            return None, f"{type(e).__name__}: {e}", []
        if value is None:
            return None, "returned None", []
        try:
            value = float(value)
        except (TypeError, ValueError):
            return None, f"returned {value!r}, not a number", []
        if not math.isfinite(value):
            return None, f"returned {value}", []
        moments = []
        if self.norm is not None:
            if record:
                moments = [_moments(b) for b in self.norm._pending]
            self.norm._pending = []
        return value, "", moments


@dataclass
class _Slot:
    """One actor of the pool and what it does."""

    actor: Any
    ready_ref: Any = None  # the pending ready() call of a new actor
    started: float = 0.0
    tasks: deque[tuple[Any, list[int]]] = field(default_factory=deque)  # (ref, rows), in order
    head_start: float = 0.0  # when the first task of ``tasks`` started (at the latest)
    pid: int | None = None
    version: int = -1  # the normaliser version it was last sent


@dataclass
class Outcome:
    """One evaluation as the pool returns it."""

    value: float | None
    reason: str = ""
    moments: list[tuple[int, np.ndarray, np.ndarray]] | None = None


class ActorPool:
    """A pool of Ray actors, each with its own evaluator built by ``make``.

    ``make()`` runs once on each actor and returns the evaluator, a callable
    ``evaluator(params, seed) -> float | None`` (an :class:`ephe.gym.GymObjective`, or any
    function of yours). Each episode is one task with its parameters and its episode seed,
    so the returns do not depend on which actor ran it, in which order, or how often. Up to
    ``inflight`` tasks are queued on each actor (2 by default: the next episode is already
    there when one ends, which hides Ray's round trip; 1 hands out work as ``ephe drive``
    does, one request per evaluator). With ``chunk`` > 1 a task carries up to that many
    episodes (for episodes of a few milliseconds, where the driver's cost per task, about
    1 ms of CPU, would otherwise take a core from the actors).

    Faults, the rules of ``ephe drive``:

    - an actor that dies (its process, or its node) is replaced, and its episode rerun with
      the same seed; an actor that gives no answer within ``timeout`` seconds is killed and
      replaced the same way (``on_timeout="restart"``). More than ``max_restarts``
      replacements in the pool's life raise :class:`PoolError`;
    - with ``on_timeout="invalid"`` a timed-out episode is instead an invalid episode (the
      generation loop retries it with the next attempt's seed);
    - an evaluator that raises, returns None, NaN or an infinity gives an invalid episode:
      :func:`ephe.ray.optimize` retries it with the next attempt's seed and never tells it.

    If the evaluator has a ``normalizer`` (a :class:`ephe.gym.RunningNormalizer`), the
    pool keeps the master copy: each actor sends back the moments of its episode's
    observations, which the pool merges in candidate order at the end of a generation, and
    every actor is sent the frozen statistics before its next episode; the returns are then
    those of the same objective evaluated in-process.

    Use it as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        make: Factory,
        actors: int | None = None,
        *,
        timeout: float | None = None,
        on_timeout: str = "restart",
        max_restarts: int | None = None,
        startup_timeout: float = 300.0,
        num_cpus: float = 1.0,
        inflight: int = 2,
        chunk: int = 1,
        actor_options: dict[str, Any] | None = None,
    ) -> None:
        """Starts the actors (on the Ray cluster this process is connected to).

        Args:
            make: builds the evaluator; it runs on each actor (Ray pickles it with
                cloudpickle, so a lambda or closure works).
            actors: the number of actors; default: the cluster's CPUs / ``num_cpus``.
            timeout: seconds an episode may take before its actor is replaced (None: no
                limit).
            on_timeout: "restart" (rerun with the same seed, as ``ephe drive``) or
                "invalid" (an invalid episode, retried with the next attempt's seed).
            max_restarts: actor replacements allowed in the pool's life (default: 3 per
                actor).
            startup_timeout: seconds an actor may take to start and build its evaluator.
            num_cpus: CPUs Ray reserves for each actor.
            inflight: tasks queued on an actor at a time (>= 1). A timeout runs from when
                the task before it was seen to end, so it never fires early.
            chunk: episodes per task (>= 1). A task's timeout is ``timeout`` times its
                episodes; with ``chunk`` > 1 a timed-out task is rerun with the same seeds
                (``on_timeout="invalid"`` needs ``chunk=1``: which episode hung is unknown).
            actor_options: more options for ``ActorClass.options`` (e.g. resources).

        Raises:
            PoolError: Ray is not initialised, or a setting is invalid.
        """
        ray = import_ray(local=False)
        if not ray.is_initialized():
            raise PoolError(
                "Ray is not initialised: call ephe.ray.init_local() or ray.init(address=...)"
            )
        if on_timeout not in ("restart", "invalid"):
            raise PoolError(f"on_timeout must be 'restart' or 'invalid', got {on_timeout!r}")
        if timeout is not None and not timeout > 0:
            raise PoolError(f"timeout must be > 0 seconds, got {timeout}")
        self._ray = ray
        if actors is None:
            cpus = ray.cluster_resources().get("CPU", 1.0)
            actors = max(1, int(cpus // num_cpus))
        if actors < 1:
            raise PoolError(f"actors must be >= 1, got {actors}")
        if inflight < 1:
            raise PoolError(f"inflight must be >= 1, got {inflight}")
        self.inflight = inflight
        if chunk < 1:
            raise PoolError(f"chunk must be >= 1, got {chunk}")
        if chunk > 1 and on_timeout == "invalid":
            raise PoolError("on_timeout='invalid' needs chunk=1 (which episode hung is unknown)")
        self.chunk = chunk
        self.make = make
        self.timeout = timeout
        self.on_timeout = on_timeout
        self.max_restarts = 3 * actors if max_restarts is None else max_restarts
        self.startup_timeout = startup_timeout
        self.restarts = 0
        self.episodes = 0
        self._options = {"num_cpus": num_cpus, "max_restarts": 0, **(actor_options or {})}
        self._cls = ray.remote(_Worker)
        self.normalizer: Any = None
        self._initial_norm: dict[str, Any] | None = None
        self.norm_version = 0
        self.slots = [self._spawn() for _ in range(actors)]
        self._closed = False

    # --- actors ---------------------------------------------------------------------------

    def _spawn(self) -> _Slot:
        actor = self._cls.options(**self._options).remote(self.make)
        return _Slot(actor=actor, ready_ref=actor.ready.remote(), started=time.monotonic())

    def _replace(self, i: int, why: str) -> None:
        self.restarts += 1
        old = self.slots[i]
        try:
            self._ray.kill(old.actor, no_restart=True)
        except Exception:  # already dead
            pass
        if self.restarts > self.max_restarts:
            raise PoolError(
                f"{why}; {self.restarts} actor replacements exceed max_restarts="
                f"{self.max_restarts}; raise it, or find why the actors die or hang"
            )
        self.slots[i] = self._spawn()

    @property
    def actors(self) -> list[Any]:
        """The actor handles, one per slot (e.g. for ``ray.kill``)."""
        return [s.actor for s in self.slots]

    def pids(self) -> list[int | None]:
        """The pid of each actor's process once it has started (None before)."""
        return [s.pid for s in self.slots]

    def wait_ready(self) -> None:
        """Blocks until every actor has built its evaluator."""
        for i in range(len(self.slots)):
            while self.slots[i].ready_ref is not None:
                self._poll(1.0, [], [])

    # --- evaluation -----------------------------------------------------------------------

    def evaluate(
        self,
        params: np.ndarray,
        seeds: Any,
        *,
        record: bool = True,
        on_result: Callable[[int], None] | None = None,
    ) -> list[Outcome]:
        """Evaluates row ``k`` of ``params`` with seed ``seeds[k]``, on whichever actor is free.

        Args:
            params: (M, dim) parameters.
            seeds: M episode seeds.
            record: merge the observations into the normaliser at :meth:`end_generation`
                (False for evaluations of the mean that are not the generation's).
            on_result: called with the row of each result as it arrives (progress).

        Returns:
            One :class:`Outcome` per row, in row order.

        Raises:
            PoolError: the factory failed, or more than ``max_restarts`` replacements.
        """
        params = np.asarray(params, dtype=np.float64)
        seeds = [int(s) for s in seeds]
        queue: deque[int] = deque(range(len(seeds)))
        results: list[Outcome | None] = [None] * len(seeds)
        norm = None if self.normalizer is None else (self.norm_version, self.normalizer)
        while any(r is None for r in results):
            for _ in range(self.inflight):  # round robin: one task per actor and turn
                for slot in self.slots:
                    if slot.ready_ref is None and len(slot.tasks) < self.inflight and queue:
                        rows = [queue.popleft() for _ in range(min(self.chunk, len(queue)))]
                        send = None
                        if norm is not None and slot.version != norm[0]:
                            send = (norm[0], norm[1].state_dict())
                            slot.version = norm[0]
                        ref = slot.actor.evaluate_many.remote(
                            params[rows], [seeds[k] for k in rows], send, record
                        )
                        if not slot.tasks:
                            slot.head_start = time.monotonic()
                        slot.tasks.append((ref, rows))
            self._poll(self._wait_time(), queue, results, on_result)
        return [r for r in results if r is not None]

    def _wait_time(self) -> float:
        now = time.monotonic()
        deadlines = [s.started + self.startup_timeout for s in self.slots if s.ready_ref]
        if self.timeout is not None:
            deadlines += [self._deadline(s) for s in self.slots if s.tasks]
        return max(0.0, min(deadlines, default=now + 1.0) - now)

    def _deadline(self, s: _Slot) -> float:
        assert self.timeout is not None
        return s.head_start + self.timeout * len(s.tasks[0][1])

    def _poll(
        self,
        wait: float,
        queue: deque[int],
        results: list[Outcome | None],
        on_result: Callable[[int], None] | None = None,
    ) -> None:
        ray = self._ray
        refs = {}
        for i, s in enumerate(self.slots):
            if s.ready_ref is not None:
                refs[s.ready_ref] = (i, True)
            for ref, _ in s.tasks:
                refs[ref] = (i, False)
        if not refs:
            return
        done, _ = ray.wait(list(refs), num_returns=1, timeout=wait)
        if done:
            done, _ = ray.wait(list(refs), num_returns=len(refs), timeout=0)
        faults = (ray.exceptions.RayActorError, ray.exceptions.WorkerCrashedError)
        for ref in done:
            i, is_ready = refs[ref]
            slot = self.slots[i]
            if is_ready:
                slot.ready_ref = None
                try:
                    info = ray.get(ref)
                except faults as e:
                    if "creation task" in str(e):
                        last = [x for x in str(e).splitlines() if x.strip()][-1].strip()
                        raise PoolError(
                            f"the evaluator factory failed on actor {i}: {last} (the "
                            "traceback is this error's cause)"
                        ) from e
                    self._replace(i, f"actor {i} died while starting ({type(e).__name__})")
                    continue
                except ray.exceptions.RayTaskError as e:
                    raise PoolError(f"the evaluator factory failed on actor {i}: {e}") from e
                slot.pid = info["pid"]
                if self._initial_norm is None and info["normalizer"] is not None:
                    self._initial_norm = info["normalizer"]
                    if self.normalizer is None:
                        self._init_normalizer(info["normalizer"])
                continue
            tasks = dict(slot.tasks)
            if ref not in tasks:
                continue  # a task of an actor replaced meanwhile
            rows = tasks[ref]
            try:
                answers = ray.get(ref)
            except faults as e:
                queue.extendleft(reversed([k for _, rs in slot.tasks for k in rs]))
                slot.tasks.clear()
                self._replace(i, f"actor {i} died evaluating a candidate ({type(e).__name__})")
                continue
            if slot.tasks[0][0] == ref:
                slot.head_start = time.monotonic()  # the next task started by now
            slot.tasks = deque(t for t in slot.tasks if t[0] != ref)
            for k, (value, reason, moments) in zip(rows, answers):
                self.episodes += 1
                results[k] = Outcome(value, reason, moments)
                if on_result is not None:
                    on_result(k)
        now = time.monotonic()
        for i, s in enumerate(self.slots):
            if s.ready_ref is not None and now >= s.started + self.startup_timeout:
                self._replace(i, f"actor {i} did not start within {self.startup_timeout} s")
            elif s.tasks and self.timeout is not None and now >= self._deadline(s):
                head = s.tasks[0][1]
                k = head[0]
                later = [r for _, rs in list(s.tasks)[1:] for r in rs]  # never started
                s.tasks.clear()
                queue.extendleft(reversed(later))
                why = f"actor {i} gave no answer within {self.timeout} s (timeout)"
                if self.on_timeout == "invalid":
                    self.restarts -= 1  # an invalid episode, not a fault: not counted
                    took = now - s.head_start
                    results[k] = Outcome(None, f"timed out after {took:.3g} s", [])
                    self.episodes += 1
                    if on_result is not None:
                        on_result(k)
                else:
                    queue.extendleft(reversed(head))  # rerun with the same seeds
                self._replace(i, why)

    # --- the normaliser -------------------------------------------------------------------

    def _init_normalizer(self, state: dict[str, Any]) -> None:
        from ..gym import RunningNormalizer

        norm = RunningNormalizer(len(state["mean"]))
        norm.load_state_dict(state)
        self.normalizer = norm

    def merge(self, outcomes: list[Outcome]) -> None:
        """Adds the observation moments of valid ``outcomes`` (in order) to the normaliser
        (merged as :meth:`RunningNormalizer.update` does; frozen only by
        :meth:`end_generation`)."""
        norm = self.normalizer
        if norm is None:
            return
        for o in outcomes:
            for n, mean, m2 in o.moments or []:
                total = norm.count + n
                delta = mean - norm.mean
                norm.mean = norm.mean + delta * (n / total)
                norm.m2 = norm.m2 + m2 + delta**2 * (norm.count * n / total)
                norm.count = total

    def end_generation(self) -> None:
        """Freezes the normaliser's statistics for the next generation (sent to the actors
        with their next episode)."""
        if self.normalizer is not None:
            self.normalizer.update()
            self.norm_version += 1

    def normalizer_state(self) -> dict[str, Any] | None:
        """The normaliser's statistics (to checkpoint), or None without one."""
        return None if self.normalizer is None else self.normalizer.state_dict()

    def load_normalizer(self, state: dict[str, Any] | None) -> None:
        """Restores the statistics of :meth:`normalizer_state` (on resume); None resets them
        to the evaluators' initial ones (a new run)."""
        if state is None:
            if self.normalizer is None:
                return
            state = self._initial_norm
            if state is None:  # not known yet: the first actor to start will set it
                self.normalizer = None
                self.norm_version += 1
                return
        self._init_normalizer(state)
        self.norm_version += 1

    # --- the end --------------------------------------------------------------------------

    def close(self) -> None:
        """Kills the actors (the cluster stays up)."""
        if self._closed:
            return
        self._closed = True
        for s in self.slots:
            try:
                self._ray.kill(s.actor, no_restart=True)
            except Exception:  # already gone
                pass

    def __enter__(self) -> ActorPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
