"""ephe.optimize on the Rust runner (ephe._ephe.run): every stopping rule reachable from
Python, exceptions as invalid episodes or as the end of the run, and the numbers of the
Python loop it replaced, bit for bit (two cases re-pinned on a machine-independent
objective, see OLD_LOOP)."""

from __future__ import annotations

import json
from typing import Any, Callable

import ephe
import numpy as np
import pytest
from ephe import tasks


def told(opt: ephe.Optimizer) -> dict[str, Any]:
    """The state without the loop's sections (progress, objective): what the tells made,
    to compare a loop's run with the same generations told by hand."""
    d = json.loads(opt.to_json())
    d.pop("progress", None)
    d.pop("objective", None)
    return d


def value(params: np.ndarray, seed: int) -> float:
    return float(1.0 + np.exp(-((params - 0.5) ** 2).sum()) + (seed % 1000) * 1e-6)


def value_exact(params: np.ndarray, seed: int) -> float:
    """``value`` with a rational peak instead of exp, in plain float operations summed in a
    fixed order: the same bits on every machine (numpy's and libm's exp may differ in the
    last bit between CPUs, which linear update rules such as PGPE's and FD's carry on)."""
    d2 = 0.0
    for p in params.tolist():
        d2 += (p - 0.5) * (p - 0.5)
    return 1.0 + 1.0 / (1.0 + d2) + (seed % 1000) * 1e-6


def flaky(params: np.ndarray, seed: int) -> float | None:
    if seed % 11 == 0:
        return None
    if seed % 13 == 0:
        raise RuntimeError("crash")
    return value(params, seed)


def flaky_batch(params: np.ndarray, seeds: np.ndarray) -> list[float | None]:
    if int(seeds[0]) % 4 == 0:
        raise RuntimeError("batch crash")
    return [flaky(p, int(s)) for p, s in zip(params, seeds)]


def sphere(params: np.ndarray, seed: int) -> float:
    return -float(((params - 1.0) ** 2).sum()) - (seed % 100) * 1e-9


def ephe3() -> ephe.Optimizer:
    return ephe.EPHE(np.zeros(3), 1.0, population=8, elite=4, seed=2, episode_seed=17)


# Measured with the Python loop (crates/ephe-py/python/ephe/_loop.py at commit 8c3a966)
# before it was replaced by the Rust runner: stop, episodes, invalid, generation, the best
# return and the final mean, as float.hex. The new loop gave the same state files
# (sha256 of to_json) for all six runs.
OLD_LOOP: list[tuple[str, Callable[[], ephe.Optimizer], Any, dict[str, Any], tuple[Any, ...]]] = [
    (
        "ephe, per candidate, None and exceptions",
        ephe3,
        flaky,
        {"generations": 12},
        ("max_generations", 126, 30, 12, "0x1.8338aa1587406p+0",
         ["-0x1.050476b2c51c0p-2", "0x1.bc9cb523fe738p-1", "0x1.0eb3315487499p-1"]),
    ),
    (
        "ephe, batched, raising batches",
        ephe3,
        flaky_batch,
        {"generations": 12, "batch": True, "max_invalid": 8},
        ("max_generations", 269, 173, 12, "0x1.832ed2a51a6b1p+0",
         ["-0x1.042a606e2357ap-2", "0x1.baa961bfe7958p-1", "0x1.1a037962ed5b0p-1"]),
    ),
    (
        "cma-es",
        # The positive-only update these bits were pinned with (active became the default).
        lambda: ephe.CMAES(np.zeros(4), 0.5, seed=3, episode_seed=5, active=False),
        sphere,
        {"generations": 40},
        ("max_generations", 320, 0, 40, "-0x1.741f8b74b3c49p-15",
         ["0x1.015caaca61fbep+0", "0x1.000ce48635413p+0", "0x1.ff2daf1ffaac7p-1",
          "0x1.ff3674463c164p-1"]),
    ),
    # PGPE and FD carry the last bit of each return into the mean, and exp's last bit
    # differs between CPUs (these two were pinned from the replaced loop on an AVX-512
    # machine and came out an ulp apart on an AMD one); so they run on value_exact, pinned
    # from the runner (the code before and after the method registry agree on them).
    (
        "pgpe, target",
        lambda: ephe.PGPE(np.zeros(3), 1.0, 0.2, 0.1, population=10, seed=4, episode_seed=9),
        value_exact,
        {"generations": 15, "target": 1.9},
        ("target_reached", 40, 0, 4, "0x1.f07f2d7962c4fp+0",
         ["0x1.42b9a71e35eb0p-4", "0x1.7216c17a24d99p-5", "0x1.2c9548ca76f72p-7"]),
    ),
    (
        "fd, episode budget",
        lambda: ephe.FD(np.zeros(3), 0.1, 0.5, population=6, seed=1, episode_seed=2),
        value_exact,
        {"generations": 10, "max_episodes": 40},
        ("episode_budget", 36, 0, 6, "0x1.000497df4b772p+1",
         ["0x1.0baebc5c66c78p-1", "0x1.09f7995ccd24dp-1", "0x1.e7b502ee548aep-2"]),
    ),
    (
        "ephe, the cart-pole's batched Rust episodes",
        lambda: ephe.EPHE([1.0, 1.0, 10.0, 1.0], 35.0, seed=1, episode_seed=1),
        tasks.cartpole.episodes,
        {"generations": 8, "batch": True},
        ("max_generations", 160, 0, 8, "0x1.f2530b48e2d7fp+9",
         ["0x1.466a1e0c31479p+1", "0x1.807471f713f8dp+3", "0x1.3ee68fd62fc61p+5",
          "0x1.dd8f194e83ce8p+4"]),
    ),
]  # fmt: skip


@pytest.mark.parametrize("name, make, objective, kwargs, expected", OLD_LOOP)
def test_the_numbers_of_the_python_loop_it_replaced(
    name: str,
    make: Callable[[], ephe.Optimizer],
    objective: Any,
    kwargs: dict[str, Any],
    expected: tuple[Any, ...],
) -> None:
    opt = make()
    r = ephe.optimize(objective, opt, **kwargs)
    assert r.best is not None
    got = (
        r.stop,
        r.episodes,
        r.invalid,
        opt.generation,
        float(r.best.value).hex(),
        [float(x).hex() for x in r.mean],
    )
    assert got == expected, name


def test_the_same_run_by_hand_with_ask_and_tell() -> None:
    """The runner's seeds and retries are those of ask, episode_seed and tell by hand."""
    opt = ephe3()
    r = ephe.optimize(flaky, opt, generations=5)
    twin, episodes = ephe3(), 0
    for _ in range(5):
        x = twin.ask()
        returns = []
        for i in range(twin.population):
            attempt = 0
            while True:
                episodes += 1
                try:
                    ret = flaky(x[i], twin.episode_seed(i, attempt=attempt))
                except RuntimeError:
                    ret = None
                if ret is not None:
                    break
                attempt += 1
            returns.append(ret)
        twin.tell(returns)
    assert told(opt) == told(twin) and r.episodes == episodes


def test_a_raising_batch_is_retried_with_the_next_attempts_seeds() -> None:
    opt = ephe3()
    calls: list[list[int]] = []

    def batched(params: np.ndarray, seeds: np.ndarray) -> list[float]:
        calls.append([int(s) for s in seeds])
        if len(calls) == 1:
            raise OSError("the cluster is down")
        return [value(p, int(s)) for p, s in zip(params, seeds)]

    r = ephe.optimize(batched, opt, generations=1, batch=True)
    assert calls == [
        [opt.episode_seed(i, attempt=a, generation=0) for i in range(8)] for a in (0, 1)
    ]
    assert r.episodes == 16 and r.invalid == 8


def test_the_last_exception_is_the_cause_of_too_many_invalid() -> None:
    def objective(params: np.ndarray, seed: int) -> float:
        raise KeyError("no robot")

    with pytest.raises(ephe.EpheError) as e:
        ephe.optimize(objective, ephe3(), max_invalid=1)
    assert "candidate 0 of generation 0 was invalid 2 times (last: KeyError: 'no robot')" in str(
        e.value
    )
    assert isinstance(e.value.__cause__, KeyError)


def test_min_std_stops_a_collapsing_ephe() -> None:
    r = ephe.optimize(value, ephe3(), generations=500, min_std=1e-3)
    assert r.stop == "sigma_below" and len(r.reports) < 500
    std = r.reports[-1].std
    assert std is not None and std.mean() < 1e-3
    assert all(rep.std is not None and rep.std.mean() >= 1e-3 for rep in r.reports[:-1])


def test_patience_stops_on_a_constant_objective() -> None:
    r = ephe.optimize(lambda p, s: 1.0, ephe3(), generations=100, patience=5)
    # The best return is set by the first generation and never beaten.
    assert r.stop == "no_improvement" and len(r.reports) == 6


def test_tol_fun_stops_on_a_constant_objective() -> None:
    r = ephe.optimize(lambda p, s: 1.0, ephe3(), generations=100, tol_fun=1e-9)
    assert r.stop == "tol_fun" and len(r.reports) == 10  # 10 generations of history


def test_max_time_zero_runs_no_generation() -> None:
    calls: list[int] = []
    opt = ephe3()
    r = ephe.optimize(lambda p, s: calls.append(s) or 1.0, opt, max_time=0)
    assert r.stop == "wall_clock" and r.reports == [] and calls == [] and opt.generation == 0


def test_max_time_alone_is_a_budget() -> None:
    r = ephe.optimize(value, ephe3(), generations=None, max_time=0.05)
    assert r.stop == "wall_clock" and len(r.reports) >= 1


def test_tol_x_stops_cma_es() -> None:
    opt = ephe.CMAES(np.zeros(4), 0.5, seed=3, episode_seed=5)
    r = ephe.optimize(sphere, opt, generations=1000, tol_x=1e-4)
    assert r.stop == "tol_x" and len(r.reports) < 1000
    assert np.allclose(opt.mean, 1.0, atol=1e-2)


def test_max_condition_stops_cma_es_on_an_ill_conditioned_problem() -> None:
    scales = np.array([1.0, 1e3])

    def ellipse(params: np.ndarray, seed: int) -> float:
        return -float(((scales * params) ** 2).sum())

    opt = ephe.CMAES(np.ones(2), 0.5, seed=1)
    r = ephe.optimize(ellipse, opt, generations=2000, max_condition=100.0)
    assert r.stop == "condition_number" and len(r.reports) < 2000


def test_the_budgets_and_the_rules_are_checked() -> None:
    with pytest.raises(
        ephe.EpheError, match="no budget: give generations, max_episodes or max_time"
    ):
        ephe.optimize(value, ephe3(), generations=None)
    bad: list[dict[str, Any]] = [
        {"min_std": -1.0},
        {"tol_x": 0.0},
        {"tol_fun": float("nan")},
        {"max_condition": -3.0},
        {"max_time": -1.0},
        {"patience": -1},
        {"patience": 1.5},
        {"max_episodes": "10"},
        {"min_std": "small"},
        {"target": float("inf")},
    ]
    for kwargs in bad:
        opt = ephe3()
        with pytest.raises(ephe.EpheError):
            ephe.optimize(value, opt, **kwargs)
        assert opt.generation == 0


def test_a_keyboard_interrupt_ends_the_run_as_it_is() -> None:
    opt = ephe3()
    calls = 0

    def objective(params: np.ndarray, seed: int) -> float:
        nonlocal calls
        calls += 1
        if calls == 20:  # the 4th candidate of generation 2
            raise KeyboardInterrupt
        return value(params, seed)

    with pytest.raises(KeyboardInterrupt):
        ephe.optimize(objective, opt, generations=10)
    # Two generations were told; the third is left pending, as an error leaves it.
    assert opt.generation == 2 and opt.pending


def test_an_exception_in_the_callback_ends_the_run_as_it_is() -> None:
    def callback(report: ephe.Report, o: ephe.Optimizer) -> None:
        if report.generation == 1:
            raise ZeroDivisionError("in the callback")

    opt = ephe3()
    with pytest.raises(ZeroDivisionError, match="in the callback"):
        ephe.optimize(value, opt, generations=10, callback=callback)
    assert opt.generation == 2 and not opt.pending


def test_the_callback_sees_the_state_and_may_not_change_it() -> None:
    seen: list[tuple[int, bytes]] = []

    def callback(report: ephe.Report, o: ephe.Optimizer) -> None:
        seen.append((o.generation, o.mean.tobytes()))

    opt = ephe3()
    r = ephe.optimize(value, opt, generations=3, callback=callback)
    assert seen == [(i + 1, rep.mean.tobytes()) for i, rep in enumerate(r.reports)]

    def meddle(report: ephe.Report, o: ephe.Optimizer) -> None:
        o.ask()

    with pytest.raises(ephe.EpheError, match="the callback changed the optimizer"):
        ephe.optimize(value, ephe3(), generations=3, callback=meddle)


def test_the_callback_is_called_on_the_generation_that_reaches_the_target() -> None:
    seen: list[int] = []
    opt = ephe3()
    r = ephe.optimize(
        value, opt, generations=100, target=1.45, callback=lambda rep, o: seen.append(1)
    )
    assert r.stop == "target_reached" and len(seen) == len(r.reports)
    assert r.message == "the target return was reached"
