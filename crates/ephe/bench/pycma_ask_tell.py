"""pycma's ask + tell time, to set beside ``cargo bench -p ephe --bench ask_tell``.

The same cases as the criterion group ``cmaes_ask_tell``: dimensions 16, 64 and 256, the
default population and 20, the full covariance and ``CMA_diagonal=True`` (sep-CMA-ES), a
fixed ranking as the fitness (distinct values unrelated to the candidates), a fresh
optimizer every 200 generations. Prints one line per case: the median over ``--repeats``
blocks of the mean time per ask + tell.

Run: ``target/py-venv/bin/python crates/ephe/bench/pycma_ask_tell.py``
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import cma
import numpy as np


def fitness(lam: int) -> list[float]:
    """Distinct positive values, fixed across generations (the Rust bench's returns)."""
    return [1.0 + float((i * 7) % lam) for i in range(lam)]


def build(dim: int, lam: int, diagonal: bool) -> cma.CMAEvolutionStrategy:
    """pycma with its defaults, quiet, no stopping rule but the budget."""
    opts = {
        "popsize": lam,
        "CMA_diagonal": diagonal,
        "verbose": -9,
        "seed": 1,
        "tolfun": 0,
        "tolx": 0,
        "tolfunhist": 0,
        "tolstagnation": 1e9,
        "maxiter": 10**9,
    }
    return cma.CMAEvolutionStrategy(np.zeros(dim), 1.0, opts)


def time_case(dim: int, lam: int, diagonal: bool, generations: int, repeats: int) -> float:
    """The median over blocks of the mean seconds per ask + tell."""
    costs = fitness(lam)
    blocks: list[float] = []
    es = build(dim, lam, diagonal)
    done = 0
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(generations):
            if done == 200:
                es = build(dim, lam, diagonal)
                done = 0
            es.tell(es.ask(), costs)
            done += 1
        blocks.append((time.perf_counter() - start) / generations)
    return statistics.median(blocks)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--generations", type=int, default=50, help="per block")
    parser.add_argument("--repeats", type=int, default=7, help="blocks per case")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    print(f"cma {cma.__version__}, numpy {np.__version__}")
    for dim in (16, 64, 256):
        default = 4 + int(3 * np.log(dim))
        for lam in sorted({default, 20}):
            for diagonal in (False, True):
                seconds = time_case(dim, lam, diagonal, args.generations, args.repeats)
                kind = "sep" if diagonal else "full"
                print(f"{kind}/dim{dim}/lambda{lam}: {seconds * 1e6:.1f} us")


if __name__ == "__main__":
    main()
