"""Evaluation of the mean in the loop (issue 18, item 5) and the CSV log (item 3): the mean
is evaluated every k generations on fixed seeds, outside the budget, with the normaliser
frozen, so training is the same with and without it; the evaluations go to the log, the
checkpoint and the result, and a run cut and resumed writes the same bytes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import ephe
import numpy as np
import pytest

gym = pytest.importorskip("ephe.gym")


def cartpole() -> Any:
    return gym.GymObjective("CartPole-v1")


def fresh() -> ephe.Optimizer:
    return ephe.EPHE(np.zeros(10), 1.0, seed=2, episode_seed=9, weights="rank")


def without_evaluations(opt: ephe.Optimizer) -> dict[str, Any]:
    d = json.loads(opt.to_json())
    d["progress"].pop("evaluations", None)
    return d


def test_evaluating_the_mean_changes_nothing_of_the_training() -> None:
    plain, evaluated = fresh(), fresh()
    ephe.optimize(cartpole(), plain, generations=6)
    out = ephe.optimize(
        cartpole(), evaluated, generations=6, eval_every=2, eval_episodes=3, max_episodes=120
    )
    # The budget of 120 training episodes allows the 6 generations: evaluations do not count.
    assert out.stop == "max_generations" and out.episodes == 120
    # The same optimizer, normaliser and counters: the evaluations saw a frozen normaliser.
    assert without_evaluations(evaluated) == without_evaluations(plain)
    assert [e["generation"] for e in out.evaluations] == [2, 4, 6]
    assert [e["episodes"] for e in out.evaluations] == [40, 80, 120]
    assert all(e["runs"] == 3 == e["valid"] for e in out.evaluations)
    assert evaluated.progress["evaluations"] == out.evaluations


def test_the_evaluation_is_the_mean_policy_on_fixed_seeds() -> None:
    seen: list[tuple[np.ndarray, list[int]]] = []
    opt = fresh()
    means: list[np.ndarray] = []

    def evaluate(mean: np.ndarray, seeds: np.ndarray) -> list[float | None]:
        seen.append((mean.copy(), [int(s) for s in seeds]))
        return [float(mean[0]), None]

    def remember(report: ephe.Report, o: ephe.Optimizer) -> None:
        means.append(o.mean.copy())

    out = ephe.optimize(
        lambda p, s: -float(np.sum(p**2)),
        opt,
        generations=4,
        eval_every=1,
        eval_episodes=2,
        evaluate=evaluate,
        callback=remember,
    )
    assert len(seen) == 4
    for (mean, seeds), after in zip(seen, means):
        assert np.array_equal(mean, after)
        assert seeds == seen[0][1]  # the same episodes at every evaluation
    # The seeds differ from every training episode seed of the run.
    training = {
        opt.episode_seed(i, attempt=0, generation=g)
        for g in range(4)
        for i in range(opt.population)
    }
    assert not training & set(seen[0][1])
    assert [e["mean_return"] for e in out.evaluations] == [float(m[0]) for m in means]
    assert all(e["valid"] == 1 and e["runs"] == 2 for e in out.evaluations)
    best = max(float(m[0]) for m in means)
    first = next(k for k, m in enumerate(means) if float(m[0]) >= best)
    assert out.episodes_to(best) == (first + 1) * opt.population
    assert out.episodes_to(best + 1.0) is None


def test_a_plain_objective_is_its_own_evaluator() -> None:
    calls: list[int] = []

    def objective(p: np.ndarray, seed: int) -> float:
        calls.append(seed)
        return -float(np.sum(p**2))

    opt = ephe.EPHE(np.ones(2), 0.5, seed=1, weights="rank")
    out = ephe.optimize(objective, opt, generations=3, eval_every=3, eval_episodes=4)
    assert len(calls) == 3 * opt.population + 4
    assert out.evaluations[0]["mean_return"] == pytest.approx(-float(np.sum(opt.mean**2)))


@pytest.mark.parametrize("suffix", [".jsonl", ".csv"])
def test_a_resumed_run_writes_the_same_log_and_state(tmp_path: Path, suffix: str) -> None:
    settings = dict(generations=6, eval_every=2, eval_episodes=2)
    whole, whole_log = fresh(), tmp_path / f"whole{suffix}"
    ephe.optimize(cartpole(), whole, checkpoint=tmp_path / "whole.json", log=whole_log, **settings)
    path, log = tmp_path / "cut.json", tmp_path / f"cut{suffix}"
    opt = fresh()
    ephe.optimize(
        cartpole(), opt, checkpoint=path, log=log, callback=lambda r, o: o.generation == 3,
        **settings,
    )  # fmt: skip
    opt.release()
    again = ephe.load(path)
    ephe.optimize(cartpole(), again, checkpoint=path, log=log, **settings)
    assert path.read_bytes() == (tmp_path / "whole.json").read_bytes()
    assert log.read_bytes() == whole_log.read_bytes()
    lines = log.read_text().splitlines()
    if suffix == ".csv":
        assert lines[0].endswith(",best_return,eval_return") and len(lines) == 7
        evaluated = [line.split(",")[-1] for line in lines[1:]]
        assert [bool(x) for x in evaluated] == [False, True] * 3
    else:
        rows = [json.loads(line) for line in lines]
        assert ["evaluation" in r for r in rows] == [False, True] * 3
        assert rows[1]["evaluation"]["generation"] == 2


def test_bad_evaluation_settings_and_answers_are_refused() -> None:
    opt = fresh()
    with pytest.raises(ephe.EpheError, match="eval_every"):
        ephe.optimize(cartpole(), opt, generations=1, eval_every=-1)
    with pytest.raises(ephe.EpheError, match="not a number"):
        ephe.optimize(
            lambda p, s: 1.0, opt, generations=1, eval_every=1, evaluate=lambda m, s: ["x"] * 10
        )
    with pytest.raises(ephe.EpheError, match="returns for"):
        ephe.optimize(lambda p, s: 1.0, opt, generations=1, eval_every=1, evaluate=lambda m, s: [])
