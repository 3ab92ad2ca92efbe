"""ARS (Mania, Guy and Recht 2018) from Python: the class the registry generates, a run on a
quadratic, and ARS V2 (the gymnasium normaliser) from the gym command line."""

from __future__ import annotations

import csv
from pathlib import Path

import ephe
import numpy as np
import pytest


def test_ars_asks_antithetic_pairs_and_climbs() -> None:
    opt = ephe.ARS(np.zeros(3), directions=4, top=2, step_size=0.05, noise=0.05, seed=1)
    x = opt.ask()
    assert x.shape == (8, 3)
    np.testing.assert_allclose((x[0::2] + x[1::2]) / 2, 0.0, atol=1e-15)
    target = np.array([0.5, -0.25, 1.0])

    def f(params: np.ndarray, seed: int) -> float:
        return -float(((params - target) ** 2).sum())

    r = ephe.optimize(f, opt, generations=200)
    assert np.abs(r.mean - target).max() < 0.05
    assert opt.last_report is not None
    assert opt.last_report.details["method"] == "ars"
    assert set(opt.last_report.details) == {"method", "reward_std", "step_norm"}


def test_ars_state_moves_to_the_cli_format() -> None:
    opt = ephe.ARS([0.0, 1.0], directions=2, seed=4, episode_seed=3)
    opt.ask()
    back = ephe.from_json(opt.to_json())
    assert isinstance(back, ephe.ARS) and back == opt
    assert np.array_equal(back.ask(), opt.ask())


def test_restarts_of_ars_say_which_trigger_to_use() -> None:
    with pytest.raises(ephe.EpheError, match="min_std_ratio = 0"):
        ephe.Restarts(ephe.ARS(np.zeros(2)))
    opt = ephe.Restarts(ephe.ARS(np.zeros(2)), min_std_ratio=0.0, patience=3)
    assert opt.population == 16


def test_ars_v2_from_the_gym_command_line(tmp_path: Path) -> None:
    pytest.importorskip("gymnasium")
    from ephe.gym._cli import main

    out = tmp_path / "ars"
    flags = ["--env", "CartPole-v1", "--method", "ars", "--generations", "15", "--seed", "2",
             "--set", "directions=4", "--set", "top=2", "--set", "step_size=0.1",
             "--final-episodes", "3", "--eval-every", "5", "--out", str(out)]  # fmt: skip
    assert main(flags) == 0
    state = ephe.load(out / "state.json")
    assert isinstance(state, ephe.ARS) and state.population == 8
    assert state.objective is not None  # the normaliser of V2 rides in the state
    rows = list(csv.DictReader((out / "curves.csv").read_text().splitlines()[1:]))
    assert len(rows) == 15 and {r["method"] for r in rows} == {"ars"}
    assert float(rows[-1]["max_return"]) > float(rows[0]["mean_return"])
