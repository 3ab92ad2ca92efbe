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


def test_mirrored_pairs_and_a_smoothed_variance_from_python() -> None:
    mean, std = np.array([0.5, -1.0, 2.0]), np.array([1.0, 0.1, 3.0])
    opt = ephe.EPHE(mean, std, population=6, elite=2, mirrored=True, seed=2)
    x = opt.ask()
    # Candidates 2p and 2p + 1 lie on opposite sides of the mean, at the same distance.
    np.testing.assert_allclose(x[0::2] - mean, mean - x[1::2], rtol=0, atol=1e-12)
    # With c_v = 1/4 the new variance is 3/4 of the old plus 1/4 of Eq. 9's estimate,
    # which the paper's rule (c_v = 1) gives from the same candidates and returns.
    returns = np.array([1.0, 4.0, 6.0, 2.0, 0.5, 3.0])
    paper = ephe.EPHE(mean, std, population=6, elite=2, mirrored=True, seed=2)
    smoothed = ephe.EPHE(
        mean, std, population=6, elite=2, mirrored=True, variance_learning_rate=0.25, seed=2
    )
    assert paper.ask().tobytes() == smoothed.ask().tobytes() == x.tobytes()
    paper.tell(returns)
    smoothed.tell(returns)
    assert smoothed.mean.tobytes() == paper.mean.tobytes()
    np.testing.assert_allclose(smoothed.std**2, 0.75 * std**2 + 0.25 * paper.std**2, rtol=1e-12)
    assert smoothed.config["variance_learning_rate"] == 0.25
    assert ephe.from_json(smoothed.to_json()) == smoothed
    with pytest.raises(ephe.EpheError, match="even"):
        ephe.EPHE(mean, std, population=5, elite=2, mirrored=True)
    with pytest.raises(ephe.EpheError, match="variance_learning_rate"):
        ephe.EPHE(mean, std, variance_learning_rate=0.0)
