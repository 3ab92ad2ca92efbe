"""A gymnasium adapter: any gymnasium environment as an objective for :func:`ephe.optimize`.

Needs the optional dependency (``pip install "./crates/ephe-py[gym]"``)::

    import ephe
    from ephe.gym import GymObjective

    objective = GymObjective("CartPole-v1")                 # linear policy, normalised obs
    opt = ephe.EPHE(initial_mean=[0.0] * objective.dim, initial_std=1.0, seed=1)
    result = ephe.optimize(objective, opt, generations=30, target=500)
    policy = objective.policy(opt.mean)                    # obs -> action, for deployment

- :class:`LinearPolicy`: ``a = W obs + b``, clipped to the bounds of a continuous (Box)
  action space, or the argmax over the rows for a discrete one.
- :class:`RunningNormalizer`: running mean and std of the observations; the statistics used
  to normalise are frozen during a generation and updated from its observations only at
  its end (``end_generation``), so that every candidate of a generation sees the same
  normaliser and the returns do not depend on the order of evaluation.
- :class:`GymObjective`: ``objective(params, seed)`` runs an episode with
  ``env.reset(seed=seed)``, the candidate's episode seed.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
import warnings
from typing import Any, Callable

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as e:  # pragma: no cover - depends on the environment
    raise ImportError(
        "ephe.gym needs gymnasium: pip install 'gymnasium>=1.0' "
        "(or install ephe with the [gym] extra)"
    ) from e

from .._convert import float_vector
from .._ephe import EpheError

#: A :class:`GymObjective` that records more episodes than this without an
#: ``end_generation()`` warns once (a hand-written ask/tell loop that forgot it).
UPDATE_WARNING_EPISODES = 1000


class RunningNormalizer:
    """Running mean and standard deviation of observations, frozen between updates.

    :meth:`normalize` uses the statistics as of the last :meth:`update`; :meth:`record`
    only collects observations, which :meth:`update` merges in the order they were
    recorded. Before any update the normaliser is the identity (mean 0, std 1).
    """

    def __init__(self, size: int, clip: float = 10.0, epsilon: float = 1e-8) -> None:
        """A normaliser for observations of ``size`` components.

        Args:
            size: the number of observation components.
            clip: normalised values are clipped to [-clip, clip].
            epsilon: added to the variance before the square root.
        """
        self.size = size
        self.clip = clip
        self.epsilon = epsilon
        self.count = 0
        self.mean = np.zeros(size)
        self.m2 = np.zeros(size)
        self._frozen_mean = np.zeros(size)
        self._frozen_std = np.ones(size)
        self._frozen_var = np.ones(size)
        self._frozen_count = 0
        self._pending: list[np.ndarray] = []

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """``obs`` normalised by the frozen statistics, clipped.

        Args:
            obs: one observation (``size`` components).
        """
        z = (obs - self._frozen_mean) / self._frozen_std
        return np.clip(z, -self.clip, self.clip)

    def record(self, observations: np.ndarray) -> None:
        """Collects observations for the next :meth:`update` (they change nothing yet).

        Args:
            observations: an array of shape (T, size).
        """
        if len(observations):
            self._pending.append(np.asarray(observations, dtype=np.float64))

    def update(self) -> None:
        """Merges the recorded observations (Chan et al.'s parallel update) and freezes the
        new statistics for the next generation."""
        for batch in self._pending:
            n = batch.shape[0]
            mean = batch.mean(axis=0)
            m2 = ((batch - mean) ** 2).sum(axis=0)
            total = self.count + n
            delta = mean - self.mean
            self.mean = self.mean + delta * (n / total)
            self.m2 = self.m2 + m2 + delta**2 * (self.count * n / total)
            self.count = total
        self._pending = []
        self._freeze()

    def _freeze(self) -> None:
        """Freezes the current statistics; with at most one observation, the identity."""
        if self.count > 1:
            self._frozen_mean = self.mean.copy()
            self._frozen_var = self.m2 / self.count
            self._frozen_std = np.sqrt(self._frozen_var + self.epsilon)
        else:
            self._frozen_mean = np.zeros(self.size)
            self._frozen_var = np.ones(self.size)
            self._frozen_std = np.ones(self.size)
        self._frozen_count = self.count

    def frozen(self) -> dict[str, Any]:
        """The statistics :meth:`normalize` uses now, as plain Python values: ``mean``,
        ``var`` (the population variance, 1 for the identity), ``std``
        (``sqrt(var + epsilon)``, what observations are divided by), ``count`` (the
        observations they were computed from), ``clip`` and ``epsilon``. This is what a
        :class:`Policy` artifact stores."""
        return {
            "mean": self._frozen_mean.tolist(),
            "var": self._frozen_var.tolist(),
            "std": self._frozen_std.tolist(),
            "count": self._frozen_count,
            "clip": self.clip,
            "epsilon": self.epsilon,
        }

    def state_dict(self) -> dict[str, Any]:
        """The statistics as plain Python values (to checkpoint beside a state file)."""
        return {
            "count": self.count,
            "mean": self.mean.tolist(),
            "m2": self.m2.tolist(),
            "clip": self.clip,
            "epsilon": self.epsilon,
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restores what :meth:`state_dict` returned (and freezes it).

        Args:
            d: a dict from :meth:`state_dict`.
        """
        self.count = int(d["count"])
        self.mean = np.asarray(d["mean"], dtype=np.float64)
        self.m2 = np.asarray(d["m2"], dtype=np.float64)
        self.clip = float(d["clip"])
        self.epsilon = float(d["epsilon"])
        self._pending = []
        # Frozen from the loaded statistics alone: loading an empty or one-observation
        # state gives the identity, not whatever this normaliser had frozen before.
        self._freeze()


class LinearPolicy:
    """A linear policy for a flat Box observation space and a Box or Discrete action space.

    The parameters are one row ``[W_k, b_k]`` (observation weights, then a bias) per action
    component (Box) or per action (Discrete), flattened row by row: ``dim = rows * (obs + 1)``.
    Box actions are ``clip(W obs + b, low, high)``; discrete actions are the argmax of
    ``W obs + b`` (the first on ties), offset by the space's ``start``.
    """

    def __init__(
        self, observation_space: spaces.Space[Any], action_space: spaces.Space[Any]
    ) -> None:
        """A policy for these spaces.

        Args:
            observation_space: a :class:`gymnasium.spaces.Box` (flattened if not 1-D).
            action_space: a :class:`gymnasium.spaces.Box` or :class:`gymnasium.spaces.Discrete`.

        Raises:
            TypeError: another kind of space.
        """
        if not isinstance(observation_space, spaces.Box):
            raise TypeError(
                f"LinearPolicy needs a Box observation space, got {observation_space}; "
                "wrap the environment (e.g. gymnasium.wrappers.FlattenObservation)"
            )
        self.obs_size = int(np.prod(observation_space.shape))
        if isinstance(action_space, spaces.Discrete):
            self.discrete = True
            self.rows = int(action_space.n)
            self.start = int(action_space.start)
            self.low: np.ndarray | None = None
            self.high: np.ndarray | None = None
            self.action_shape: tuple[int, ...] = ()
        elif isinstance(action_space, spaces.Box):
            self.discrete = False
            self.rows = int(np.prod(action_space.shape))
            self.start = 0
            self.low = np.asarray(action_space.low, dtype=np.float64).ravel()
            self.high = np.asarray(action_space.high, dtype=np.float64).ravel()
            self.action_shape = tuple(action_space.shape)
        else:
            raise TypeError(
                f"LinearPolicy needs a Box or Discrete action space, got {action_space}"
            )

    @property
    def dim(self) -> int:
        """The number of parameters: rows * (observation size + 1)."""
        return self.rows * (self.obs_size + 1)

    def weights(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(W, b) from a parameter vector.

        Args:
            params: a vector of :attr:`dim` values.
        """
        p = float_vector(params, "params")
        if p.shape[0] != self.dim:
            raise ValueError(
                f"the linear policy takes {self.dim} parameters "
                f"({self.rows} rows of {self.obs_size} weights and a bias), got {p.shape[0]}"
            )
        m = p.reshape(self.rows, self.obs_size + 1)
        return m[:, :-1], m[:, -1]

    def act(self, w: np.ndarray, b: np.ndarray, obs: np.ndarray) -> Any:
        """The action for a (normalised, flat) observation.

        Args:
            w: the weights from :meth:`weights`.
            b: the biases from :meth:`weights`.
            obs: the observation, flattened.
        """
        y = w @ obs + b
        if self.discrete:
            return int(np.argmax(y)) + self.start
        return np.clip(y, self.low, self.high).reshape(self.action_shape)


class GymObjective:
    """A gymnasium environment and a :class:`LinearPolicy` as an objective.

    Call it as ``objective(params, seed)`` (what :func:`ephe.optimize` does): it runs
    ``episodes`` episodes, the first with ``env.reset(seed=seed)`` and episode ``k`` with
    ``seed + k``, and returns the mean of their undiscounted returns. With ``normalize``,
    observations are normalised by a :class:`RunningNormalizer` whose statistics are frozen
    during a generation; :func:`ephe.optimize` calls :meth:`end_generation` after each one.
    For a given sequence of calls the returns are deterministic. :meth:`state_dict` and
    :meth:`load_state_dict` carry the normaliser: :func:`ephe.optimize` keeps it in the
    state file (its ``objective`` section), so a checkpoint resumes it exactly.
    """

    def __init__(
        self,
        env: str | Callable[[], gymnasium.Env[Any, Any]],
        *,
        normalize: bool = True,
        episodes: int = 1,
        max_steps: int | None = None,
        train_reward_offset: float = 0.0,
        **make_kwargs: Any,
    ) -> None:
        """An objective on ``env``.

        Args:
            env: a gymnasium id (e.g. "CartPole-v1", made with ``gymnasium.make(env,
                **make_kwargs)``) or a function returning an environment.
            normalize: normalise observations by running statistics.
            episodes: episodes per evaluation (their mean return is the objective).
            max_steps: stop an episode after this many steps (besides the environment's
                own time limit).
            train_reward_offset: subtracted from every step's reward of the training
                episodes (the candidates the optimizer is told), never from
                :meth:`evaluate_policy`'s: the ARS paper's removal of Hopper's and
                Walker2d's survival bonus (their ``healthy_reward``, 1) is 1.0.
            **make_kwargs: passed to ``gymnasium.make``.
        """
        self.env = gymnasium.make(env, **make_kwargs) if isinstance(env, str) else env()
        spec = getattr(self.env, "spec", None)
        #: The environment's id (None for a factory's environment without a spec).
        self.env_id: str | None = env if isinstance(env, str) else getattr(spec, "id", None)
        #: The keywords given to ``gymnasium.make`` (stored in a saved policy).
        self.make_kwargs: dict[str, Any] = dict(make_kwargs) if isinstance(env, str) else {}
        self.linear = LinearPolicy(self.env.observation_space, self.env.action_space)
        size = self.linear.obs_size
        self.normalizer: RunningNormalizer | None = RunningNormalizer(size) if normalize else None
        if episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {episodes}")
        self.episodes = episodes
        self.max_steps = max_steps
        if not math.isfinite(train_reward_offset):
            raise ValueError(f"train_reward_offset must be finite, got {train_reward_offset}")
        self.train_reward_offset = float(train_reward_offset)
        self._recorded = 0  # episodes recorded since the normaliser's last update
        self._warned = False

    @property
    def dim(self) -> int:
        """The number of policy parameters."""
        return self.linear.dim

    def rollout(
        self, params: Any, seed: int, *, record: bool = True, reward_offset: float = 0.0
    ) -> float:
        """The return of one episode from ``env.reset(seed=seed)``.

        Args:
            params: the policy parameters (:attr:`dim` values).
            seed: the episode seed.
            record: collect the observations for the normaliser's next update.
            reward_offset: subtracted from every step's reward.
        """
        w, b = self.linear.weights(params)
        norm = self.normalizer

        def act(obs: np.ndarray) -> Any:
            return self.linear.act(w, b, obs if norm is None else norm.normalize(obs))

        total, seen = _episode(self.env, act, seed, self.max_steps)
        if reward_offset:
            total -= reward_offset * len(seen)  # one observation per step taken
        if record and norm is not None:
            norm.record(np.stack(seen))
            self._recorded += 1
            if self._recorded > UPDATE_WARNING_EPISODES and not self._warned:
                self._warned = True
                warnings.warn(
                    f"GymObjective recorded {self._recorded} episodes without "
                    "end_generation(): its normaliser keeps its old statistics and the "
                    "recorded observations pile up in memory; call objective.end_generation() "
                    "after each tell (ephe.optimize does), or pass normalize=False",
                    RuntimeWarning,
                    stacklevel=3,
                )
        return total

    def __call__(self, params: np.ndarray, seed: int) -> float:
        """The mean return of :attr:`episodes` episodes (see the class doc).

        Args:
            params: the policy parameters.
            seed: the candidate's episode seed.
        """
        offset = self.train_reward_offset
        total = sum(
            self.rollout(params, (int(seed) + k) % 2**64, reward_offset=offset)
            for k in range(self.episodes)
        )
        return total / self.episodes

    def evaluate_policy(self, params: Any, seeds: Any) -> list[float]:
        """The returns of one episode per seed with ``params``, the normaliser frozen and
        the observations not recorded: what :func:`ephe.optimize` calls to evaluate the
        mean (``eval_every``), so an evaluation never changes the training.

        Args:
            params: the policy parameters.
            seeds: the episode seeds (``env.reset(seed=seed)``).
        """
        return [self.rollout(params, int(s), record=False) for s in seeds]

    def end_generation(self) -> None:
        """Updates the normaliser from the generation's observations (called by
        :func:`ephe.optimize` after each told generation)."""
        if self.normalizer is not None:
            self.normalizer.update()
        self._recorded = 0

    def state_dict(self) -> dict[str, Any]:
        """The objective's own state as plain data: ``{"normalizer": ...}`` (the
        normaliser's :meth:`RunningNormalizer.state_dict`, or None without one).
        :func:`ephe.optimize` stores it in the state file's ``objective`` section after each
        generation, so that a checkpoint resumes the normaliser exactly."""
        return {"normalizer": None if self.normalizer is None else self.normalizer.state_dict()}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restores what :meth:`state_dict` returned (:func:`ephe.optimize` calls it when it
        resumes from a state that holds one).

        Args:
            d: a dict from :meth:`state_dict`.

        Raises:
            EpheError: a state with a normaliser for an objective without one, or the
                reverse, or one for another observation size.
        """
        if not isinstance(d, dict) or "normalizer" not in d:
            raise EpheError(
                f"a GymObjective's state is a dict with 'normalizer', got {_short(d)}; was the "
                "state written by another kind of objective?"
            )
        saved = d["normalizer"]
        if (saved is None) != (self.normalizer is None):
            raise EpheError(
                "the saved state was written "
                + ("without" if saved is None else "with")
                + " observation normalisation, but this GymObjective has normalize="
                + str(self.normalizer is not None)
            )
        if saved is not None and self.normalizer is not None:
            if len(saved["mean"]) != self.normalizer.size:
                raise EpheError(
                    f"the saved normaliser is for {len(saved['mean'])} observation components, "
                    f"this environment has {self.normalizer.size}"
                )
            self.normalizer.load_state_dict(saved)

    def policy(self, params: Any) -> Policy:
        """The deterministic policy for deployment: a callable ``obs -> action`` with these
        parameters and the normaliser's current (frozen) statistics, which
        :meth:`Policy.save` writes to one file and :func:`load_policy` reads back.

        Args:
            params: the policy parameters, e.g. the optimizer's mean.
        """
        return Policy(
            env_id=self.env_id,
            make_kwargs=self.make_kwargs,
            observation_space=describe_space(self.env.observation_space),
            action_space=describe_space(self.env.action_space),
            params=float_vector(params, "params"),
            normalizer=None if self.normalizer is None else self.normalizer.frozen(),
        )

    def close(self) -> None:
        """Closes the environment."""
        self.env.close()


def _observe(obs: Any) -> np.ndarray:
    """An observation as a flat float64 vector (what the linear policy reads)."""
    return np.asarray(obs, dtype=np.float64).ravel()


def _episode(
    env: gymnasium.Env[Any, Any],
    act: Callable[[np.ndarray], Any],
    seed: int,
    max_steps: int | None,
) -> tuple[float, list[np.ndarray]]:
    """One episode from ``env.reset(seed=seed)`` with ``act`` (on flat float64
    observations): its undiscounted return and the observations the policy acted on."""
    obs = _observe(env.reset(seed=int(seed) % 2**64)[0])
    seen = [obs]
    total = 0.0
    steps = 0
    while True:
        action = act(obs)
        obs_raw, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        steps += 1
        obs = _observe(obs_raw)
        if terminated or truncated or (max_steps is not None and steps >= max_steps):
            break
        seen.append(obs)
    return total, seen


#: The format tag of a saved policy (:meth:`Policy.save`).
POLICY_FORMAT = "ephe-policy/1"


def _number(x: float) -> float | str:
    """A float for strict JSON: infinities as the strings "inf" and "-inf"."""
    if x == np.inf:
        return "inf"
    if x == -np.inf:
        return "-inf"
    if x != x:
        raise EpheError("a space bound is NaN; such a space cannot be saved")
    return float(x)


def _bounds(values: Any) -> list[Any]:
    """A Box bound as strict-JSON values, flattened (integers stay integers)."""
    a = np.asarray(values).ravel()
    if np.issubdtype(a.dtype, np.floating):
        return [_number(v) for v in a.astype(np.float64).tolist()]
    return a.tolist()


def describe_space(space: spaces.Space[Any]) -> dict[str, Any]:
    """A space as plain JSON values: for a Box ``type``, ``shape``, ``dtype``, ``low`` and
    ``high`` (flattened; infinities as "inf"/"-inf"), for a Discrete ``type``, ``n`` and
    ``start``, for any other ``type`` and its ``repr``. Two spaces are the same for a saved
    policy when their descriptions are equal.

    Args:
        space: a gymnasium space.
    """
    if isinstance(space, spaces.Box):
        return {
            "type": "Box",
            "shape": [int(n) for n in space.shape],
            "dtype": str(space.dtype),
            "low": _bounds(space.low),
            "high": _bounds(space.high),
        }
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    return {"type": type(space).__name__, "repr": repr(space)}


def _space(d: Any, what: str) -> spaces.Space[Any]:
    """The gymnasium space a :func:`describe_space` dict describes, or EpheError."""
    try:
        if d["type"] == "Box":
            dtype = np.dtype(d["dtype"])
            shape = tuple(int(n) for n in d["shape"])
            low = np.asarray([float(v) for v in d["low"]], dtype=np.float64)
            high = np.asarray([float(v) for v in d["high"]], dtype=np.float64)
            box = spaces.Box(
                low.astype(dtype).reshape(shape), high.astype(dtype).reshape(shape), dtype=dtype
            )
            if describe_space(box) != d:
                raise ValueError("its bounds do not round-trip")
            return box
        if d["type"] == "Discrete":
            return spaces.Discrete(int(d["n"]), start=int(d["start"]))
    except (KeyError, TypeError, ValueError) as e:
        raise EpheError(f"the policy's {what} is not a valid space description: {e}") from e
    raise EpheError(
        f"the policy's {what} is a {d.get('type')!r} space; a linear policy needs a Box "
        "observation space and a Box or Discrete action space"
    )


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _differences(mine: dict[str, Any], theirs: dict[str, Any], what: str) -> list[str]:
    """The fields where two space descriptions differ, as readable phrases."""
    if mine.get("type") != theirs.get("type"):
        return [
            f"{what}: the policy's is a {mine.get('type')}, the environment's a "
            f"{theirs.get('type')}"
        ]
    out = []
    for key in dict.fromkeys([*mine, *theirs]):
        a, b = mine.get(key), theirs.get(key)
        if a != b:
            out.append(f"{what}.{key}: the policy's is {_short(a)}, the environment's {_short(b)}")
    return out


class Policy:
    """A trained linear policy with everything deployment needs: the parameters, the
    normaliser's frozen statistics (or none), the environment's id and its observation and
    action spaces. Call it as ``policy(obs) -> action``; it computes exactly what the
    :class:`GymObjective` that trained it computed (the same float64 operations in the
    same order), so on the same environment and seeds it scores the same returns, bit for
    bit, in this process or after :meth:`save` and :func:`load_policy` in another.

    Make one with :meth:`GymObjective.policy` or :func:`load_policy`.
    """

    def __init__(
        self,
        *,
        env_id: str | None,
        make_kwargs: dict[str, Any],
        observation_space: dict[str, Any],
        action_space: dict[str, Any],
        params: Any,
        normalizer: dict[str, Any] | None,
    ) -> None:
        """A policy from its parts (see :meth:`to_dict` for what each holds)."""
        self.env_id = env_id
        self.make_kwargs = dict(make_kwargs)
        self.observation_space = observation_space
        self.action_space = action_space
        self.linear = LinearPolicy(
            _space(observation_space, "observation_space"), _space(action_space, "action_space")
        )
        self.params = float_vector(params, "params").copy()
        self._w, self._b = self.linear.weights(self.params)
        self.normalizer = None if normalizer is None else dict(normalizer)
        if normalizer is not None:
            size = self.linear.obs_size
            self._mean = float_vector(normalizer["mean"], "normalizer mean")
            self._std = float_vector(normalizer["std"], "normalizer std")
            self._clip = float(normalizer["clip"])
            if self._mean.shape != (size,) or self._std.shape != (size,):
                raise EpheError(
                    f"the normaliser has {self._mean.shape[0]} means and {self._std.shape[0]} "
                    f"stds for {size} observation components"
                )
            if not (self._std > 0).all():
                raise EpheError("the normaliser's stds must be > 0")

    def __call__(self, obs: Any) -> Any:
        """The action for one observation (as the environment gives it)."""
        x = _observe(obs)
        if self.normalizer is not None:
            x = np.clip((x - self._mean) / self._std, -self._clip, self._clip)
        return self.linear.act(self._w, self._b, x)

    def to_dict(self) -> dict[str, Any]:
        """What :meth:`save` writes: ``format`` ("ephe-policy/1"), ``kind``
        ("gym-linear"), ``env_id``, ``make_kwargs``, ``observation_space`` and
        ``action_space`` (:func:`describe_space`), ``policy`` (the linear policy's shape:
        observation size, rows, bias, and the action rule: "argmax" with the Discrete
        ``start``, or "clip" to the Box bounds), ``params`` and ``normalizer`` (``mean``,
        ``var``, ``std``, ``count``, ``clip``, ``epsilon``; null without one)."""
        lin = self.linear
        return {
            "format": POLICY_FORMAT,
            "kind": "gym-linear",
            "env_id": self.env_id,
            "make_kwargs": self.make_kwargs,
            "observation_space": self.observation_space,
            "action_space": self.action_space,
            "policy": {
                "observation_size": lin.obs_size,
                "rows": lin.rows,
                "bias": True,
                "layout": "one row [W_k, b_k] per action component, row by row",
                "action": "argmax" if lin.discrete else "clip",
                "start": lin.start,
                "clip": None
                if lin.discrete
                else {"low": _bounds(lin.low), "high": _bounds(lin.high)},
            },
            "params": self.params.tolist(),
            "normalizer": self.normalizer,
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        """Writes the policy to one JSON file, atomically (a temporary file in the same
        directory, synced, then renamed over ``path``).

        Args:
            path: the file to write.

        Raises:
            EpheError: ``make_kwargs`` that JSON cannot hold, or a parameter that is not
                finite.
        """
        try:
            text = json.dumps(self.to_dict(), allow_nan=False) + "\n"
        except (TypeError, ValueError) as e:
            raise EpheError(f"cannot save the policy as JSON: {e}") from e
        path = os.fspath(path)
        directory = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(prefix=".policy-", suffix=".tmp", dir=directory)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise

    def check(self, env: gymnasium.Env[Any, Any] | str) -> None:
        """Refuses an environment whose observation or action space differs from the
        policy's.

        Args:
            env: an environment, or a gymnasium id (made with the policy's ``make_kwargs``
                and closed again).

        Raises:
            EpheError: naming every field that differs.
        """
        if isinstance(env, str):
            made = gymnasium.make(env, **self.make_kwargs)
            try:
                return self.check(made)
            finally:
                made.close()
        diffs = _differences(
            self.observation_space, describe_space(env.observation_space), "observation_space"
        ) + _differences(self.action_space, describe_space(env.action_space), "action_space")
        if diffs:
            name = getattr(getattr(env, "spec", None), "id", None) or type(env).__name__
            raise EpheError(
                f"this policy (trained on {self.env_id or 'an environment without an id'}) "
                f"does not fit {name}: " + "; ".join(diffs)
            )
        return None

    def evaluate(
        self,
        env: gymnasium.Env[Any, Any] | str | None,
        seeds: Any,
        *,
        max_steps: int | None = None,
    ) -> np.ndarray:
        """The returns of one episode per seed (``env.reset(seed=seed)``, then the policy
        until the episode ends), as :meth:`GymObjective.rollout` computes them.

        Args:
            env: an environment, a gymnasium id, or None for the policy's ``env_id``
                (made with its ``make_kwargs``, closed afterwards); checked first.
            seeds: the episode seeds, one episode each.
            max_steps: stop an episode after this many steps (as ``GymObjective``'s).

        Raises:
            EpheError: an environment that does not fit (:meth:`check`), or no
                environment and no ``env_id``.
        """
        made = None
        if env is None:
            if self.env_id is None:
                raise EpheError("this policy has no env_id; pass the environment to evaluate")
            env = self.env_id
        if isinstance(env, str):
            env = made = gymnasium.make(env, **self.make_kwargs)
        try:
            self.check(env)
            returns = [_episode(env, self, int(s), max_steps)[0] for s in seeds]
        finally:
            if made is not None:
                made.close()
        return np.asarray(returns, dtype=np.float64)

    def __repr__(self) -> str:
        norm = "normalised" if self.normalizer is not None else "raw"
        return f"Policy({self.env_id!r}, {self.linear.dim} parameters, {norm} observations)"


def load_policy(
    path: str | os.PathLike[str], env: gymnasium.Env[Any, Any] | str | None = None
) -> Policy:
    """Reads a policy that :meth:`Policy.save` wrote.

    Args:
        path: the policy file.
        env: if given (an environment or an id), the policy is checked against it
            (:meth:`Policy.check`).

    Raises:
        EpheError: not a policy file (its ``format`` and ``kind``), an invalid one, or an
            environment whose spaces differ.
    """
    try:
        with open(os.fspath(path), encoding="utf-8") as f:
            d = json.load(f)
    except (OSError, ValueError) as e:
        raise EpheError(f"cannot read the policy {os.fspath(path)}: {e}") from e
    if not isinstance(d, dict) or d.get("format") != POLICY_FORMAT:
        got = d.get("format") if isinstance(d, dict) else type(d).__name__
        raise EpheError(
            f"{os.fspath(path)} is not an ephe policy (format {got!r}, expected {POLICY_FORMAT!r})"
        )
    if d.get("kind") != "gym-linear":
        raise EpheError(
            f"{os.fspath(path)} holds a policy of kind {d.get('kind')!r}; "
            "ephe.gym reads 'gym-linear'"
        )
    try:
        policy = Policy(
            env_id=d["env_id"],
            make_kwargs=d.get("make_kwargs") or {},
            observation_space=d["observation_space"],
            action_space=d["action_space"],
            params=d["params"],
            normalizer=d["normalizer"],
        )
    except (KeyError, TypeError, ValueError) as e:
        raise EpheError(f"{os.fspath(path)} is not a valid policy: {e!r}") from e
    if policy.to_dict()["policy"] != d.get("policy"):
        raise EpheError(
            f"{os.fspath(path)}: its 'policy' section does not match its spaces "
            f"({_short(d.get('policy'))}, expected {_short(policy.to_dict()['policy'])})"
        )
    if env is not None:
        policy.check(env)
    return policy


__all__ = [
    "POLICY_FORMAT",
    "UPDATE_WARNING_EPISODES",
    "GymObjective",
    "LinearPolicy",
    "Policy",
    "RunningNormalizer",
    "describe_space",
    "load_policy",
]


def __dir__() -> list[str]:
    """The public API (``__all__``), so ``dir()`` shows it and not the imports."""
    return list(__all__)
