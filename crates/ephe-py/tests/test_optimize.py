"""ephe.optimize: seeds, invalid episodes retried and never told, stop rules, callback,
checkpoints, batched objectives."""

from __future__ import annotations

import json
from pathlib import Path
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


def make() -> ephe.Optimizer:
    return ephe.EPHE(np.zeros(3), 1.0, population=8, elite=4, seed=2, episode_seed=17)


def value(params: np.ndarray, seed: int) -> float:
    """A positive return that depends on the parameters and the seed."""
    return float(1.0 + np.exp(-((params - 0.5) ** 2).sum()) + (seed % 1000) * 1e-6)


def test_each_candidate_gets_its_episode_seed_and_invalid_ones_are_retried() -> None:
    opt = make()
    seeds0 = [opt.episode_seed(i, attempt=0, generation=0) for i in range(8)]
    calls: list[int] = []

    def objective(params: np.ndarray, seed: int) -> float | None:
        calls.append(seed)
        if seed == seeds0[2]:
            return None  # invalid: retried with attempt 1
        if seed in (seeds0[5], opt.episode_seed(5, attempt=1, generation=0)):
            raise RuntimeError("the simulator crashed")  # invalid twice: attempt 2
        return value(params, seed)

    result = ephe.optimize(objective, opt, generations=1)
    assert result.stop == "max_generations" and len(result.reports) == 1
    retry = [
        opt.episode_seed(2, attempt=1, generation=0),
        opt.episode_seed(5, attempt=1, generation=0),
        opt.episode_seed(5, attempt=2, generation=0),
    ]
    assert calls == [*seeds0, retry[0], retry[1], retry[2]]
    assert result.episodes == 11 and result.invalid == 3
    # What was told: the valid attempts' returns only, in candidate order.
    twin = make()
    x = twin.ask()
    final = [
        {2: retry[0], 5: retry[2]}.get(i, seeds0[i]) for i in range(8)
    ]  # the seed whose episode counted
    twin.tell([value(x[i], final[i]) for i in range(8)])
    assert told(opt) == told(twin) and opt.progress is not None and twin.progress is None


def test_too_many_invalid_attempts_stop_the_run_untold() -> None:
    opt = make()
    bad = {opt.episode_seed(0, attempt=a, generation=0) for a in range(10)}

    def objective(params: np.ndarray, seed: int) -> float | None:
        return None if seed in bad else value(params, seed)

    with pytest.raises(ephe.EpheError) as e:
        ephe.optimize(objective, opt, generations=3, max_invalid=2)
    assert str(e.value).startswith(
        "candidate 0 of generation 0 was invalid 3 times (last: returned None); raise "
        "max_invalid or fix the objective"
    )
    assert opt.generation == 0 and opt.pending


def test_an_exception_is_named_when_it_ends_the_run() -> None:
    def objective(params: np.ndarray, seed: int) -> float:
        raise KeyError("no robot")

    opt = make()
    with pytest.raises(ephe.EpheError, match="invalid 1 times \\(last: KeyError: 'no robot'\\)"):
        ephe.optimize(objective, opt, max_invalid=0)


def test_a_batched_objective_gives_the_per_candidate_run() -> None:
    a, b = make(), make()
    ephe.optimize(value, a, generations=4)
    sizes: list[int] = []

    def batched(params: np.ndarray, seeds: np.ndarray) -> list[float | None]:
        sizes.append(len(seeds))
        out: list[float | None] = [value(p, int(s)) for p, s in zip(params, seeds)]
        if len(sizes) == 1:
            out[3] = None  # one invalid episode, retried alone
        return out

    result = ephe.optimize(batched, b, generations=4, batch=True)
    assert sizes == [8, 1, 8, 8, 8]
    assert result.invalid == 1 and result.episodes == 33
    # Candidate 3 of generation 0 was told its attempt-1 return; otherwise the same run.
    c = make()
    x = c.ask()
    seeds = [c.episode_seed(i, attempt=1 if i == 3 else 0) for i in range(8)]
    c.tell([value(x[i], seeds[i]) for i in range(8)])
    ephe.optimize(value, c, generations=3)
    assert told(b) == told(c)
    assert b.progress is not None and c.progress is not None
    assert (b.progress["generations"], c.progress["generations"]) == (4, 3)
    assert a.generation == b.generation == 4


def test_a_batched_objective_must_answer_every_row() -> None:
    with pytest.raises(ephe.EpheError, match="returned 2 returns for 8 candidates"):
        ephe.optimize(lambda p, s: [1.0, 2.0], make(), batch=True)


def test_stop_rules_and_callback() -> None:
    opt = make()
    r = ephe.optimize(value, opt, generations=100, target=1.45)
    assert r.stop == "target_reached" and r.reports[-1].max_return >= 1.45
    assert all(rep.max_return < 1.45 for rep in r.reports[:-1])
    opt = make()
    r = ephe.optimize(value, opt, generations=100, max_episodes=35)
    assert r.stop == "episode_budget" and len(r.reports) == 4 and r.episodes == 32
    seen: list[int] = []

    def callback(report: ephe.Report, o: ephe.Optimizer) -> bool:
        seen.append(report.generation)
        assert o.generation == report.generation + 1
        return report.generation == 2

    opt = make()
    r = ephe.optimize(value, opt, generations=100, callback=callback)
    assert (
        r.stop == "observer"
        and r.message.endswith("the callback returned True")
        and seen == [0, 1, 2]
        and opt.generation == 3
    )
    r = ephe.optimize(value, make(), generations=0)
    assert r.reports == [] and r.stop == "max_generations"
    assert r.best is None and r.mean.tobytes() == np.zeros(3).tobytes()


def test_results_carry_the_best_and_the_mean() -> None:
    opt = make()
    r = ephe.optimize(value, opt, generations=5)
    best = max(r.reports, key=lambda rep: rep.max_return)
    assert r.best is not None and r.best.value == best.max_return
    assert r.best.params.tobytes() == best.best.params.tobytes()
    assert r.best.generation == best.generation and r.best.candidate == best.best.candidate
    assert r.mean.tobytes() == opt.mean.tobytes() == r.reports[-1].mean.tobytes()


def test_bad_answers_are_errors_not_invalid_episodes() -> None:
    with pytest.raises(ephe.EpheError, match="the objective returned 'x' for candidate 0"):
        ephe.optimize(lambda p, s: "x", make())
    # A NaN return is no longer such an error: it is an invalid episode, retried
    # (test_nothing_lost.py).
    for bad in ({"generations": -1}, {"max_invalid": -1}, {"target": float("inf")}):
        with pytest.raises(ephe.EpheError):
            ephe.optimize(value, make(), **bad)


def test_checkpoints_after_each_generation(cli: Callable[..., Any], tmp_path: Path) -> None:
    state = tmp_path / "run.json"
    generations: list[int] = []

    def callback(report: ephe.Report, o: ephe.Optimizer) -> None:
        generations.append(ephe.load(state).generation)

    opt = make()
    ephe.optimize(value, opt, generations=3, checkpoint=state, callback=callback)
    assert generations == [1, 2, 3]
    assert ephe.load(state) == opt
    assert cli("status", "--state", str(state))["generation"] == 3
    # ... and the run goes on from the checkpoint as if it had not stopped.
    resumed = ephe.load(state)
    ephe.optimize(value, resumed, generations=2)
    ephe.optimize(value, opt, generations=2)
    assert resumed == opt


def test_progress_is_off_when_stderr_is_not_a_terminal(capsys: pytest.CaptureFixture[str]) -> None:
    ephe.optimize(value, make(), generations=2)
    assert capsys.readouterr().err == ""
    ephe.optimize(value, make(), generations=2, progress=True)
    err = capsys.readouterr().err
    assert "generation 2/2" in err and err.endswith("\n")


def test_end_generation_is_called_after_each_tell() -> None:
    class Objective:
        def __init__(self) -> None:
            self.ends: list[int] = []
            self.opt = make()

        def __call__(self, params: np.ndarray, seed: int) -> float:
            return value(params, seed)

        def end_generation(self) -> None:
            self.ends.append(self.opt.generation)

    obj = Objective()
    ephe.optimize(obj, obj.opt, generations=3)
    assert obj.ends == [1, 2, 3]


def test_the_paper_cartpole_from_python_on_the_batched_path() -> None:
    """EPHE on the cart-pole with fig2_cartpole's start (eta_0 = (1, 1, 10, 1), sigma_0 = 35),
    the objective the batched Rust episodes: a smoke test of the whole chain."""
    opt = ephe.EPHE([1.0, 1.0, 10.0, 1.0], 35.0, seed=1, episode_seed=1)
    r = ephe.optimize(tasks.cartpole.episodes, opt, generations=30, batch=True)
    assert len(r.reports) == 30 and r.episodes == 600
    assert r.reports[-1].mean_return > r.reports[0].mean_return
