"""EPHE and CMA-ES on gymnasium's CartPole-v1 and Pendulum-v1, with linear policies.

    pip install "./crates/ephe-py[gym]"
    python examples/gym_classic_control.py                  # both tasks, both methods
    python examples/gym_classic_control.py --env CartPole-v1 --generations 20

Each run prints its learning curve every few generations and the return of the final mean
(the deterministic policy) on fresh episodes. The observation normaliser of the adapter is
frozen during each generation, so a run is the same on every machine for a given seed.

CartPole-v1 (return 500 at the time limit): EPHE with the paper's N = 20, K = 10 from a zero
policy usually has every candidate at 500 within 20 generations. Pendulum-v1 (returns in
about [-1700, 0]): EPHE needs weights = "shifted" because the returns are negative; a
linear policy cannot swing the pendulum up from every start, so expect a mean return
around -1000 to -600 rather than the -150 that nonlinear policies reach.
"""

from __future__ import annotations

import argparse

import ephe
import numpy as np
from ephe.gym import GymObjective

ENVS = ("CartPole-v1", "Pendulum-v1")


def build(method: str, dim: int, env: str, seed: int) -> ephe.Optimizer:
    """The optimizer for one run: EPHE (shifted weights where returns are negative) or
    CMA-ES with its default population, from a zero policy with std 1.

    Args:
        method: "ephe" or "cmaes".
        dim: the number of policy parameters.
        env: the gymnasium id (Pendulum's returns are negative).
        seed: the seed of the sampling and of the episodes.
    """
    if method == "ephe":
        weights = "shifted" if env.startswith("Pendulum") else "raw"
        return ephe.EPHE(np.zeros(dim), 1.0, weights=weights, seed=seed, episode_seed=seed)
    return ephe.CMAES(np.zeros(dim), 1.0, seed=seed, episode_seed=seed)


def run(env: str, method: str, generations: int, seed: int) -> None:
    """Trains one linear policy and prints its curve and final test return.

    Args:
        env: the gymnasium id.
        method: "ephe" or "cmaes".
        generations: the most generations to run.
        seed: the run's seed.
    """
    objective = GymObjective(env)
    opt = build(method, objective.dim, env, seed)
    target = 500.0 if env.startswith("CartPole") else None

    def show(report: ephe.Report, _opt: ephe.Optimizer) -> bool:
        if report.generation % 5 == 0:
            print(
                f"  generation {report.generation:3d}: max {report.max_return:8.1f}  "
                f"mean {report.mean_return:8.1f}  min {report.min_return:8.1f}"
            )
        # CartPole: stop once every candidate balances for the whole episode.
        return target is not None and report.min_return >= target

    print(f"{method} on {env} ({objective.dim} parameters, N = {opt.population}, seed {seed})")
    result = ephe.optimize(objective, opt, generations=generations, callback=show)
    test = [objective.rollout(opt.mean, 10_000 + k, record=False) for k in range(5)]
    print(
        f"  stopped after {len(result.reports)} generations ({result.stop}), "
        f"{result.episodes} episodes; the mean policy returns {np.mean(test):.1f} "
        f"on 5 fresh episodes"
    )
    objective.close()


def main() -> None:
    """Parses the flags and runs the chosen tasks and methods."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", choices=ENVS, action="append", help="default: both")
    parser.add_argument("--method", choices=("ephe", "cmaes"), action="append")
    parser.add_argument("--generations", type=int, default=40)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    for env in args.env or ENVS:
        for method in args.method or ("ephe", "cmaes"):
            run(env, method, args.generations, args.seed)


if __name__ == "__main__":
    main()
