"""One checkpoint (issue 18, item 2) and the log (item 3): a run checkpointed mid-way and
resumed from the state file with a fresh objective ends at the same generation, with the
same state file and the same log, byte for byte, as the uninterrupted run, by every stop
rule; the gymnasium normaliser travels in the state's objective section."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import ephe
import numpy as np
import pytest


def sphere(params: np.ndarray, seed: int) -> float:
    """A noisy sphere, rounded so that its returns go flat (patience, tol_fun)."""
    noise = np.random.default_rng(seed % 2**32).normal(scale=0.01)
    return -round(float(np.sum((params - 0.3) ** 2)) + noise, 2)


def cmaes() -> ephe.Optimizer:
    return ephe.CMAES(np.zeros(3), 0.5, seed=3, episode_seed=5)


# name, the rules, the generation the interrupted run is stopped at, and the stop. The
# rules with a history (patience, tol_fun) are cut inside it, so a resumed run that forgot
# it would run longer (measured with resume=False: patience 23 generations instead of 19,
# tol_fun 28 instead of 22; generations 17 instead of 12, max_episodes 18 instead of 14).
RULES: list[tuple[str, dict[str, Any], int, str]] = [
    ("generations", {"generations": 12}, 5, "max_generations"),
    ("max_episodes", {"generations": None, "max_episodes": 100}, 4, "episode_budget"),
    ("patience", {"generations": 200, "patience": 6}, 16, "no_improvement"),
    ("tol_fun", {"generations": 200, "tol_fun": 0.05}, 18, "tol_fun"),
    ("target", {"generations": 200, "target": -0.02}, 3, "target_reached"),
]


def stop_at(generation: int) -> Callable[[ephe.Report, ephe.Optimizer], bool]:
    return lambda report, opt: report.generation + 1 == generation


@pytest.mark.parametrize("name, rules, cut, stop", RULES, ids=[r[0] for r in RULES])
def test_a_resumed_run_ends_where_the_uninterrupted_run_ends(
    name: str, rules: dict[str, Any], cut: int, stop: str, tmp_path: Path
) -> None:
    whole, whole_log = tmp_path / "whole.json", tmp_path / "whole.jsonl"
    r = ephe.optimize(sphere, cmaes(), checkpoint=whole, log=whole_log, **rules)
    assert r.stop == stop, r.message
    assert r.generations > cut + 1, "the cut must come before the end"
    part, part_log = tmp_path / "part.json", tmp_path / "part.jsonl"
    first = ephe.optimize(
        sphere, cmaes(), checkpoint=part, log=part_log, callback=stop_at(cut), **rules
    )
    assert first.stop == "observer" and first.generations == cut
    assert ephe.load(part).progress["generations"] == cut
    # The same script again, from the checkpoint, with a fresh objective.
    opt = ephe.load(part)
    second = ephe.optimize(sphere, opt, checkpoint=part, log=part_log, **rules)
    assert second.stop == stop
    assert second.generations == r.generations and opt.generation == r.generations
    assert len(second.reports) == r.generations - cut
    assert second.episodes == r.episodes
    assert part.read_bytes() == whole.read_bytes()
    assert part_log.read_bytes() == whole_log.read_bytes()
    assert len(whole_log.read_text().splitlines()) == r.generations


def test_resume_false_starts_the_counters_afresh(tmp_path: Path) -> None:
    opt = cmaes()
    ephe.optimize(sphere, opt, generations=4)
    assert opt.progress["generations"] == 4
    again = ephe.optimize(sphere, opt, generations=4)  # the run already has 4
    assert again.stop == "max_generations" and again.reports == []
    more = ephe.optimize(sphere, opt, generations=3, resume=False)
    assert len(more.reports) == 3 and opt.generation == 7
    assert opt.progress["generations"] == 3 and more.episodes == 3 * opt.population


def test_the_log_lines(tmp_path: Path) -> None:
    log = tmp_path / "run.jsonl"
    opt = ephe.EPHE(np.zeros(2), 1.0, population=6, elite=3, seed=1, weights="rank")
    r = ephe.optimize(sphere, opt, generations=3, log=log)
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    assert [d["generation"] for d in lines] == [0, 1, 2]
    assert [d["episodes"] for d in lines] == [6, 12, 18]
    assert r.best is not None and lines[-1]["best_return"] == r.best.value
    assert [d["report"]["returns"]["max"] for d in lines] == [x.max_return for x in r.reports]
    # A fresh run into the same log starts it afresh (those lines are not this state's).
    ephe.optimize(
        sphere,
        ephe.EPHE(np.zeros(2), 1.0, population=6, elite=3, seed=2, weights="rank"),
        generations=2,
        log=log,
    )
    assert [json.loads(x)["generation"] for x in log.read_text().splitlines()] == [0, 1]
    # Lines past the state (a crash after the log line, before the checkpoint) and a torn
    # last line are dropped before the resumed run appends.
    ckpt = tmp_path / "c.json"
    opt = ephe.EPHE(np.zeros(2), 1.0, population=6, elite=3, seed=3, weights="rank")
    ephe.optimize(sphere, opt, generations=2, log=log, checkpoint=ckpt)
    good = log.read_bytes()
    with log.open("ab") as f:
        f.write(b'{"generation": 2, "episodes": 18}\n{"generation": 3, "epi')
    ephe.optimize(sphere, ephe.load(ckpt), generations=3, log=log, checkpoint=ckpt)
    text = log.read_bytes()
    assert text.startswith(good) and len(text.splitlines()) == 3
    assert json.loads(text.splitlines()[-1])["generation"] == 2
    (tmp_path / "notes.txt").write_text("my notes\n")
    with pytest.raises(ephe.EpheError, match="is not an ephe log"):
        ephe.optimize(sphere, ephe.load(ckpt), generations=4, log=tmp_path / "notes.txt")
    assert (tmp_path / "notes.txt").read_text() == "my notes\n"


def test_to_dataframe() -> None:
    pd = pytest.importorskip("pandas", reason="pandas is not installed")
    opt = ephe.EPHE(np.zeros(2), 1.0, population=6, elite=3, seed=1, weights="rank")
    r = ephe.optimize(sphere, opt, generations=3)
    df = r.to_dataframe()
    assert isinstance(df, pd.DataFrame) and len(df) == 3
    assert list(df.columns[:6]) == [
        "generation",
        "mean_return",
        "max_return",
        "min_return",
        "best_candidate",
        "mean_std",
    ]
    assert df["max_return"].tolist() == [x.max_return for x in r.reports]
    assert df["best_candidate"].tolist() == [x.best.candidate for x in r.reports]


def test_to_dataframe_without_pandas(monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    real = builtins.__import__

    def no_pandas(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "pandas":
            raise ImportError("No module named 'pandas'")
        return real(name, *args, **kwargs)

    r = ephe.optimize(sphere, cmaes(), generations=1)
    monkeypatch.setattr(builtins, "__import__", no_pandas)
    with pytest.raises(ImportError, match="needs pandas: pip install pandas"):
        r.to_dataframe()


def test_a_gym_run_with_its_normaliser_resumes_bit_for_bit(tmp_path: Path) -> None:
    from ephe.gym import GymObjective

    def run(path: Path, **kwargs: Any) -> ephe.OptimizeResult:
        opt = (
            ephe.load(path)
            if path.exists()
            else ephe.EPHE(np.zeros(10), 1.0, seed=2, episode_seed=2)
        )
        return ephe.optimize(
            GymObjective("CartPole-v1"),
            opt,
            generations=6,
            checkpoint=path,
            log=path.with_suffix(".jsonl"),
            **kwargs,
        )

    whole, part = tmp_path / "whole.json", tmp_path / "part.json"
    run(whole)
    saved = ephe.load(whole).objective
    assert saved["normalizer"]["count"] > 0  # the normaliser is in the state file
    run(part, callback=stop_at(3))
    assert ephe.load(part).objective["normalizer"]["count"] < saved["normalizer"]["count"]
    run(part)  # a fresh objective, its normaliser from the state
    assert part.read_bytes() == whole.read_bytes()
    assert part.with_suffix(".jsonl").read_bytes() == whole.with_suffix(".jsonl").read_bytes()
    # The same cut resumed without its normaliser (resume=False: a fresh one) gives other
    # returns: the normaliser is what made the resumed run the same.
    blind = tmp_path / "blind.json"
    run(blind, callback=stop_at(3))
    r = ephe.optimize(GymObjective("CartPole-v1"), ephe.load(blind), generations=3, resume=False)
    logged = [
        json.loads(x)["report"]["returns"]
        for x in whole.with_suffix(".jsonl").read_text().splitlines()[3:]
    ]
    assert [(x.mean_return, x.max_return) for x in r.reports] != [
        (d["mean"], d["max"]) for d in logged
    ]


def test_an_objective_state_needs_an_objective_that_loads_it(tmp_path: Path) -> None:
    from ephe.gym import GymObjective

    path = tmp_path / "gym.json"
    opt = ephe.EPHE(np.zeros(10), 1.0, seed=2, episode_seed=2)
    ephe.optimize(GymObjective("CartPole-v1"), opt, generations=1, checkpoint=path)
    with pytest.raises(ephe.EpheError, match="has no load_state_dict"):
        ephe.optimize(lambda p, s: 1.0, ephe.load(path), generations=2)
    with pytest.raises(ephe.EpheError, match="written with observation normalisation"):
        ephe.optimize(GymObjective("CartPole-v1", normalize=False), ephe.load(path), generations=2)
    with pytest.raises(ephe.EpheError, match="for 4 observation components"):
        ephe.optimize(GymObjective("Acrobot-v1"), ephe.load(path), generations=2)
    # resume=False: the counters and the objective section start afresh.
    opt = ephe.load(path)
    ephe.optimize(lambda p, s: 1.0, opt, generations=1, resume=False)
    assert opt.objective is None and opt.progress["generations"] == 1
