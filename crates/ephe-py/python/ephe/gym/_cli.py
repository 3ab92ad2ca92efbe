"""``python -m ephe.gym``: one gymnasium task, one method, a linear policy; in this process
by default, its episodes on Ray actors with ``--ray``.

The run is :func:`ephe.optimize` (or :func:`ephe.ray.optimize`) with the library's
defaults for every method (PGPE and FD take their learning rates from ``--set``, as the
library has none), and leaves one directory:

- ``state.json``: the checkpoint (optimizer, progress, the observation normaliser), written
  after every generation; run the same command again to resume a killed run;
- ``log.jsonl``: one line per generation (the evaluations of the mean included);
- ``policy.json``: the final mean with the normaliser, for :func:`ephe.gym.load_policy`;
- ``config.toml``, ``curves.csv``, ``final.csv``, ``summary.md``, the figures (SVG and PNG)
  and ``timing.json``: the results layout of ``ephe run``, written by the Rust writer
  (:mod:`ephe.results`).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from .. import _ephe
from .. import _optimizers as opts
from .._ephe import EpheError
from .._loop import OptimizeResult, write_atomically
from .._loop import optimize as optimize_here
from .._plot import curve
from ..results import FinalEvaluation, Row, RunRecord, write_results
from . import GymObjective

#: The methods, from the library's registry (``restarts`` wraps ``--base``).
METHODS = tuple(m["name"] for m in _ephe.methods())

#: The generation whose episode seeds evaluate the mean (``ephe::seed::EVALUATION_GENERATION``);
#: the final evaluation uses attempt 1 of it, so its episodes differ from the loop's.
EVAL_GENERATION = 2**40


def parser(prog: str = "python -m ephe.gym", ray_default: bool = False) -> argparse.ArgumentParser:
    """The command line's flags.

    Args:
        prog: the program's name in the help.
        ray_default: evaluate on Ray unless ``--no-ray`` (``python -m ephe.ray``).
    """
    p = argparse.ArgumentParser(
        prog=prog,
        description="Policy search with a linear policy on a gymnasium task; in this process, "
        "or its episodes on Ray actors (--ray).",
    )
    p.add_argument("--env", required=True, help="gymnasium id, e.g. CartPole-v1, Swimmer-v5")
    p.add_argument("--method", choices=METHODS, default="ephe")
    p.add_argument("--base", choices=[m for m in METHODS if m != "restarts"], default="ephe",
                   help="the restarted method (--method restarts)")  # fmt: skip
    p.add_argument("--generations", type=int, help="generations of the whole run")
    p.add_argument("--max-episodes", type=int, help="training episodes of the whole run")
    p.add_argument("--population", type=int, help="N (the method's default when omitted)")
    p.add_argument("--elite", type=int, help="K (EPHE)")
    p.add_argument("--weights", help="EPHE's weights: raw, shifted, rank (default rank here: "
                   "gymnasium returns can be negative)")  # fmt: skip
    p.add_argument(
        "--initial-std", type=float, default=0.5, help="sigma0 (the methods with initial_std)"
    )
    p.add_argument("--seed", type=int, default=1, help="sampling and episode seed")
    p.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                   help="another setting of the method, e.g. sigma_estimate=\"unbiased\", "
                   "learning_rate_mean=0.01 (repeatable)")  # fmt: skip
    p.add_argument("--restart-set", action="append", default=[], metavar="KEY=JSON",
                   help="a restarts setting (patience=50, bipop=true; repeatable)")  # fmt: skip
    p.add_argument("--episodes", type=int, default=1, help="episodes per evaluation")
    p.add_argument("--max-steps", type=int, help="cut episodes after this many steps")
    p.add_argument("--no-normalize", action="store_true", help="raw observations")
    p.add_argument("--train-reward-offset", type=float, default=0.0,
                   help="subtracted from each step's training reward (1: the ARS "
                        "paper's removal of Hopper's survival bonus); evaluations use the "
                        "true reward")  # fmt: skip
    p.add_argument("--eval-every", type=int, default=1,
                   help="evaluate the mean every k generations (0: never)")  # fmt: skip
    p.add_argument("--eval-episodes", type=int, default=3,
                   help="episodes of each evaluation of the mean")  # fmt: skip
    p.add_argument("--final-episodes", type=int, default=10,
                   help="episodes evaluating the final mean (final.csv)")  # fmt: skip
    p.add_argument("--success-return", type=float,
                   help="an evaluation episode succeeds at this return (default: the env's "
                   "reward_threshold)")  # fmt: skip
    p.add_argument("--target", type=float, help="stop once a generation's best reaches it")
    p.add_argument("--max-invalid", type=int, default=3)
    p.add_argument("--out", type=Path, help="run directory (default results/gym/ENV-METHOD)")
    p.add_argument("--fresh", action="store_true", help="start over, removing an earlier run")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None)
    ray = p.add_argument_group("Ray (--ray)")
    ray.add_argument("--ray", action=argparse.BooleanOptionalAction, default=ray_default,
                     help="evaluate the episodes on Ray actors")  # fmt: skip
    ray.add_argument("--address", default="local",
                     help="'local' (a private cluster, 127.0.0.1), 'auto', HOST:PORT")  # fmt: skip
    ray.add_argument("--num-cpus", type=int, help="CPUs of a local cluster (default: all)")
    ray.add_argument("--actors", type=int, help="actors (default: one per CPU of the cluster)")
    ray.add_argument("--timeout", type=float, help="seconds an episode may take")
    ray.add_argument("--on-timeout", choices=("restart", "invalid"), default="restart")
    ray.add_argument("--chunk", type=int, default=1, help="episodes per Ray task")
    ray.add_argument("--max-restarts", type=int, help="actor replacements allowed")
    ray.add_argument("--temp-dir", help="Ray's session folder for a local cluster")
    return p


def _settings(items: list[str], flag: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not key.strip() or not eq:
            raise EpheError(f"{flag} takes KEY=JSON, got {item!r}")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError as e:
            raise EpheError(f"{flag} {key.strip()}: {value!r} is not JSON ({e})") from e
    return out


def run_config(a: argparse.Namespace) -> dict[str, Any]:
    """The flags that decide the results (config.toml, and the check that a directory is
    resumed with the same ones)."""
    method: dict[str, Any] = {
        "population": a.population,
        "elite": a.elite,
        "seed": a.seed,
    }
    base = a.base if a.method == "restarts" else a.method
    keys = {s["key"] for m in _ephe.methods() if m["name"] == base for s in m["settings"]}
    if "initial_std" in keys:
        method["initial_std"] = a.initial_std
    if "weights" in keys:
        method["weights"] = a.weights or "rank"
    method.update(_settings(a.set, "--set"))
    config: dict[str, Any] = {
        "env": a.env,
        "method": a.method,
        "generations": a.generations,
        "max_episodes": a.max_episodes,
        "episodes": a.episodes,
        "max_steps": a.max_steps,
        "train_reward_offset": a.train_reward_offset or None,
        "normalize": not a.no_normalize,
        "eval_every": a.eval_every,
        "eval_episodes": a.eval_episodes,
        "final_episodes": a.final_episodes,
        "success_return": a.success_return,
        "target": a.target,
        "max_invalid": a.max_invalid,
        "episode_seed": a.seed,
        "optimizer": {k: v for k, v in method.items() if v is not None},
    }
    if a.method == "restarts":
        config["base"] = a.base
        config["restarts"] = _settings(a.restart_set, "--restart-set")
    return {k: v for k, v in config.items() if v is not None}


def make_optimizer(config: dict[str, Any], dim: int) -> opts.Optimizer:
    """The optimizer of ``config`` (see :func:`run_config`) for ``dim`` parameters, from zero."""
    settings = dict(config["optimizer"])
    base = config.get("base", config["method"])
    mean = np.zeros(dim)
    cls = opts._classes()[base]
    seed = {"episode_seed": config["episode_seed"]}
    try:
        built = cls(initial_mean=mean, **settings, **seed)
    except TypeError as e:
        raise EpheError(f"{base}: {e} (give the missing settings with --set KEY=JSON)") from e
    if config["method"] == "restarts":
        return opts.Restarts(built, **config.get("restarts", {}), **seed)
    return built


def _digest(config: dict[str, Any]) -> str:
    text = json.dumps(config, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def rows_of_log(path: Path) -> list[Row]:
    """The curves.csv rows of a run's log (``log.jsonl``)."""
    rows = curve(path).rows(not_evaluated=None)
    return [Row(**{k: v for k, v in r.items() if k != "episodes"}) for r in rows]


def main(argv: list[str] | None = None, *, prog: str = "python -m ephe.gym",
         ray_default: bool = False) -> int:  # fmt: skip
    """Runs the command line; returns the exit code (0, or 1 with the error on stderr).

    Args:
        argv: the flags (default ``sys.argv[1:]``).
        prog: the program's name in the help.
        ray_default: evaluate on Ray unless ``--no-ray``.
    """
    a = parser(prog, ray_default).parse_args(argv)
    a.prog = prog
    try:
        return _main(a)
    except (EpheError, OSError, ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


def _prepare(a: argparse.Namespace, config: dict[str, Any]) -> Path:
    """The run directory, checked: a run of another config there is refused (unless
    ``--fresh``), and its config marker written."""
    out: Path = a.out or Path("results") / "gym" / f"{a.env}-{a.method}"
    marker = out / ".config"
    digest = _digest(config)
    if a.fresh and out.exists():
        shutil.rmtree(out)
    if (out / "state.json").exists():
        old = marker.read_text().strip() if marker.exists() else "?"
        if old != digest:
            raise EpheError(
                f"{out} holds a run of another config ({old}, this one is {digest}); "
                "give --fresh to start over or another --out"
            )
    out.mkdir(parents=True, exist_ok=True)
    write_atomically(marker, (digest + "\n").encode())
    return out


def _main(a: argparse.Namespace) -> int:
    if a.generations is None and a.max_episodes is None:
        a.generations = 50
    config = run_config(a)
    probe = GymObjective(a.env, normalize=not a.no_normalize, episodes=a.episodes,
                         max_steps=a.max_steps,
                         train_reward_offset=a.train_reward_offset)  # fmt: skip
    threshold = a.success_return
    spec = getattr(probe.env, "spec", None)
    if threshold is None and spec is not None:
        threshold = spec.reward_threshold
    out = _prepare(a, config)
    state, log = out / "state.json", out / "log.jsonl"
    if state.exists():
        opt = opts.load(state)
    else:
        opt = make_optimizer(config, probe.dim)
    stop = {"target": a.target, "max_episodes": a.max_episodes}
    evaluation = {"eval_episodes": a.eval_episodes if a.eval_every else 0}
    start = time.monotonic()
    final_seeds = np.array(
        [
            opt.episode_seed(k, attempt=1, generation=EVAL_GENERATION)
            for k in range(a.final_episodes)
        ],
        np.uint64,
    )
    if a.ray:
        result, final = _on_ray(a, opt, state, log, stop, evaluation, final_seeds)
    else:
        result = optimize_here(probe, opt, generations=a.generations, max_invalid=a.max_invalid,
                               checkpoint=state, log=log, eval_every=a.eval_every,
                               progress=a.progress, **evaluation, **stop)  # fmt: skip
        opt.release()
        final = probe.evaluate_policy(opt.mean, final_seeds) if a.final_episodes else []
    seconds = time.monotonic() - start
    # The deployed policy: the final mean with the normaliser the state holds.
    if opt.objective is not None:
        probe.load_state_dict(opt.objective)
    probe.policy(opt.mean).save(out / "policy.json")
    probe.close()
    finals = [float(v) for v in final if v is not None and math.isfinite(v)]
    record = RunRecord(
        label=a.method if a.method != "restarts" else f"restarts({a.base})",
        run=0,
        rows=rows_of_log(log),
        final_params=[float(x) for x in opt.mean],
        evaluation=FinalEvaluation.from_returns(finals, threshold) if finals else None,
    )
    ev = float(np.mean(finals)) if finals else math.nan
    write_results(
        out,
        name=f"{a.env}-{a.method}",
        title=f"{a.env}, {record.label}" + (", on Ray" if a.ray else ""),
        description=(
            f"Written by `{a.prog}` (a linear policy"
            + (", episodes on Ray actors" if a.ray else ", in one process")
            + f"). Training episodes: {result.episodes} ({result.invalid} invalid); "
            f"generations: {result.generations}; stop: {result.stop}. Final evaluation of "
            f"the mean: {ev:.1f} over {len(finals)} episodes. Wall time of this call: "
            f"{seconds:.1f} s."
        ),
        task=a.env,
        config=config,
        runs=[record],
        seconds=seconds,
        success_return=threshold,
    )
    print(out / "summary.md")
    return 0


def _on_ray(
    a: argparse.Namespace,
    opt: opts.Optimizer,
    state: Path,
    log: Path,
    stop: dict[str, Any],
    evaluation: dict[str, Any],
    final_seeds: np.ndarray,
) -> tuple[OptimizeResult, list[float | None]]:
    """The run on Ray: a local private cluster or ``--address``; returns the result and
    the final mean's evaluation returns."""
    from ..ray import _pool
    from ..ray._run import optimize as optimize_on_ray

    local = a.address == "local"
    ray = _pool.import_ray(local=local)
    started = False
    if not ray.is_initialized():
        if local:
            _pool.init_local(a.num_cpus, a.temp_dir)
        else:
            ray.init(address=a.address, logging_level="ERROR")
        started = True
    try:
        factory = GymFactory(
            a.env, not a.no_normalize, a.episodes, a.max_steps, a.train_reward_offset
        )
        with _pool.ActorPool(factory, a.actors, timeout=a.timeout, on_timeout=a.on_timeout,
                             max_restarts=a.max_restarts, chunk=a.chunk) as pool:  # fmt: skip
            done = (opt.progress or {}).get("generations", 0)
            left = None if a.generations is None else max(0, a.generations - done)
            result = optimize_on_ray(pool, opt, generations=left, max_invalid=a.max_invalid,
                                     checkpoint=state, log=log, eval_every=a.eval_every or 1,
                                     progress=a.progress, **evaluation, **stop)  # fmt: skip
            opt.release()
            final: list[float | None] = []
            if len(final_seeds):
                outs = pool.evaluate(
                    np.tile(opt.mean, (len(final_seeds), 1)), list(final_seeds), record=False
                )
                final = [o.value for o in outs]
        return result, final
    finally:
        if started:
            _pool.shutdown_local()  # also deletes the session's token file


class GymFactory:
    """Builds a :class:`ephe.gym.GymObjective` on an actor (a picklable factory)."""

    def __init__(
        self,
        env: str,
        normalize: bool,
        episodes: int,
        max_steps: int | None,
        train_reward_offset: float = 0.0,
    ) -> None:
        """Remembers the arguments of :class:`ephe.gym.GymObjective`.

        Args:
            env: the gymnasium id.
            normalize: normalise observations.
            episodes: episodes per evaluation.
            max_steps: cut episodes after this many steps.
            train_reward_offset: subtracted from each training step's reward.
        """
        self.args = (env, normalize, episodes, max_steps, train_reward_offset)

    def __call__(self) -> Any:
        """The objective (imports gymnasium on the actor)."""
        env, normalize, episodes, max_steps, offset = self.args
        return GymObjective(
            env,
            normalize=normalize,
            episodes=episodes,
            max_steps=max_steps,
            train_reward_offset=offset,
        )
