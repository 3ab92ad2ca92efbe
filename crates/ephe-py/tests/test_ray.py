"""ephe.ray: episodes on Ray actors give the numbers of one process, whatever happens.

One private Ray session for the module (loopback only, 2 CPUs, no dashboard), shut down at
the end. CartPole-v1 and synthetic objectives only (MuJoCo is for the benchmark).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import ephe
import numpy as np
import pytest

# Before ray is first imported (it reads them then): every listener of a local Ray on
# 127.0.0.1, no usage reports.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
pytest.importorskip("ray", reason="ephe.ray needs ray: pip install ray (scripts/test.sh does)")
psutil = pytest.importorskip("psutil", reason="the listener check reads sockets with psutil")

import ephe.ray  # noqa: E402  (after the skip: it imports ray)
from ephe.gym import GymObjective  # noqa: E402


@pytest.fixture(scope="module")
def ray_session(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """A local Ray cluster in this process, torn down with ray.shutdown()."""
    tmp = tmp_path_factory.mktemp("ray")
    ray = ephe.ray.init_local(num_cpus=2, temp_dir=tmp / "session")
    # The test module is not importable on the workers: send its functions by value.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield ray
    ray.shutdown()


def cartpole() -> GymObjective:
    """The evaluator of the CartPole tests (normalised observations)."""
    return GymObjective("CartPole-v1")


class SlowCartPole:
    """CartPole with a pause per episode, so that a generation lasts long enough to kill an
    actor in the middle of it."""

    def __init__(self, pause: float = 0.03) -> None:
        self.inner = GymObjective("CartPole-v1")
        self.normalizer = self.inner.normalizer
        self.pause = pause

    def __call__(self, params: np.ndarray, seed: int) -> float:
        time.sleep(self.pause)
        return self.inner(params, seed)


def fresh(seed: int = 3, **kw: Any) -> ephe.Optimizer:
    """The CartPole optimizer of these tests."""
    return ephe.EPHE([0.0] * 10, 1.0, seed=seed, episode_seed=seed + 100, weights="rank", **kw)


def in_process(generations: int, seed: int = 3) -> ephe.Optimizer:
    """The reference: the same run with the evaluator in this process (ephe.optimize)."""
    opt = fresh(seed)
    ephe.optimize(cartpole(), opt, generations=generations)
    # The whole state: the optimizer, its best, last report, the loop's progress and the
    # objective section (the normaliser, merged from the actors' moments), bit for bit.
    assert opt.objective["normalizer"]["count"] > 0
    return opt


def test_same_curve_with_one_and_two_actors_as_in_process(ray_session: Any) -> None:
    reference = in_process(5)
    one, two = fresh(), fresh()
    r1 = ephe.ray.optimize(cartpole, one, generations=5, actors=1)
    r2 = ephe.ray.optimize(cartpole, two, generations=5, actors=2)
    assert one == reference and two == reference  # the whole state, bit for bit
    assert [r["mean_return"] for r in r1.rows] == [r["mean_return"] for r in r2.rows]
    assert [r["mean_return"] for r in r1.rows] == [r.mean_return for r in r2.reports]
    assert r1.episodes == r2.episodes == 5 * 20 and r1.restarts == r2.restarts == 0


def test_an_actor_killed_mid_generation_changes_nothing(ray_session: Any) -> None:
    ray = ray_session
    reference = in_process(4)
    opt = fresh()
    with ephe.ray.ActorPool(SlowCartPole, 2) as pool:
        pool.wait_ready()
        victim = pool.actors[0]
        killed = threading.Event()

        def kill_when_busy() -> None:
            # In generation 1 (20 episodes of 30 ms per generation and actor), by handle.
            while pool.episodes < 27:
                time.sleep(0.005)
            ray.kill(victim, no_restart=True)
            killed.set()

        killer = threading.Thread(target=kill_when_busy, daemon=True)
        killer.start()
        result = ephe.ray.optimize(pool, opt, generations=4)
        killer.join(5)
    assert killed.is_set()
    assert result.restarts >= 1  # the killed actor was replaced ...
    assert opt == reference  # ... and its episode rerun with the same seed


def test_a_pool_reused_for_a_new_run_starts_it_with_a_fresh_normaliser(ray_session: Any) -> None:
    reference = in_process(3)
    with ephe.ray.ActorPool(cartpole, 2) as pool:
        first, second = fresh(), fresh()
        ephe.ray.optimize(pool, first, generations=3)
        ephe.ray.optimize(pool, second, generations=3)  # the same pool, the same actors
    assert first == reference and second == reference


class DiesOnce:
    """An evaluator whose process exits in the middle of the first episode of a given seed
    (a marker file makes it die only once, across actors)."""

    def __init__(self, marker: str, seed: int) -> None:
        self.inner = GymObjective("CartPole-v1")
        self.normalizer = self.inner.normalizer
        self.marker = marker
        self.seed = seed

    def __call__(self, params: np.ndarray, seed: int) -> float:
        if seed == self.seed and not os.path.exists(self.marker):
            Path(self.marker).write_text("died")
            os._exit(1)
        return self.inner(params, seed)


def test_an_actor_dying_mid_episode_is_replaced_and_the_episode_rerun(
    ray_session: Any, tmp_path: Path
) -> None:
    reference = in_process(3)
    opt = fresh()
    seed = fresh().episode_seed(7, attempt=0, generation=1)  # candidate 7 of generation 1
    marker = str(tmp_path / "died")
    result = ephe.ray.optimize(lambda: DiesOnce(marker, seed), opt, generations=3, actors=2)
    assert os.path.exists(marker) and result.restarts == 1
    assert opt == reference and result.invalid == 0


def test_chunked_tasks_give_the_same_state_even_when_an_actor_dies(
    ray_session: Any, tmp_path: Path
) -> None:
    reference = in_process(3)
    seed = fresh().episode_seed(7, attempt=0, generation=1)
    marker = str(tmp_path / "died")
    with ephe.ray.ActorPool(lambda: DiesOnce(marker, seed), 2, chunk=3) as pool:
        opt = fresh()
        result = ephe.ray.optimize(pool, opt, generations=3)
    assert os.path.exists(marker) and result.restarts == 1  # its whole chunk was rerun
    assert opt == reference and result.episodes == 3 * 20
    with pytest.raises(ephe.ray.PoolError, match="needs chunk=1"):
        ephe.ray.ActorPool(cartpole, 1, chunk=2, timeout=1.0, on_timeout="invalid")


# --- invalid episodes: the rules of ephe drive ---------------------------------------------


def quadratic(params: np.ndarray, seed: int) -> float:
    """A cheap deterministic objective with seed-dependent noise."""
    noise = np.random.default_rng(seed).normal(scale=0.1)
    return float(-np.sum((params - 1.0) ** 2) + noise)


class Faulty:
    """quadratic, with faults on the seeds of ``bad``: "raise", "nan", "none", "hang"
    (sleeps an hour) or "hang_once" (hangs the first time only, marker file)."""

    def __init__(self, bad: set[int], kind: str, marker: str = "") -> None:
        self.bad = bad
        self.kind = kind
        self.marker = marker

    def __call__(self, params: np.ndarray, seed: int) -> float | None:
        if seed in self.bad:
            if self.kind == "raise":
                raise RuntimeError(f"the simulator exploded on seed {seed}")
            if self.kind == "nan":
                return float("nan")
            if self.kind == "none":
                return None
            if self.kind == "hang" or not os.path.exists(self.marker):
                if self.kind == "hang_once":
                    Path(self.marker).write_text("hung")
                time.sleep(3600)
        return quadratic(params, seed)


def small(seed: int = 1) -> ephe.Optimizer:
    """A small EPHE run (4 parameters, N = 8)."""
    return ephe.EPHE([0.0] * 4, 1.0, population=8, elite=4, weights="shifted", seed=seed)


def bad_seeds(opt: ephe.Optimizer, attempts: int = 1) -> set[int]:
    """The seeds of candidates 2 and 5 of generations 0 and 1, attempts 0..attempts-1."""
    return {
        opt.episode_seed(i, attempt=a, generation=g)
        for g in (0, 1)
        for i in (2, 5)
        for a in range(attempts)
    }


@pytest.mark.parametrize("kind", ["raise", "nan", "none"])
def test_raising_or_nan_episodes_are_retried_with_the_next_seed(
    ray_session: Any, kind: str
) -> None:
    bad = bad_seeds(small())
    reference = small()
    # In process, ephe.optimize retries None with the next attempt's seed (as ephe drive
    # retries an invalid reply): the same episodes must be invalid through Ray.
    expected = ephe.optimize(Faulty(bad, "none"), reference, generations=3)
    assert expected.invalid == 4
    opt = small()
    result = ephe.ray.optimize(lambda: Faulty(bad, kind), opt, generations=3, actors=2)
    assert opt == reference
    assert result.invalid == 4 and result.episodes == 3 * 8 + 4 and result.restarts == 0


def test_too_many_invalid_episodes_is_a_clear_error(ray_session: Any) -> None:
    opt = small()
    bad = bad_seeds(opt, attempts=3)  # attempts 0, 1 and 2 of candidate 2 raise
    with pytest.raises(ephe.EpheError, match=r"invalid 3 times.*the simulator exploded"):
        ephe.ray.optimize(lambda: Faulty(bad, "raise"), opt, generations=3, max_invalid=2)
    assert opt.generation == 0  # generation 0 was never told


def test_a_hung_episode_is_rerun_with_the_same_seed_after_the_timeout(
    ray_session: Any, tmp_path: Path
) -> None:
    reference = small()
    ephe.optimize(quadratic, reference, generations=2)
    opt = small()
    marker = str(tmp_path / "hung")
    bad = {opt.episode_seed(3, attempt=0, generation=0)}
    result = ephe.ray.optimize(
        lambda: Faulty(bad, "hang_once", marker), opt, generations=2, actors=2, timeout=1.0
    )
    assert os.path.exists(marker)
    assert opt == reference and result.restarts == 1 and result.invalid == 0


def test_a_hung_episode_can_count_as_invalid(ray_session: Any) -> None:
    bad = bad_seeds(small())
    reference = small()
    ephe.optimize(Faulty(bad, "none"), reference, generations=2)
    opt = small()
    result = ephe.ray.optimize(
        lambda: Faulty(bad, "hang"), opt, generations=2, timeout=1.0, on_timeout="invalid"
    )
    assert opt == reference and result.invalid == 4


def test_an_actor_that_always_hangs_exhausts_max_restarts(ray_session: Any) -> None:
    opt = small()
    bad = {opt.episode_seed(0, attempt=0, generation=0)}
    with pytest.raises(ephe.ray.PoolError, match="max_restarts=1"):
        ephe.ray.optimize(
            lambda: Faulty(bad, "hang"), opt, generations=1, actors=1, timeout=0.3, max_restarts=1
        )


def test_a_failing_factory_is_reported(ray_session: Any) -> None:
    def broken() -> Any:
        raise FileNotFoundError("no such robot")

    with pytest.raises(ephe.ray.PoolError, match=r"factory failed.*no such robot"):
        ephe.ray.optimize(broken, small(), generations=1, actors=1)


# --- checkpoints and the killed driver ------------------------------------------------------


def test_a_run_resumed_from_its_checkpoint_ends_as_an_uninterrupted_one(
    ray_session: Any, tmp_path: Path
) -> None:
    straight = fresh()
    whole_log = tmp_path / "whole.jsonl"
    whole = ephe.ray.optimize(
        cartpole, straight, generations=6, actors=2, eval_episodes=2, log=whole_log
    )
    path, log = tmp_path / "run.json", tmp_path / "run.jsonl"
    first = fresh()
    ephe.ray.optimize(
        cartpole, first, generations=2, actors=2, checkpoint=path, eval_episodes=2, log=log
    )
    resumed = ephe.load(path)  # a new driver: the optimizer and the normaliser from files
    assert resumed.objective["normalizer"]["count"] > 0  # no sidecar: the state holds it
    rest = ephe.ray.optimize(
        cartpole, resumed, generations=4, actors=1, checkpoint=path, eval_episodes=2, log=log
    )
    assert resumed == straight and ephe.load(path) == straight
    assert rest.rows == whole.rows  # the curve, the evaluations of the mean included
    assert len(rest.rows) == 6 and all(r["eval_return"] > 0 for r in rest.rows)
    assert log.read_bytes() == whole_log.read_bytes()
    assert not list(tmp_path.glob("*.ray.json"))


def cli(out: Path, *extra: str) -> list[str]:
    """The command line of the killed-driver test."""
    return [
        *("--env", "CartPole-v1", "--method", "ephe", "--generations", "8", "--seed", "4"),
        *("--out", str(out), "--eval-episodes", "1", "--final-episodes", "2", *extra),
    ]


def test_a_killed_driver_resumed_from_its_state_file_ends_the_same(
    ray_session: Any, tmp_path: Path
) -> None:
    from ephe.ray._cli import main

    straight = tmp_path / "straight"
    assert main(cli(straight)) == 0  # in this process, on the module's cluster
    killed = tmp_path / "killed"
    # The child's own Ray session, to find its processes; short (Ray's socket paths are
    # limited to 107 bytes).
    session = Path(tempfile.mkdtemp(prefix="ephe-ray-"))
    args = cli(killed, "--address", "local", "--num-cpus", "2", "--temp-dir", str(session))
    # The child SIGKILLs itself in generation 5's checkpoint: its sidecar written (with the
    # normaliser and row of generation 5), its state file still at generation 4.
    # The marker variable finds the Ray processes the child starts (they inherit it; some
    # rename themselves, so their command lines do not tell).
    env = {**os.environ, ephe.ray.KILL_ENV: "5", "EPHE_RAY_TEST_SESSION": str(session)}
    try:
        done = subprocess.run(
            [sys.executable, "-m", "ephe.ray", *args],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
            start_new_session=True,
        )
        assert done.returncode == -signal.SIGKILL, done.stderr
    finally:
        # The Ray processes the killed driver started, by their pids (read from
        # /proc/PID/environ: psutil's environ() comes back empty for the agents that
        # rename themselves).
        marker = f"EPHE_RAY_TEST_SESSION={session}".encode()
        for pid in psutil.pids():
            try:
                with open(f"/proc/{pid}/environ", "rb") as f:
                    if marker in f.read().split(b"\0"):
                        os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        shutil.rmtree(session, ignore_errors=True)
    assert ephe.load(killed / "state.json").generation == 4
    assert not (killed / "curves.csv").exists()
    assert main(cli(killed)) == 0  # the same command: resumes from the state file
    assert ephe.load(killed / "state.json") == ephe.load(straight / "state.json")
    curves = [(d / "curves.csv").read_text() for d in (straight, killed)]
    assert curves[0] == curves[1] and len(curves[0].splitlines()) == 2 + 8
    header = curves[0].splitlines()[1]
    assert header == (
        "method,run,iteration,mean_return,max_return,min_return,eval_return,mean_std,diverged"
    )
    for name in ("config.toml", "final.csv", "curves.svg", "summary.md", "timing.json"):
        assert (killed / name).is_file()
    assert (straight / "final.csv").read_text() == (killed / "final.csv").read_text()


def test_another_config_in_the_same_directory_is_refused(ray_session: Any, tmp_path: Path) -> None:
    from ephe.ray._cli import main

    out = tmp_path / "run"
    assert main(cli(out, "--generations", "1")) == 0
    assert main(cli(out, "--generations", "1", "--population", "10")) == 1
    assert main(cli(out, "--generations", "1", "--population", "10", "--fresh")) == 0
    assert ephe.load(out / "state.json").population == 10


# --- learning, and privacy ------------------------------------------------------------------


def test_ephe_learns_cartpole_through_ray_in_most_seeds(ray_session: Any) -> None:
    """The mean policy balances (eval return >= 475 on 2 episodes) within 12 generations of
    N = 20 in at least 4 of 5 seeds."""
    with ephe.ray.ActorPool(cartpole, 2) as pool:
        learned = 0
        for seed in range(5):
            opt = fresh(seed)
            result = ephe.ray.optimize(pool, opt, generations=12, eval_episodes=2)
            learned += any(r["eval_return"] >= 475 for r in result.rows)
    assert learned >= 4, f"only {learned} of 5 seeds learned CartPole-v1"


def test_every_port_of_the_local_cluster_is_on_loopback(ray_session: Any) -> None:
    with ephe.ray.ActorPool(cartpole, 2) as pool:
        pool.wait_ready()
        me = psutil.Process()
        pids = {me.pid} | {p.pid for p in me.children(recursive=True)}
        assert all(pid in pids for pid in pool.pids())  # the actors are ours
        listening = [
            (c.laddr.ip, c.laddr.port, c.pid)
            for c in psutil.net_connections(kind="inet")
            if c.status == psutil.CONN_LISTEN and c.pid in pids
        ]
    assert len(listening) >= 3  # the GCS, the raylet, the object manager, the workers
    loopback = ("127.0.0.1", "::1", "::ffff:127.0.0.1")
    exposed = [c for c in listening if c[0] not in loopback]
    assert not exposed, f"Ray listens beyond loopback: {exposed}"


def test_a_local_cluster_is_refused_when_ray_was_imported_without_the_loopback_setting() -> None:
    code = (
        "import os; os.environ.pop('RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER', None)\n"
        "import ray, ephe.ray\n"
        "try:\n"
        "    ephe.ray.init_local(num_cpus=1)\n"
        "except ephe.ray.PoolError as e:\n"
        "    print('refused:', e)\n"
        "print('initialised' if ray.is_initialized() else 'not initialised')\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"}
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert "refused: ray was imported before ephe.ray" in done.stdout
    assert done.stdout.strip().endswith("not initialised")


# --- every stop rule, cut and resumed, on Ray -------------------------------------------------


def noisy_sphere(params: np.ndarray, seed: int) -> float:
    """test_resume's sphere (the same returns), here so that the actors can import it."""
    noise = np.random.default_rng(seed % 2**32).normal(scale=0.01)
    return -round(float(np.sum((params - 0.3) ** 2)) + noise, 2)


def sphere_factory() -> Any:
    return noisy_sphere


# The rules of test_resume.RULES (name, rules, cut, stop), measured there in process.
RAY_RULES: list[tuple[str, dict[str, Any], int, str]] = [
    ("generations", {"generations": 12}, 5, "max_generations"),
    ("max_episodes", {"generations": None, "max_episodes": 100}, 4, "episode_budget"),
    ("patience", {"generations": 200, "patience": 6}, 16, "no_improvement"),
    ("tol_fun", {"generations": 200, "tol_fun": 0.05}, 18, "tol_fun"),
    ("target", {"generations": 200, "target": -0.02}, 3, "target_reached"),
]


@pytest.mark.parametrize("name, rules, cut, stop", RAY_RULES, ids=[r[0] for r in RAY_RULES])
def test_every_stop_rule_resumes_on_ray_as_in_process(
    ray_session: Any, tmp_path: Path, name: str, rules: dict[str, Any], cut: int, stop: str
) -> None:
    def cmaes() -> ephe.Optimizer:
        return ephe.CMAES(np.zeros(3), 0.5, seed=3, episode_seed=5)

    here, here_log = tmp_path / "here.json", tmp_path / "here.jsonl"
    reference = ephe.optimize(noisy_sphere, cmaes(), checkpoint=here, log=here_log, **rules)
    assert reference.stop == stop
    with ephe.ray.ActorPool(sphere_factory, 2) as pool:
        part, part_log = tmp_path / "part.json", tmp_path / "part.jsonl"
        first = ephe.ray.optimize(
            pool, cmaes(), checkpoint=part, log=part_log, eval_episodes=0,
            callback=lambda report, opt: report.generation + 1 == cut, **rules,
        )  # fmt: skip
        assert first.stop == "observer" and first.generations == cut
        # ray.optimize's generations count this call's: what is left of the run's.
        left = dict(rules)
        if left["generations"] is not None:
            left["generations"] -= cut
        second = ephe.ray.optimize(pool, ephe.load(part), checkpoint=part, log=part_log, **left)
    assert second.stop == stop and second.generations == reference.generations
    # Cut on Ray and resumed: the bytes of the uninterrupted run in one process.
    assert part.read_bytes() == here.read_bytes()
    assert part_log.read_bytes() == here_log.read_bytes()
    assert [r["iteration"] for r in second.rows] == list(range(1, reference.generations + 1))
