"""The MuJoCo suite (issue 20): linear policies on Swimmer, Hopper, HalfCheetah and Walker2d,
every method on the same seeds and training-episode budgets, against ARS's thresholds.

    target/py-venv/bin/python crates/ephe-py/bench/mujoco_suite.py              # everything
    target/py-venv/bin/python crates/ephe-py/bench/mujoco_suite.py --tasks Swimmer-v5 \\
        --methods ars,ephe_rec --seeds 0,1,2                                     # a part
    target/py-venv/bin/python crates/ephe-py/bench/mujoco_suite.py --smoke      # a minute

Each run is one ``python -m ephe.gym`` run (:func:`ephe.gym._cli.main`): a linear policy
from zero, the observation normaliser on (so ARS is its V2 and V2-t), the mean policy
evaluated on 3 fixed episodes about every 40 training episodes (every max(1, round(40 / N))
generations) and on 10 at the end, none of them counted in the budget. Each run leaves its
whole record in ``OUT/<task>/<method>/seed<k>/``, and the suite resumes where it stopped:
run the same command again after an interruption, or later with more seeds or tasks, and
finished runs are read, not run. ``OUT/README.md`` is the summary: per task and method, the
runs that reached the threshold, the median and IQR of the training episodes to it, the
final return (mean +- s.e.) and the wall time per run.

The settings are in :data:`TASKS` and :data:`METHODS`, the committed config of every
published number. ARS's settings are the V2-t hyperparameters of Mania, Guy and Recht 2018
(arXiv:1803.07055, Table 9) for each task; its tasks were the v1 environments, so its
published returns are not comparable to these v5 runs, only its thresholds are reused.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import ephe


@dataclass(frozen=True)
class Task:
    """One benchmark task: its gymnasium id, training budget and ARS's threshold."""

    env: str
    budget: int
    threshold: float
    #: ARS V2-t's (N directions, b kept, alpha, nu) for the task (the paper's Table 9).
    ars: tuple[int, int, float, float]
    #: Subtracted from each training step's reward, for every method: the survival bonus
    #: (``healthy_reward``, 1) that the ARS paper removes from Hopper's and Walker2d's
    #: training rewards; evaluations use the true reward.
    train_reward_offset: float = 0.0


TASKS: dict[str, Task] = {
    "Swimmer-v5": Task("Swimmer-v5", 2000, 325.0, (1, 1, 0.02, 0.01)),
    "Hopper-v5": Task("Hopper-v5", 5000, 3120.0, (8, 4, 0.01, 0.025), 1.0),
    "HalfCheetah-v5": Task("HalfCheetah-v5", 5000, 3430.0, (32, 4, 0.02, 0.03)),
    "Walker2d-v5": Task("Walker2d-v5", 5000, 4390.0, (40, 30, 0.025, 0.01), 1.0),
}

#: Each method's flags of ``python -m ephe.gym`` (EPHE's weights are rank there: gymnasium
#: returns can be negative). ``ars`` takes the task's settings from :data:`TASKS`.
#: ``ephe_rec`` is the recommendation of issue 13 (unbiased sigma + CSA, from the paper's
#: tasks); ``ephe_smooth_mirror`` adds mirrored sampling (Brockhoff et al. 2010) and the
#: smoothed variance of the cross-entropy method (de Boer et al. 2005), c_v = 0.1: the EPHE
#: of issue 20 for MuJoCo.
_REC = ["--method", "ephe", "--set", 'sigma_estimate="unbiased"', "--set", "step_size_control=true"]
METHODS: dict[str, list[str]] = {
    "ephe": ["--method", "ephe"],
    "ephe_rec": _REC,
    "ephe_smooth_mirror": [*_REC, "--set", "variance_learning_rate=0.1", "--set", "mirrored=true"],
    "cmaes": ["--method", "cmaes"],
    "ars": ["--method", "ars"],
    "restarts": ["--method", "restarts", "--base", "ephe", "--set", 'sigma_estimate="unbiased"',
                 "--set", "step_size_control=true", "--restart-set", "patience=50"],
}  # fmt: skip

#: EPHE variants tried for issue 20, item 3 (what EPHE needs on Hopper), each the
#: recommended EPHE (unbiased sigma + CSA) with one change: a std floor (the noisy
#: cross-entropy method of Szita and Lorincz 2006 adds noise to the variance estimate so
#: that it cannot collapse; a floor is its constant-noise form), a stronger selection (K 5 of
#: 20), a larger population (N 40, K 20), the smoothed variance without mirrored sampling;
#: and the EPHE for MuJoCo and CMA-ES with sigma0 0.1 instead of 0.5, and EPHE with 0.03
#: (near ARS's nu): on Walker2d a policy drawn with stds of 0.5 falls at once and, without
#: the survival bonus, every candidate returns about 0. ``ephe_mirror_s003`` is the
#: unbiased + CSA + mirrored EPHE with sigma0 0.03 but without the smoothed variance (c_v 1,
#: the best EPHE on the paper's tasks): whether sigma0 0.03 makes the smoothing unneeded.
#: ``ephe_smooth_mirror_s003_floor`` adds a std floor of 0.01 to ``ephe_smooth_mirror_s003``,
#: against the fall-back of the mean after its peak as sigma shrinks to about 1e-3.
#: Not run by default (``--methods`` names them); CONDITIONS.md gives what they did.
VARIANTS: dict[str, list[str]] = {
    "ephe_floor02": [*_REC, "--set", "std_floor=0.02"],
    "ephe_floor05": [*_REC, "--set", "std_floor=0.05"],
    "ephe_k5": [*_REC, "--elite", "5"],
    "ephe_n40": [*_REC, "--population", "40", "--elite", "20"],
    "ephe_smooth": [*_REC, "--set", "variance_learning_rate=0.1"],
    "ephe_smooth_mirror_s01": [*METHODS["ephe_smooth_mirror"], "--initial-std", "0.1"],
    "cmaes_s01": [*METHODS["cmaes"], "--initial-std", "0.1"],
    "ephe_smooth_mirror_s003": [*METHODS["ephe_smooth_mirror"], "--initial-std", "0.03"],
    "ephe_mirror_s003": [*_REC, "--set", "mirrored=true", "--initial-std", "0.03"],
    "ephe_smooth_mirror_s003_floor": [
        *METHODS["ephe_smooth_mirror"],
        "--initial-std",
        "0.03",
        "--set",
        "std_floor=0.01",
    ],
}

#: Every method the suite knows, by name.
ALL_METHODS = METHODS | VARIANTS


def population(task: Task, method: str) -> int:
    """Episodes per generation: ARS's 2N, the ``--population`` flag, else EPHE's 20 (CMA-ES:
    4 + floor(3 ln dim) is 12 to 18 on these tasks; 14 stands for it; restarts: its first
    run)."""
    if method == "ars":
        return 2 * task.ars[0]
    flags = ALL_METHODS[method]
    if "--population" in flags:
        return int(flags[flags.index("--population") + 1])
    return 14 if method.startswith("cmaes") else 20


def run_flags(task: Task, method: str, seed: int, budget: int, out: Path) -> list[str]:
    """The command line of one run."""
    every = max(1, round(40 / population(task, method)))
    flags = ["--env", task.env, "--max-episodes", str(budget), "--seed", str(seed),
             "--eval-every", str(every), "--eval-episodes", "3", "--final-episodes", "10",
             "--success-return", str(task.threshold), "--out", str(out),
             "--no-progress"]  # fmt: skip
    flags += ALL_METHODS[method]
    if task.train_reward_offset:
        flags += ["--train-reward-offset", str(task.train_reward_offset)]
    if method == "ars":
        n, b, alpha, nu = task.ars
        flags += ["--set", f"directions={n}", "--set", f"top={b}",
                  "--set", f"step_size={alpha}", "--set", f"noise={nu}"]  # fmt: skip
    return flags


@dataclass
class Outcome:
    """What one finished run gave."""

    final: float
    episodes_to: int | None
    seconds: float


def read_run(directory: Path, threshold: float) -> Outcome | None:
    """The outcome of a finished run directory (None while it is not finished)."""
    final_csv = directory / "final.csv"
    if not final_csv.exists():
        return None
    lines = final_csv.read_text(encoding="utf-8").splitlines()
    header = lines[1].split(",")
    row = dict(zip(header, lines[2].split(",")))
    to = next((e for e, r in evaluation_curve(directory) if r >= threshold), None)
    timing = json.loads((directory / "timing.json").read_text(encoding="utf-8"))
    return Outcome(float(row["eval_return"]), to, float(timing["seconds"]))


def finished_runs(out: Path) -> dict[tuple[str, str], list[Outcome]]:
    """Every finished run under ``out`` (``<task>/<method>/seed<k>/``), by task and method."""
    outcomes: dict[tuple[str, str], list[Outcome]] = {}
    for env, task in TASKS.items():
        for method in ALL_METHODS:
            for directory in sorted((out / env / method).glob("seed*")):
                done = read_run(directory, task.threshold)
                if done is not None:
                    outcomes.setdefault((env, method), []).append(done)
    return outcomes


def evaluation_curve(directory: Path) -> list[tuple[int, float]]:
    """A finished run's evaluations of the mean policy: (training episodes, mean return)."""
    state = ephe.load(directory / "state.json")
    evaluations = (state.progress or {}).get("evaluations", [])
    return [
        (int(e["episodes"]), float(e["mean_return"]))
        for e in evaluations
        if e["mean_return"] is not None
    ]


def task_figure(out: Path, env: str) -> Path | None:
    """``OUT/figures/<task>.svg``: the mean policy's evaluation return against training
    episodes, each run thin and the mean over a method's runs thick, with ARS's threshold;
    None when no run of the task has finished or matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no figures (pip install matplotlib)", file=sys.stderr)
        return None
    plt.rcParams["svg.hashsalt"] = "ephe-mujoco-suite"  # the same bytes for the same runs
    fig, ax = plt.subplots(figsize=(8, 4.5))
    drawn = 0
    for i, method in enumerate(ALL_METHODS):
        runs = [d for d in sorted((out / env / method).glob("seed*")) if (d / "final.csv").exists()]
        curves = [c for c in (evaluation_curve(d) for d in runs) if c]
        if not curves:
            continue
        colour = f"C{i % 10}"
        for c in curves:
            ax.plot([e for e, _ in c], [r for _, r in c], color=colour, alpha=0.25, lw=0.7)
        # The runs of one method are evaluated at the same episode counts.
        n = min(len(c) for c in curves)
        mean = [statistics.mean(c[k][1] for c in curves) for k in range(n)]
        label = f"{method} ({len(curves)} run{'s' if len(curves) > 1 else ''})"
        ax.plot([e for e, _ in curves[0][:n]], mean, color=colour, lw=1.8, label=label)
        drawn += 1
    if not drawn:
        plt.close(fig)
        return None
    threshold = TASKS[env].threshold
    ax.axhline(threshold, color="grey", ls="--", lw=1, label=f"ARS threshold {threshold:g}")
    ax.set(xlabel="training episodes", ylabel="evaluation return of the mean policy", title=env)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    path = out / "figures" / f"{env}.svg"
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    fig.savefig(partial, format="svg", metadata={"Date": None}, bbox_inches="tight")
    plt.close(fig)
    partial.replace(path)  # atomic: a reader sees the old figure or the new one
    return path


def summary(outcomes: dict[tuple[str, str], list[Outcome]], budgets: dict[str, int]) -> str:
    """The Markdown table of the suite."""
    out = ["# MuJoCo suite: linear policies", "",
           "Generated by `crates/ephe-py/bench/mujoco_suite.py` (its docstring and TASKS/METHODS"
           " give every setting). Final: the mean policy on 10 fixed episodes at the budget;"
           " episodes to threshold: training episodes when the mean policy's 3-episode"
           " evaluation (about every 40 training episodes) first reached it.", "",
           "| task | method | runs | reached | median episodes to threshold (IQR) |"
           " final return (mean +- s.e.) | wall time per run |",
           "|---|---|---:|---:|---|---|---:|"]  # fmt: skip
    for (env, method), runs in sorted(outcomes.items()):
        reached = sorted(o.episodes_to for o in runs if o.episodes_to is not None)
        if reached:
            q = statistics.quantiles(reached, n=4) if len(reached) > 1 else [reached[0]] * 3
            to = f"{statistics.median(reached):.0f} ({q[0]:.0f}-{q[2]:.0f})"
        else:
            to = "-"
        finals = [o.final for o in runs]
        se = statistics.stdev(finals) / math.sqrt(len(finals)) if len(finals) > 1 else 0.0
        wall = statistics.mean(o.seconds for o in runs)
        out.append(
            f"| {env} ({budgets[env]} episodes) | {method} | {len(runs)} | {len(reached)} | "
            f"{to} | {statistics.mean(finals):.1f} +- {se:.1f} | {wall:.0f} s |"
        )
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Runs (or resumes) the suite and writes ``OUT/README.md``."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", default=",".join(TASKS))
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--budget-scale", type=float, default=1.0,
                   help="multiply every budget (a quick look; the full suite is 1)")  # fmt: skip
    p.add_argument("--smoke", action="store_true", help="Swimmer, 2 methods, 1 seed, 60 episodes")
    p.add_argument("--out", type=Path, default=Path("target/mujoco-suite"))
    p.add_argument("--summary", action="store_true",
                   help="run nothing: write the table of the runs already finished")  # fmt: skip
    a = p.parse_args(argv)
    tasks, methods, seeds = a.tasks.split(","), a.methods.split(","), a.seeds.split(",")
    for kind, names, known in (("task", tasks, TASKS), ("method", methods, ALL_METHODS)):
        if unknown := [n for n in names if n not in known]:
            p.error(f"unknown {kind} {', '.join(unknown)}; choose from {', '.join(known)}")
    if not all(s.isdigit() for s in seeds):
        p.error(f"--seeds takes non-negative integers separated by commas, got {a.seeds!r}")
    scale = a.budget_scale
    if a.smoke:
        tasks, methods, seeds, scale = ["Swimmer-v5"], ["ephe_smooth_mirror", "ars"], ["0"], 0.03
    budgets = {t: max(1, round(TASKS[t].budget * scale)) for t in tasks}
    from ephe.gym._cli import main as gym_main

    for env in tasks:
        task = TASKS[env]
        for method in methods:
            for seed in seeds:
                directory = a.out / env / method / f"seed{seed}"
                if a.summary or read_run(directory, task.threshold) is not None:
                    continue
                start = time.monotonic()
                print(f"== {env} {method} seed {seed} ({budgets[env]} episodes)", flush=True)
                code = gym_main(run_flags(task, method, int(seed), budgets[env], directory))
                if code != 0:
                    return code
                done = read_run(directory, task.threshold)
                assert done is not None, f"{directory} has no final.csv"
                print(f"   {done.final:.1f} in {time.monotonic() - start:.0f} s", flush=True)
    # The table covers every finished run under OUT, not only this call's: two processes
    # on different methods (or a later call with more seeds) each write the whole table.
    outcomes = finished_runs(a.out)
    if not outcomes:
        print("no finished run", file=sys.stderr)
        return 1
    budgets = {t: max(1, round(TASKS[t].budget * scale)) for t in {env for env, _ in outcomes}}
    figures = [f for f in (task_figure(a.out, env) for env in sorted(budgets)) if f is not None]
    text = summary(outcomes, budgets)
    if figures:
        text += (
            "\nFigures (the mean policy's evaluations; each run thin, each method's mean thick): "
        )
        text += ", ".join(f"[{f.stem}]({f.relative_to(a.out).as_posix()})" for f in figures) + ".\n"
    (a.out / "README.md").write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
