"""The paper's tasks from numpy: `ephe evaluate` bit for bit, batched = scalar, the GIL
released during batched episodes."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any, Callable

import ephe
import numpy as np
import pytest
from ephe import tasks

ROOT = Path(__file__).resolve().parents[3]
LQR = [10.0, 11.1, 66.3, 17.2]


def params_of(name: str) -> np.ndarray:
    if name == "cartpole":
        return np.array(LQR)
    if name == "robot":
        text = (ROOT / "crates/ephe-envs/tests/fixtures/robot_standing.json").read_text()
        return np.array(json.loads(text))
    k = np.arange(256)
    return 0.01 * (((k * 37) % 19) - 9.0)


@pytest.mark.parametrize("name", tasks.names)
def test_evaluate_is_ephe_evaluate_bit_for_bit(
    name: str, cli: Callable[..., Any], tmp_path: Path
) -> None:
    p = params_of(name)
    (tmp_path / "p.json").write_text(json.dumps(p.tolist()))
    expected = cli("evaluate", "--task", name, "--params", str(tmp_path / "p.json"))
    got = tasks.get(name).evaluate(p)
    assert got.task == name
    assert got.returns.dtype == np.float64 and len(got.returns) == expected["episodes"] == 10
    assert got.returns.tobytes() == np.array(expected["returns"]).tobytes()
    assert got.mean == expected["mean"]
    assert got.successes == expected["successes"] and got.success == expected["success"]


@pytest.mark.parametrize("name", tasks.names)
def test_batched_episodes_are_the_scalar_episodes(name: str) -> None:
    task = tasks.get(name)
    rng = np.random.default_rng(5)
    m = 2 * task.batch_lanes + 3  # several chunks and a partial one
    base = params_of(name)
    batch = base + rng.normal(0.0, 0.05 * (np.abs(base) + 0.1), size=(m, task.dim))
    seeds = rng.integers(0, 2**63, size=m, dtype=np.uint64)
    seeds[0] = np.uint64(2**64 - 1)
    got = task.episodes(batch, seeds, details=True)
    assert got.returns.shape == (m,) and got.returns.dtype == np.float64
    for i in range(m):
        e = task.episode(batch[i], int(seeds[i]))
        assert got.returns[i] == e.ret and got.steps[i] == e.steps
        assert bool(got.success[i]) == e.success
    # Non-contiguous float32 rows and list seeds give the same answer as their float64 copy.
    f32 = batch.astype(np.float32)
    assert np.array_equal(
        task.episodes(f32[::2], seeds[::2].tolist()),
        task.episodes(f32[::2].astype(np.float64), seeds[::2]),
    )
    assert task.episodes(np.zeros((0, task.dim)), []).shape == (0,)


@pytest.mark.parametrize("name", tasks.names)
def test_simulate_returns_the_trajectory_as_arrays(name: str) -> None:
    task = tasks.get(name)
    p = params_of(name)
    sim = task.simulate(p, 3)
    ep = task.episode(p, 3)
    assert (sim.ret, sim.steps, sim.end, sim.success) == (ep.ret, ep.steps, ep.end, ep.success)
    s = len(task.state_names)
    assert sim.states.shape == (sim.steps, s) and sim.final_state.shape == (s,)
    assert sim.observations.shape[0] == sim.steps
    assert sim.actions.shape == sim.rewards.shape == sim.modes.shape == (sim.steps,)
    assert sim.modes.dtype == np.uint8
    total = 0.0
    for r in sim.rewards:
        total += float(r)
    assert total == sim.ret


def test_names_and_dimensions() -> None:
    assert tasks.names == ("pendulum", "cartpole", "robot")
    assert (tasks.pendulum.dim, tasks.cartpole.dim, tasks.robot.dim) == (256, 4, 7)
    assert tasks.cartpole.param_names == ["k_x", "k_xdot", "k_theta", "k_thetadot"]
    assert tasks.pendulum.param_names[17] == "w_1_1" and len(tasks.pendulum.param_names) == 256
    assert len(tasks.robot.param_names) == 7
    assert tasks.cartpole.state_names == ["x", "xdot", "theta", "thetadot"]
    box = tasks.robot.parameter_box
    assert box is not None and box[0].shape == box[1].shape == (7,)
    assert tasks.cartpole.parameter_box is None


def test_task_errors() -> None:
    with pytest.raises(ephe.EpheError, match='unknown task "walker"; choose pendulum, cartpole'):
        tasks.get("walker")
    with pytest.raises(ephe.EpheError, match="task cartpole takes 4 parameters"):
        tasks.cartpole.evaluate([1.0, 2.0])
    with pytest.raises(ephe.EpheError, match="parameter 2 of task cartpole is NaN"):
        tasks.cartpole.episode([1.0, 2.0, np.nan, 1.0], 0)
    with pytest.raises(ephe.EpheError, match="task robot takes 7 parameters"):
        tasks.robot.episodes(np.zeros((3, 4)), [0, 1, 2])
    with pytest.raises(ephe.EpheError, match="3 parameter vectors but 2 seeds"):
        tasks.cartpole.episodes(np.zeros((3, 4)), [0, 1])
    with pytest.raises(ephe.EpheError, match=r"seeds must lie in 0\.\.2\*\*64"):
        tasks.cartpole.episodes(np.zeros((2, 4)), [0, -1])
    with pytest.raises(ephe.EpheError, match="seeds must be integers"):
        tasks.cartpole.episodes(np.zeros((2, 4)), [0.5, 1.0])
    with pytest.raises(ephe.EpheError, match="must be a 2-D array"):
        tasks.cartpole.episodes(np.zeros(4), [0])
    with pytest.raises(ephe.EpheError, match=r"the seed must lie in 0\.\.2\*\*64"):
        tasks.cartpole.simulate(LQR, -1)


def test_episodes_release_the_gil() -> None:
    """While one thread runs batched episodes, another Python thread keeps running.

    With the GIL held for the whole call, the ticking thread would be stopped for the call's
    full duration; released, it runs between the OS's time slices. Margin: the longest gap
    between ticks must stay below half the call's duration.
    """
    task = tasks.pendulum
    batch = np.tile(params_of("pendulum"), (64, 1))
    seeds = np.arange(64, dtype=np.uint64)
    start = time.perf_counter()
    task.episodes(batch, seeds)
    single = time.perf_counter() - start
    reps = max(1, int(np.ceil(0.4 / single)))  # about 0.4 s of work in one call
    big = np.tile(batch, (reps, 1))
    big_seeds = np.tile(seeds, reps)
    done = threading.Event()
    span: list[float] = []

    def work() -> None:
        t0 = time.perf_counter()
        task.episodes(big, big_seeds)
        span.append(time.perf_counter() - t0)
        done.set()

    worker = threading.Thread(target=work)
    ticks: list[float] = []
    worker.start()
    while not done.is_set():
        ticks.append(time.perf_counter())
        time.sleep(0.001)
    worker.join()
    gaps = np.diff(ticks)
    assert span and span[0] > 0.1, span
    assert len(ticks) > 10
    assert gaps.max() < 0.5 * span[0], (gaps.max(), span[0])


@pytest.mark.parametrize("name", tasks.names)
def test_the_protocol_is_a_value(name: str) -> None:
    """Each task's own protocol is the one `evaluate` runs; any other runs too (issue 19)."""
    task = tasks.get(name)
    own = task.protocol
    assert len(own.episodes) == 10 and own.success_min == 9
    assert own.quiet == (name == "cartpole")
    assert tasks.Protocol.from_json(own.to_json()) == own
    p = params_of(name)
    a, b = task.evaluate(p), task.evaluate(p, own)
    assert a.returns.tobytes() == b.returns.tobytes() and a.successes == b.successes
    # A user's protocol: 3 episodes of its own, the first from a given start, 1 to succeed.
    start = tuple(0.01 for _ in task.state_names)
    mine = tasks.Protocol(
        episodes=(
            tasks.ProtocolEpisode(seed=7, start=start),
            tasks.ProtocolEpisode(seed=8),
            tasks.ProtocolEpisode(seed=9),
        ),
        success_min=1,
    )
    ev = task.evaluate(p, mine)
    assert len(ev.returns) == 3
    assert ev.success == (ev.successes >= 1)


def test_a_quiet_robot_protocol_repeats_one_episode() -> None:
    """The robot's sensor noise is what tells its evaluation episodes apart."""
    p = params_of("robot")
    own = tasks.robot.protocol
    noisy = tasks.robot.evaluate(p, own).returns
    quiet = tasks.robot.evaluate(p, tasks.Protocol(own.episodes, own.success_min, quiet=True))
    assert len(set(noisy.tolist())) > 1
    assert len(set(quiet.returns.tolist())) == 1


@pytest.mark.parametrize(
    ("protocol", "says"),
    [
        (tasks.Protocol(episodes=(), success_min=0), "no episodes"),
        (tasks.Protocol((tasks.ProtocolEpisode(seed=0),), success_min=2), "success_min = 2"),
        (
            tasks.Protocol((tasks.ProtocolEpisode(seed=0, start=(0.0, 0.0)),), success_min=1),
            "starts from 2 values",
        ),
    ],
)
def test_bad_protocols_are_refused(protocol: tasks.Protocol, says: str) -> None:
    with pytest.raises(ephe.EpheError, match=says):
        tasks.cartpole.evaluate(LQR, protocol)


def test_protocols_take_numpy_scalars_and_refuse_non_finite_starts() -> None:
    seeds = np.arange(3, dtype=np.uint64)
    mine = tasks.Protocol([tasks.ProtocolEpisode(seed=s) for s in seeds], np.int64(2))
    assert isinstance(mine.episodes, tuple)
    assert tasks.Protocol.from_json(mine.to_json()) == mine
    assert len(tasks.cartpole.evaluate(LQR, mine).returns) == 3
    bad = tasks.Protocol((tasks.ProtocolEpisode(seed=0, start=(0.0, float("nan"), 0.0, 0.0)),), 1)
    with pytest.raises(ephe.EpheError, match="not finite"):
        tasks.cartpole.evaluate(LQR, bad)
