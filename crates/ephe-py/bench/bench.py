"""Benchmarks of the Python package against the Rust core and pycma, in one run.

    target/py-venv/bin/python crates/ephe-py/bench/bench.py        # needs `pip install cma`

1. ask + tell at dim 256, N 20, from Python (``opt.ask()`` then ``opt.tell(returns)``),
   against the same loop in Rust inside the extension (``_bench_ask_tell``: the settings
   of ``cargo bench -p ephe --bench ask_tell``), and against pycma's ask + tell (same dim
   and population; ``CMA_diagonal`` too, the fair comparison for diagonal EPHE).
2. ``tasks.episodes`` from Python against the same batched episodes run from Rust without
   Python in between (``_bench_episodes``), both on all cores (rayon), and per core.

Python and Rust are measured in alternating rounds and the best round of each is kept,
so that the load of a shared machine does not favour either. About 20 seconds in all; the
figures are printed as a table. Not a test: nothing is asserted.
"""

from __future__ import annotations

import json
import time
from typing import Any, Callable

import ephe
import numpy as np
from ephe import _ephe, tasks

DIM, N = 256, 20
RETURNS = np.array([1.0 + ((i * 7) % 20) for i in range(N)])


ROUNDS = 5


def per_call(fn: Callable[[], Any], seconds: float = 0.3) -> float:
    """Median seconds per call of ``fn`` over batches filling about ``seconds``."""
    fn()
    start = time.perf_counter()
    calls = 0
    while time.perf_counter() - start < 0.1:
        fn()
        calls += 1
    batch = max(1, calls // 2)
    times = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end or len(times) < 5:
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        times.append((time.perf_counter() - t0) / batch)
    return float(np.median(times))


def ask_tell() -> list[dict[str, Any]]:
    """Python and Rust ask + tell per method, and pycma."""
    rows = []
    builders: dict[str, Callable[[], ephe.Optimizer]] = {
        "ephe": lambda: ephe.EPHE(np.zeros(DIM), 1.0),
        "pgpe": lambda: ephe.PGPE(np.zeros(DIM), 1.0, 1e-3, 1e-4),
        "fd": lambda: ephe.FD(np.zeros(DIM), 3.46, 0.1),
        "cmaes": lambda: ephe.CMAES(np.zeros(DIM), 1.0, population=N),
    }
    for method, build in builders.items():
        opt = build()

        def step(opt: ephe.Optimizer = opt) -> None:
            opt.ask()
            opt.tell(RETURNS)

        python, rust = float("inf"), float("inf")
        for _ in range(ROUNDS):
            python = min(python, per_call(step))
            iterations = max(10, int(0.3 / max(python, 1e-7)))
            rust = min(rust, _ephe._bench_ask_tell(method, DIM, iterations))
        rows.append(
            {"what": f"{method} ask+tell", "python_us": python * 1e6, "rust_us": rust * 1e6}
        )
    try:
        import cma
    except ImportError:
        print("pycma is not installed (pip install cma): skipping it")
        return rows
    for name, opts in (
        ("pycma ask+tell", {}),
        ("pycma ask+tell, CMA_diagonal", {"CMA_diagonal": True}),
    ):
        es = cma.CMAEvolutionStrategy(
            np.zeros(DIM), 1.0, {"popsize": N, "seed": 1, "verbose": -9, **opts}
        )

        # pycma minimises: it is told the negated returns.
        def one(es: Any = es) -> None:
            xs = es.ask()
            es.tell(xs, -RETURNS)

        best = min(per_call(one) for _ in range(ROUNDS))
        rows.append({"what": name, "python_us": best * 1e6, "rust_us": None})
    return rows


def episodes() -> list[dict[str, Any]]:
    """tasks.episodes from Python vs the same batched run from Rust."""
    rows = []
    params = {
        "pendulum": 0.01 * (((np.arange(256) * 37) % 19) - 9.0),
        "cartpole": np.array([10.0, 11.1, 66.3, 17.2]),
        "robot": np.array(json.loads(ROBOT)),
    }
    for name, p in params.items():
        task = tasks.get(name)
        m = 64
        batch = np.tile(p, (m, 1))
        seeds = np.arange(m, dtype=np.uint64)
        steps = int(task.episodes(batch, seeds, details=True).steps.sum())
        python, rust = float("inf"), float("inf")
        for _ in range(ROUNDS):
            python = min(
                python,
                per_call(lambda task=task, batch=batch, seeds=seeds: task.episodes(batch, seeds)),
            )
            repeats = max(3, int(0.3 / python))
            rust = min(rust, _ephe._bench_episodes(task._task, batch, seeds, repeats))
        rows.append(
            {
                "what": f"{name}: {m} episodes batched",
                "python_us": python * 1e6,
                "rust_us": rust * 1e6,
                "steps_per_s_python": steps / python,
                "steps_per_s_rust": steps / rust,
            }
        )
    return rows


# crates/ephe-envs/tests/fixtures/robot_standing.json, inlined so the script runs anywhere.
ROBOT = "[1.0, 0.1, 0.01, 0.02, 40.0, 10.0, 8.0]"


def main() -> None:
    import os
    from pathlib import Path

    fixture = Path(__file__).resolve().parents[2] / "ephe-envs/tests/fixtures/robot_standing.json"
    global ROBOT
    if fixture.is_file():
        ROBOT = fixture.read_text()
    print(f"ephe {ephe.__version__}, numpy {np.__version__}, {os.cpu_count()} cores")
    print(f"{'what':40} {'python':>12} {'rust':>12} {'ratio':>7}")
    for row in ask_tell() + episodes():
        rust = row["rust_us"]
        ratio = f"{row['python_us'] / rust:7.2f}" if rust else "      -"
        rust_text = f"{rust:9.1f} us" if rust else "           -"
        print(f"{row['what']:40} {row['python_us']:9.1f} us {rust_text} {ratio}")
        if "steps_per_s_python" in row:
            print(
                f"{'':40} {row['steps_per_s_python'] / 1e6:7.1f} M steps/s (Python) "
                f"{row['steps_per_s_rust'] / 1e6:7.1f} M steps/s (Rust)"
            )


if __name__ == "__main__":
    main()
