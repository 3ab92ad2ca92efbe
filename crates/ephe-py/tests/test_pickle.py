"""Pickling (Ray, multiprocessing) and copies give the same next candidates."""

from __future__ import annotations

import copy
import pickle
from typing import Callable

import ephe
import numpy as np
import pytest

BUILDERS: dict[str, Callable[[], ephe.Optimizer]] = {
    "ephe": lambda: ephe.EPHE(np.zeros(5), 1.0, seed=3, episode_seed=9),
    "ephe_full": lambda: ephe.EPHEFull(np.zeros(5), 1.0, seed=3),
    "pgpe": lambda: ephe.PGPE(np.zeros(5), 1.0, 0.1, 0.05, seed=3),
    "fd": lambda: ephe.FD(np.zeros(5), 0.5, 0.1, seed=3),
    "cmaes": lambda: ephe.CMAES(np.zeros(5), 1.0, seed=3),
    "ars": lambda: ephe.ARS(np.zeros(5), directions=3, seed=3),
}


def step(opt: ephe.Optimizer) -> None:
    x = opt.ask()
    opt.tell(1.0 + np.exp(-(x**2).sum(axis=1)))


@pytest.mark.parametrize("method", sorted(BUILDERS))
@pytest.mark.parametrize("pending", [False, True])
def test_pickle_round_trip_gives_the_same_next_candidates(method: str, pending: bool) -> None:
    opt = BUILDERS[method]()
    for _ in range(3):
        step(opt)
    if pending:
        opt.ask()
    clones = [
        pickle.loads(pickle.dumps(opt)),
        pickle.loads(pickle.dumps(opt, protocol=2)),
        copy.deepcopy(opt),
        copy.copy(opt),
        opt.copy(),
    ]
    for clone in clones:
        assert type(clone) is type(opt) and clone == opt
        assert clone.to_json() == opt.to_json()
    for clone in clones:
        assert clone.ask().tobytes() == opt.ask().tobytes()
        assert clone.seeds is not None and clone.seeds.tobytes() == opt.seeds.tobytes()
        # ... and they go on alike, independently.
        step(clone)
        assert clone.generation == opt.generation + 1
    step(opt)
    assert opt.generation == 4


def test_a_copy_is_independent() -> None:
    opt = BUILDERS["ephe"]()
    other = opt.copy()
    step(opt)
    assert other.generation == 0 and opt.generation == 1
    assert opt != other


def test_a_report_is_the_dataclass_its_init_would_build() -> None:
    import dataclasses

    from ephe._optimizers import Best, Report

    opt = ephe.EPHE(np.zeros(3), 1.0, weights="rank", seed=2)
    opt.ask()
    report = opt.tell(np.array([3.0, 1.0, 2.0] * 6 + [0.5, 0.25]))
    fields = {f.name: getattr(report, f.name) for f in dataclasses.fields(Report)}
    assert set(vars(report)) == set(fields) and set(vars(report.best)) == {
        f.name for f in dataclasses.fields(Best)
    }
    rebuilt = Report(**{**fields, "best": Best(**vars(report.best))})
    assert repr(rebuilt) == repr(report)
    with pytest.raises(dataclasses.FrozenInstanceError):
        report.generation = 5  # type: ignore[misc]
    restored = pickle.loads(pickle.dumps(report))
    assert repr(restored) == repr(report)
    assert repr(dataclasses.replace(report, generation=7)).startswith("Report(generation=7")
