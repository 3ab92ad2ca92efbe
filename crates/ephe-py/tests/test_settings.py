"""Settings the library added after the first bindings: rank weights, minimize, bounds."""

from __future__ import annotations

from typing import Callable

import ephe
import numpy as np
import pytest


@pytest.mark.parametrize(
    "build",
    [
        lambda **k: ephe.EPHE(np.zeros(3), 1.0, weights="shifted", seed=5, **k),
        lambda **k: ephe.PGPE(np.zeros(3), 1.0, 0.1, 0.05, seed=5, **k),
        lambda **k: ephe.FD(np.zeros(3), 0.5, 0.1, seed=5, **k),
        lambda **k: ephe.CMAES(np.zeros(3), 1.0, seed=5, **k),
    ],
)
def test_minimize_tells_costs_as_negated_returns(build: Callable[..., ephe.Optimizer]) -> None:
    costs_opt, returns_opt = build(minimize=True), build()
    for _ in range(4):
        x = costs_opt.ask()
        assert x.tobytes() == returns_opt.ask().tobytes()
        cost = ((x - 0.3) ** 2).sum(axis=1)
        costs_opt.tell(cost)
        returns_opt.tell(-cost)
    assert costs_opt.mean.tobytes() == returns_opt.mean.tobytes()
    assert costs_opt.config["minimize"] is True
    assert ephe.from_json(costs_opt.to_json()) == costs_opt


def test_bounds_clip_the_candidates() -> None:
    opt = ephe.EPHE(np.zeros(2), 5.0, bounds=(-0.5, [0.5, 0.2]), seed=1)
    x = opt.ask()
    assert x[:, 0].min() == -0.5 and x[:, 0].max() == 0.5 and x[:, 1].max() == 0.2
    assert opt.config["bounds"] == {"lower": -0.5, "upper": [0.5, 0.2]}
    same = ephe.EPHE(np.zeros(2), 5.0, bounds={"lower": -0.5, "upper": [0.5, 0.2]}, seed=1)
    assert same.ask().tobytes() == x.tobytes()
    with pytest.raises(ephe.EpheError, match=r"must be below bounds\.upper"):
        ephe.EPHE(np.zeros(2), 1.0, bounds=(1.0, 0.0))
    with pytest.raises(ephe.EpheError, match="bounds must be a pair"):
        ephe.EPHE(np.zeros(2), 1.0, bounds=1.0)


def test_rank_weights_ignore_an_increasing_transform() -> None:
    a = ephe.EPHE(np.zeros(3), 1.0, weights="rank", seed=2)
    b = ephe.EPHE(np.zeros(3), 1.0, weights="rank", seed=2)
    for _ in range(3):
        x = a.ask()
        b.ask()
        r = -((x - 0.3) ** 2).sum(axis=1)
        a.tell(r)
        b.tell(np.exp(5 * r) - 7.0)
    assert a.mean.tobytes() == b.mean.tobytes()
