"""``python -m ephe.ray``: one gymnasium task, one method, its episodes on Ray actors.

Joins a cluster (``--address auto`` or ``HOST:PORT``) or starts a private local one
(``--address local``, the default: ``ray.init(num_cpus=...)`` listening on 127.0.0.1
only), runs the method with a linear policy and writes the result directory of
``ephe run``: ``config.toml``, ``curves.csv``, ``final.csv``, ``curves.svg``,
``timing.json`` and ``summary.md``, with the state file ``state.json`` (written after every
generation). Run the same command again to resume a killed run from its state file.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from .. import _optimizers as opts
from .._ephe import EpheError
from ._output import Run, atomic_write, config_and_hash, write_all

METHODS = ("ephe", "ephe_full", "pgpe", "cmaes", "fd")


def make_optimizer(method: str, dim: int, settings: dict[str, Any]) -> opts.Optimizer:
    """The optimizer of ``method`` for ``dim`` parameters, from zero, with ``settings`` (the
    TOML keys; ``initial_std`` default 1.0; PGPE's learning rates default 0.01 and 0.005,
    FD's ``perturbation`` 0.1 and ``learning_rate`` 0.01)."""
    s = {k: v for k, v in settings.items() if v is not None}
    mean = s.pop("initial_mean", [0.0] * dim)
    if method == "fd":
        s.pop("initial_std", None)
        s.setdefault("perturbation", 0.1)
        s.setdefault("learning_rate", 0.01)
        return opts.FD(mean, **s)
    s.setdefault("initial_std", 1.0)
    if method == "pgpe":
        s.setdefault("learning_rate_mean", 0.01)
        s.setdefault("learning_rate_std", 0.005)
        return opts.PGPE(mean, **s)
    cls = {"ephe": opts.EPHE, "ephe_full": opts.EPHEFull, "cmaes": opts.CMAES}[method]
    return cls(mean, **s)


def parser() -> argparse.ArgumentParser:
    """The command line's flags."""
    p = argparse.ArgumentParser(
        prog="python -m ephe.ray",
        description="Policy search on a gymnasium task, episodes on Ray actors.",
    )
    p.add_argument("--env", required=True, help="gymnasium id, e.g. CartPole-v1, Swimmer-v5")
    p.add_argument("--method", choices=METHODS, default="ephe")
    p.add_argument("--generations", type=int, default=50, help="generations of the whole run")
    p.add_argument("--population", type=int, help="N (the method's default when omitted)")
    p.add_argument("--elite", type=int, help="K (EPHE)")
    p.add_argument("--weights", help="EPHE's weights: raw, shifted, rank (default rank)")
    p.add_argument("--initial-std", type=float, default=1.0)
    p.add_argument("--learning-rate-mean", type=float, help="PGPE (default 0.01)")
    p.add_argument("--learning-rate-std", type=float, help="PGPE (default 0.005)")
    p.add_argument("--seed", type=int, default=1, help="sampling and episode seed")
    p.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                   help="another optimizer setting (repeatable)")  # fmt: skip
    p.add_argument("--episodes", type=int, default=1, help="episodes per evaluation")
    p.add_argument("--max-steps", type=int, help="cut episodes after this many steps")
    p.add_argument("--no-normalize", action="store_true", help="raw observations")
    p.add_argument("--eval-episodes", type=int, default=3,
                   help="episodes evaluating the mean after each generation")  # fmt: skip
    p.add_argument("--final-episodes", type=int, default=10,
                   help="episodes evaluating the final mean (final.csv)")  # fmt: skip
    p.add_argument("--success-return", type=float,
                   help="an evaluation episode succeeds at this return (default: the env's "
                   "reward_threshold)")  # fmt: skip
    p.add_argument("--target", type=float, help="stop once a generation's best reaches it")
    p.add_argument("--address", default="local",
                   help="'local' (a private cluster on 127.0.0.1), 'auto', HOST:PORT")  # fmt: skip
    p.add_argument("--num-cpus", type=int, help="CPUs of a local cluster (default: all)")
    p.add_argument("--actors", type=int, help="actors (default: one per CPU of the cluster)")
    p.add_argument("--timeout", type=float, help="seconds an episode may take")
    p.add_argument("--on-timeout", choices=("restart", "invalid"), default="restart")
    p.add_argument("--chunk", type=int, default=1, help="episodes per Ray task (short episodes)")
    p.add_argument("--max-invalid", type=int, default=3)
    p.add_argument("--max-restarts", type=int)
    p.add_argument("--out", type=Path, help="result directory (default results/ray/ENV-METHOD)")
    p.add_argument("--fresh", action="store_true", help="start over, removing an earlier run")
    p.add_argument("--temp-dir", help="Ray's session folder for a local cluster")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None)
    return p


def run_config(a: argparse.Namespace) -> dict[str, Any]:
    """The flags that decide the results (config.toml and its hash)."""
    settings: dict[str, Any] = {
        "population": a.population,
        "elite": a.elite,
        "initial_std": a.initial_std,
        "seed": a.seed,
        "episode_seed": a.seed,
    }
    if a.method in ("ephe", "ephe_full"):
        settings["weights"] = a.weights or "rank"
    if a.method == "pgpe":
        settings["learning_rate_mean"] = a.learning_rate_mean
        settings["learning_rate_std"] = a.learning_rate_std
    for item in a.set:
        key, _, value = item.partition("=")
        if not key or not _:
            raise SystemExit(f"--set takes KEY=JSON, got {item!r}")
        settings[key.strip()] = json.loads(value)
    return {
        "env": a.env,
        "method": a.method,
        "generations": a.generations,
        "episodes": a.episodes,
        "max_steps": a.max_steps,
        "normalize": not a.no_normalize,
        "eval_episodes": a.eval_episodes,
        "final_episodes": a.final_episodes,
        "success_return": a.success_return,
        "target": a.target,
        "max_invalid": a.max_invalid,
        **{f"optimizer.{k}": v for k, v in settings.items()},
    }


class GymFactory:
    """Builds a :class:`ephe.gym.GymObjective` on an actor (a picklable factory)."""

    def __init__(self, env: str, normalize: bool, episodes: int, max_steps: int | None) -> None:
        """Remembers the arguments of :class:`ephe.gym.GymObjective`.

        Args:
            env: the gymnasium id.
            normalize: normalise observations.
            episodes: episodes per evaluation.
            max_steps: cut episodes after this many steps.
        """
        self.args = (env, normalize, episodes, max_steps)

    def __call__(self) -> Any:
        """The objective (imports gymnasium on the actor)."""
        from ..gym import GymObjective

        env, normalize, episodes, max_steps = self.args
        return GymObjective(env, normalize=normalize, episodes=episodes, max_steps=max_steps)


def main(argv: list[str] | None = None) -> int:
    """Runs the command line; returns the exit code.

    Args:
        argv: the flags (default ``sys.argv[1:]``).
    """
    a = parser().parse_args(argv)
    try:
        return _main(a)
    except (EpheError, OSError, ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


def _main(a: argparse.Namespace) -> int:
    from ..gym import GymObjective
    from . import _pool
    from ._run import optimize

    config = run_config(a)
    _, digest = config_and_hash(f"{a.env}-{a.method}", config)
    out: Path = a.out or Path("results") / "ray" / f"{a.env}-{a.method}"
    state = out / "state.json"
    marker = out / ".config-hash"
    if a.fresh and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    if state.exists():
        old = marker.read_text().strip() if marker.exists() else "?"
        if old != digest:
            raise EpheError(
                f"{out} holds a run of another config ({old}, this one is {digest}); "
                "give --fresh to start over or another --out"
            )
    atomic_write(marker, digest + "\n")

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
        probe = GymObjective(a.env, normalize=False)
        dim = probe.dim
        threshold = a.success_return
        spec = getattr(probe.env, "spec", None)
        if threshold is None and spec is not None:
            threshold = spec.reward_threshold
        probe.close()
        settings = {
            k[len("optimizer.") :]: v for k, v in config.items() if k.startswith("optimizer.")
        }
        if state.exists():
            from .._optimizers import load

            opt = load(state)
        else:
            opt = make_optimizer(a.method, dim, settings)
        factory = GymFactory(a.env, not a.no_normalize, a.episodes, a.max_steps)
        from ._pool import ActorPool

        start = time.monotonic()
        with ActorPool(factory, a.actors, timeout=a.timeout, on_timeout=a.on_timeout,
                       max_restarts=a.max_restarts, chunk=a.chunk) as pool:  # fmt: skip
            left = max(0, a.generations - opt.generation)
            result = optimize(pool, opt, generations=left, max_invalid=a.max_invalid,
                              checkpoint=state, log=out / "log.jsonl",
                              eval_episodes=a.eval_episodes,
                              progress=a.progress, target=a.target)  # fmt: skip
            final: list[float] = []
            if a.final_episodes > 0:
                from ._run import EVAL_GENERATION

                seeds = [opt.episode_seed(k, 1, EVAL_GENERATION) for k in range(a.final_episodes)]
                outs = pool.evaluate(np.tile(opt.mean, (len(seeds), 1)), seeds, record=False)
                final = [o.value for o in outs if o.value is not None]
        seconds = time.monotonic() - start
        run = Run(a.method, 0, result.rows, final, threshold, opt.mean.tolist())
        ev = float(np.mean(final)) if final else math.nan
        extra = (
            f"Episodes used: {result.rows[-1]['episodes'] if result.rows else 0}; actor "
            f"replacements in the last call: {result.restarts}; stop: {result.stop}. "
            f"Final evaluation: {ev:.1f} over {len(final)} episodes."
        )
        write_all(
            out,
            name=f"{a.env}-{a.method}",
            title=f"{a.env}, {a.method}, on Ray",
            description="Written by `python -m ephe.ray` (a linear policy, episodes on Ray "
            "actors).",
            task=a.env,
            config=config,
            runs=[run],
            seconds=seconds,
            extra=extra,
            success_return=threshold,
        )
        print(out / "summary.md")
        return 0
    finally:
        if started:
            _pool.shutdown_local()  # also deletes the session's token file
