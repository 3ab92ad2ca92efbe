"""EPHE, CMA-ES and PGPE on gymnasium tasks with linear policies, episodes on Ray actors.

    target/py-venv/bin/python crates/ephe-py/bench/gym_bench.py --quick   # about a minute
    target/py-venv/bin/python crates/ephe-py/bench/gym_bench.py           # the full run
    (MuJoCo tasks need ``pip install "gymnasium[mujoco]"``; they are skipped without it)

Tasks: CartPole-v1 and Pendulum-v1 (classic control), Swimmer-v5 and Hopper-v5 (MuJoCo).
The policy is :class:`ephe.gym.LinearPolicy` (``a = W obs + b``; argmax for CartPole), one
episode per evaluation. Each method gets the same budget of training episodes per task;
after each generation the mean policy is evaluated on a few fixed episodes (not counted in
the budget, observations not recorded), and at the end on 10.

Written to ``--out`` (default ``target/gym-bench``, or ``target/gym-bench-quick``): one
directory per task in the layout of ``ephe run`` (``config.toml``, ``curves.csv``,
``final.csv``, ``curves.svg``, ``timing.json``, ``summary.md``), with ``episodes.svg``
(the mean policy's return against training episodes used) and ``summary.md`` sections for
the episodes each run took to reach the task's threshold; ``README.md`` gathers the tasks.

Settings (not tuned per method; see the docstring of ``TASKS``): EPHE N = 20, K = 10,
rank weights; CMA-ES its default population 4 + floor(3 ln dim); PGPE N = 20 with learning
rates 0.2 sigma0^2 / scale (mean) and 0.1 sigma0^2 / scale (std), ``scale`` a rough return
scale of the task, since the raw PGPE gradient grows with the returns.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from ephe.ray._cli import GymFactory, make_optimizer
from ephe.ray._output import Run, atomic_write, curve_series, mean_se, svg_lines, write_all


@dataclass(frozen=True)
class Task:
    """One benchmark task.

    Attributes:
        env: the gymnasium id.
        budget: training episodes per run (full run).
        quick_budget: the same in ``--quick``.
        threshold: the return counted as solving the task (the mean policy's evaluation).
        threshold_source: where the threshold comes from.
        scale: a rough return scale (PGPE's learning rates).
        initial_std: sigma0 of every method.
        normalize: observations normalised by running statistics.
        mujoco: needs MuJoCo.
    """

    env: str
    budget: int
    quick_budget: int
    threshold: float
    threshold_source: str
    scale: float
    initial_std: float
    normalize: bool
    mujoco: bool = False


TASKS = {
    "CartPole-v1": Task(
        "CartPole-v1", 1000, 300, 475.0, "gymnasium's reward_threshold", 100, 1.0, True
    ),
    "Pendulum-v1": Task(
        "Pendulum-v1", 2000, 200, -200.0, "a common 'solved' level", 300, 1.0, True
    ),
    "Swimmer-v5": Task(
        "Swimmer-v5", 1000, 160, 325.0, "the linear-policy literature (Mania et al. 2018)", 50,
        0.5, False, True,
    ),
    "Hopper-v5": Task(
        "Hopper-v5", 2000, 0, 3120.0, "the linear-policy literature (Mania et al. 2018)", 500,
        0.5, True, True,
    ),
}  # fmt: skip

METHODS = ("ephe", "cmaes", "pgpe")


def settings(method: str, task: Task, seed: int) -> dict[str, Any]:
    """The optimizer settings of ``method`` on ``task``."""
    s: dict[str, Any] = {"initial_std": task.initial_std, "seed": seed, "episode_seed": seed}
    if method == "ephe":
        s.update(population=20, elite=10, weights="rank")
    elif method == "pgpe":
        var = task.initial_std**2
        s.update(
            population=20,
            learning_rate_mean=0.2 * var / task.scale,
            learning_rate_std=0.1 * var / task.scale,
        )
    return s


def run_one(
    pool: Any, dim: int, task: Task, method: str, seed: int, budget: int, evals: int
) -> Run:
    """One run: ``budget`` training episodes (whole generations), then 10 final episodes."""
    import ephe.ray

    opt = make_optimizer(method, dim, settings(method, task, seed))
    generations = max(1, budget // opt.population)
    result = ephe.ray.optimize(pool, opt, generations=generations, eval_episodes=evals)
    seeds = [opt.episode_seed(k, attempt=1, generation=ephe.ray.EVAL_GENERATION) for k in range(10)]
    outs = pool.evaluate(np.tile(opt.mean, (10, 1)), seeds, record=False)
    final = [o.value for o in outs if o.value is not None]
    return Run(method, seed, result.rows, final, task.threshold, opt.mean.tolist())


def episodes_to(run: Run, threshold: float) -> int | None:
    """Training episodes used when the mean policy first reached ``threshold``, or None."""
    for row in run.rows:
        if row["eval_return"] >= threshold:
            return int(row["episodes"])
    return None


def task_markdown(task: Task, runs: list[Run], seconds: dict[str, float], budget: int) -> str:
    """The benchmark's sections of a task's summary.md."""
    s = (
        f"## Episodes to the threshold\n\nTraining episodes used when the mean policy's "
        f"evaluation return first reached {task.threshold:g} ({task.threshold_source}); "
        f"budget {budget} episodes per run.\n\n"
        "| method | runs reaching it | median episodes | per run | final return (10 episodes) "
        "| wall time |\n|---|---:|---:|---|---:|---:|\n"
    )
    for m in METHODS:
        group = [r for r in runs if r.method == m]
        if not group:
            continue
        hits = [episodes_to(r, task.threshold) for r in group]
        got = sorted(h for h in hits if h is not None)
        med = f"{np.median(got):.0f}" if got else "-"
        per = ", ".join("-" if h is None else str(h) for h in hits)
        fm, fe = mean_se([float(np.mean(r.final_eval)) for r in group if r.final_eval])
        s += (
            f"| {m} | {len(got)}/{len(group)} | {med} | {per} | {fm:.1f} ± {fe:.1f} | "
            f"{seconds[m]:.0f} s |\n"
        )
    s += "\n![episodes.svg](episodes.svg)\n"
    return s


def main() -> None:
    """Runs the benchmark."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="small budgets, 2 seeds: about a minute")
    p.add_argument("--tasks", nargs="*", default=None, help=f"of {', '.join(TASKS)}")
    p.add_argument("--methods", nargs="*", default=list(METHODS))
    p.add_argument("--seeds", type=int, help="runs per method (default 5, quick 2)")
    p.add_argument("--budget-scale", type=float, default=1.0, help="multiply every budget")
    p.add_argument("--eval-episodes", type=int, default=2, help="per generation")
    p.add_argument("--out", type=Path)
    p.add_argument("--address", default="local", help="'local', 'auto' or HOST:PORT")
    p.add_argument("--num-cpus", type=int, default=None)
    a = p.parse_args()
    import ephe.ray

    try:
        import mujoco  # noqa: F401

        have_mujoco = True
    except ImportError:
        have_mujoco = False
    names = a.tasks or [n for n, t in TASKS.items() if not a.quick or t.quick_budget > 0]
    seeds = a.seeds or (2 if a.quick else 5)
    out = a.out or Path("target") / ("gym-bench-quick" if a.quick else "gym-bench")
    out.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()
    start = time.monotonic()
    if a.address == "local":
        ray = ephe.ray.init_local(a.num_cpus, "/tmp/ephe-gym-bench")
    else:
        ray = ephe.ray.import_ray(local=False)
        ray.init(address=a.address, logging_level="ERROR")
    index = ["# gymnasium benchmark: EPHE, CMA-ES, PGPE with linear policies\n"]
    index.append(
        f"Written by `crates/ephe-py/bench/gym_bench.py{' --quick' if a.quick else ''}`; "
        f"{seeds} seeds per method; episodes on Ray actors "
        f"({int(ray.cluster_resources().get('CPU', 0))} CPUs).\n"
    )
    index.append(
        "| task | threshold | method | runs reaching it | median episodes to it | final return "
        "|\n|---|---:|---|---:|---:|---:|"
    )
    try:
        for name in names:
            task = TASKS[name]
            if task.mujoco and not have_mujoco:
                print(f"{name}: skipped, MuJoCo is not installed")
                continue
            budget = int((task.quick_budget if a.quick else task.budget) * a.budget_scale)
            factory = GymFactory(task.env, task.normalize, 1, None)
            t_task = time.monotonic()
            runs: list[Run] = []
            seconds: dict[str, float] = {}
            with ephe.ray.ActorPool(factory) as pool:
                dim = factory().dim
                for m in a.methods:
                    t0 = time.monotonic()
                    for seed in range(seeds):
                        runs.append(run_one(pool, dim, task, m, seed, budget, a.eval_episodes))
                        r = runs[-1]
                        print(
                            f"{name} {m} seed {seed}: final {np.mean(r.final_eval):.1f}, to "
                            f"{task.threshold:g}: {episodes_to(r, task.threshold)} episodes",
                            flush=True,
                        )
                    seconds[m] = time.monotonic() - t0
            config = {
                "env": task.env,
                "budget": budget,
                "seeds": seeds,
                "seed": f"0-{seeds - 1} (one per run)",
                "methods": list(a.methods),
                "threshold": task.threshold,
                "initial_std": task.initial_std,
                "normalize": task.normalize,
                "eval_episodes": a.eval_episodes,
                "pgpe_scale": task.scale,
            }
            d = out / name
            write_all(
                d,
                name=name,
                title=f"{name}: EPHE, CMA-ES, PGPE (linear policy)",
                description=f"Budget {budget} training episodes per run; the curves' x axis "
                "in `curves.svg` is the generation (populations differ, so the tables below "
                "stop at the shortest method's last generation), in `episodes.svg` the "
                "training episodes used.",
                task=name,
                config=config,
                runs=runs,
                seconds=time.monotonic() - t_task,
                extra=task_markdown(task, runs, seconds, budget),
                success_return=task.threshold,
            )
            atomic_write(
                d / "episodes.svg",
                svg_lines(
                    curve_series(runs, "eval_return", "episodes"),
                    f"{name}: the mean policy's return",
                    "training episodes",
                    "evaluation return",
                    task.threshold,
                ),
            )
            for m in a.methods:
                group = [r for r in runs if r.method == m]
                hits = sorted(h for h in (episodes_to(r, task.threshold) for r in group) if h)
                fm, fe = mean_se([float(np.mean(r.final_eval)) for r in group if r.final_eval])
                med = f"{np.median(hits):.0f}" if hits else "-"
                index.append(
                    f"| [{name}]({name}/summary.md) | {task.threshold:g} | {m} | "
                    f"{len(hits)}/{len(group)} | {med} | {fm:.1f} ± {fe:.1f} |"
                )
    finally:
        ray.shutdown()
    wall = time.monotonic() - start
    load1 = os.getloadavg()
    index.append(
        f"\nWall time {wall:.0f} s; load average (1, 5 min) before {load0[0]:.2f} {load0[1]:.2f}, "
        f"after {load1[0]:.2f} {load1[1]:.2f}.\n"
    )
    atomic_write(out / "README.md", "\n".join(index) + "\n")
    atomic_write(out / "timing.json", json.dumps({"seconds": round(wall, 1)}) + "\n")
    print("\n".join(index))
    print(out / "README.md")


if __name__ == "__main__":
    main()
