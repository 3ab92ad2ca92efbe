"""Nothing is lost (issue 17), from Python: a std that overflows sampling is refused when
built, a save never silently undoes a concurrent ``ephe tell``, ``ephe.open`` and
``ephe.optimize(checkpoint=)`` hold the state's lock against the CLI, links reach one file
and one lock, a NaN return is an invalid episode, and long asks and tells release the GIL."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

import ephe
import numpy as np
import pytest

N = 6


def make() -> ephe.Optimizer:
    return ephe.EPHE([0.5, -1.0, 2.0], 0.7, population=N, elite=2, seed=3, episode_seed=9)


def returns_of(params: np.ndarray) -> np.ndarray:
    """Positive, distinct returns (EPHE's raw weights need them)."""
    return 1.0 + np.exp(-((params - 0.3) ** 2).sum(axis=1))


def value(params: np.ndarray, seed: int) -> float:
    return float(1.0 + np.exp(-((params - 0.3) ** 2).sum()) + (seed % 1000) * 1e-6)


@pytest.fixture
def run_cli(ephe_bin: Path) -> Callable[..., subprocess.CompletedProcess[str]]:
    """Runs `ephe ARGS...` and returns the finished process, whatever its exit code."""

    def run(*args: str | os.PathLike[str]) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [str(ephe_bin), *map(str, args)],
            capture_output=True,
            text=True,
            check=False,
            timeout=120,
        )

    return run


def assert_in_use(done: subprocess.CompletedProcess[str]) -> None:
    """The CLI refused the state because this process holds its lock."""
    assert done.returncode == 1, (done.returncode, done.stdout, done.stderr)
    assert f"is in use by process {os.getpid()}" in done.stderr, done.stderr


def cli_ask_tell(run_cli: Callable[..., Any], state: Path, tmp_path: Path) -> None:
    """One generation told by the CLI: `ephe ask`, then `ephe tell` (returns other than
    those the tests tell from Python, so that the two generations differ)."""
    asked = run_cli("ask", "--state", state)
    assert asked.returncode == 0, asked.stderr
    params = np.array([c["params"] for c in json.loads(asked.stdout)["candidates"]])
    returns = tmp_path / "cli-returns.json"
    returns.write_text(json.dumps((returns_of(params) + np.arange(len(params))).tolist()))
    told = run_cli("tell", "--state", state, "--returns", returns)
    assert told.returncode == 0, told.stderr


def lock_waiters(lock_file: Path) -> int:
    """How many processes or threads are blocked waiting for the flock on `lock_file`
    (the kernel's list, /proc/locks: waiters are the lines with "->")."""
    inode = os.stat(lock_file).st_ino
    count = 0
    for line in Path("/proc/locks").read_text().splitlines():
        fields = line.split()
        if "->" in fields and fields[fields.index("->") + 1] == "FLOCK":
            device_inode = fields[fields.index("->") + 5]
            if int(device_inode.rsplit(":", 1)[1]) == inode:
                count += 1
    return count


def wait_for_lock_waiter(lock_file: Path, deadline: float = 60.0) -> None:
    """Returns once something waits for the lock on `lock_file` (polled, with a deadline)."""
    end = time.monotonic() + deadline
    while lock_waiters(lock_file) == 0:
        assert time.monotonic() < end, f"nothing waited for {lock_file}"
        time.sleep(0.005)


needs_proc_locks = pytest.mark.skipif(
    not Path("/proc/locks").exists(), reason="needs Linux's /proc/locks"
)

# --- a std that overflows sampling ------------------------------------------------------

BUILDERS: dict[str, Callable[[list[float], float], ephe.Optimizer]] = {
    "ephe": lambda m, s: ephe.EPHE(m, s, population=6, elite=2),
    "ephe_full": lambda m, s: ephe.EPHEFull(m, s, population=6, elite=2),
    "pgpe": lambda m, s: ephe.PGPE(m, s, 0.1, 0.05, population=6),
    "pgpe_symmetric": lambda m, s: ephe.PGPE(m, s, 0.1, 0.05, population=6, symmetric=True),
    "fd": lambda m, s: ephe.FD(m, s, 0.1, population=6),
    "cmaes": lambda m, s: ephe.CMAES(m, s),
    "ars": lambda m, s: ephe.ARS(m, noise=s, directions=3),
}


@pytest.mark.parametrize("method", sorted(BUILDERS))
@pytest.mark.parametrize("std", [1e308, 2e307])
def test_a_std_that_overflows_sampling_is_refused_when_built(method: str, std: float) -> None:
    # Before, ephe.EPHE([0.0], 1e308) was built and its ask() handed out inf.
    with pytest.raises(ephe.EpheError, match=r"range of f64|covariance holds inf"):
        BUILDERS[method]([0.0], std)


@pytest.mark.parametrize("method", sorted(BUILDERS))
@pytest.mark.parametrize("std", [1e308, 2e307, 3e306, 2.8e306, 1e306, 1e300, 1e150, 1.0])
@pytest.mark.parametrize("mean", [[0.0], [1e308], [-1.7e308, 0.0], [1e300, -1e300]])
def test_whatever_is_built_asks_finite_candidates_and_round_trips(
    method: str, std: float, mean: list[float]
) -> None:
    try:
        opt = BUILDERS[method](mean, std)
    except ephe.EpheError:
        return  # refused when built: nothing to check
    x = opt.ask()
    assert np.isfinite(x).all()
    back = ephe.from_json(opt.to_json())
    assert back == opt and back.ask().tobytes() == x.tobytes()


def test_the_largest_accepted_std_is_close_to_the_limit() -> None:
    # The limit is |mean| + 64 std finite: 2.8e306 is accepted, 3e306 is not (so the
    # check is not simply "std < 1e300").
    assert np.isfinite(ephe.EPHE([0.0], 2.8e306).ask()).all()
    with pytest.raises(ephe.EpheError, match="range of f64"):
        ephe.EPHE([0.0], 3e306)


# --- save refuses a file that changed since it was read or saved ------------------------


def test_a_save_after_a_cli_tell_is_refused_and_overwrite_replaces(
    run_cli: Callable[..., Any], tmp_path: Path
) -> None:
    state = tmp_path / "run.json"
    make().save(state)
    opt = ephe.load(state)
    assert opt.path == str(state.resolve())
    opt.tell(returns_of(opt.ask()))
    cli_ask_tell(run_cli, state, tmp_path)  # another process told meanwhile
    cli_text = state.read_text()
    assert ephe.load(state).generation == 1
    with pytest.raises(ephe.EpheError, match=r"run\.json changed since this state was read"):
        opt.save()
    with pytest.raises(ephe.EpheError, match="changed since"):
        opt.save(state)  # the same file by name
    assert state.read_text() == cli_text  # the CLI's generation is kept
    opt.save(overwrite=True)
    assert state.read_text() == opt.to_json() != cli_text
    opt.tell(returns_of(opt.ask()))
    opt.save()  # its own save is the new reference: no overwrite needed
    assert ephe.load(state) == opt and opt.generation == 2


def test_a_save_after_a_fresh_load_works_and_the_fingerprint_follows_the_saves(
    run_cli: Callable[..., Any], tmp_path: Path
) -> None:
    state = tmp_path / "run.json"
    make().save(state)
    cli_ask_tell(run_cli, state, tmp_path)
    opt = ephe.load(state)  # loaded after the CLI's tell: nothing to refuse
    for generation in (2, 3, 4):  # load -> tell -> save -> tell -> save -> ...
        opt.tell(returns_of(opt.ask()))
        opt.save()
        assert ephe.load(state) == opt and opt.generation == generation
    cli_ask_tell(run_cli, state, tmp_path)  # the CLI goes on from the Python saves
    again = ephe.load(state)
    assert again.generation == 5
    opt.tell(returns_of(opt.ask()))
    with pytest.raises(ephe.EpheError, match="changed since"):
        opt.save()
    again.tell(returns_of(again.ask()))
    again.save()
    assert ephe.load(state).generation == 6


def test_save_defaults_to_the_last_file_and_needs_a_path_otherwise(tmp_path: Path) -> None:
    opt = make()
    assert opt.path is None
    with pytest.raises(ephe.EpheError, match="give the path"):
        opt.save()
    first, second = tmp_path / "a.json", tmp_path / "b.json"
    opt.save(first)
    opt.save(second)  # another file: no fingerprint of it to check
    assert opt.path == str(second.resolve())
    opt.tell(returns_of(opt.ask()))
    opt.save()
    assert ephe.load(second) == opt and ephe.load(first).generation == 0


# --- ephe.open holds the lock ------------------------------------------------------------


def test_open_holds_the_lock_for_the_with_block(
    run_cli: Callable[..., Any], tmp_path: Path
) -> None:
    state = tmp_path / "run.json"
    make().save(state)
    with ephe.open(state) as opt:
        assert opt.locked and opt.path == str(state.resolve())
        assert_in_use(run_cli("ask", "--state", state))
        opt.tell(returns_of(opt.ask()))
        opt.save()  # under the lock it holds: no self-deadlock, no "in use"
        assert_in_use(run_cli("ask", "--state", state))
        opt.tell(returns_of(opt.ask()))
        opt.save()
        # another optimizer cannot take it either (and is told that this process has it)
        mine = rf"in use by process {os.getpid()}, this one: another optimizer holds it"
        with pytest.raises(ephe.EpheError, match=mine):
            make().save(state)
        with pytest.raises(ephe.EpheError, match=mine):
            ephe.open(state)
    assert not opt.locked
    asked = run_cli("ask", "--state", state)
    assert asked.returncode == 0, asked.stderr
    assert json.loads(asked.stdout)["generation"] == 2
    # after the block, the optimizer saves like a loaded one (lock taken, file checked):
    # the CLI's ask left the state as it was (its candidates are recorded beside it) ...
    opt.release()  # nothing held: nothing happens
    opt.save()
    # ... and its tell changed it
    params = np.array([c["params"] for c in json.loads(asked.stdout)["candidates"]])
    (tmp_path / "r.json").write_text(json.dumps(returns_of(params).tolist()))
    told = run_cli("tell", "--state", state, "--returns", tmp_path / "r.json")
    assert told.returncode == 0, told.stderr
    with pytest.raises(ephe.EpheError, match="changed since"):
        opt.save()


def test_the_lock_is_released_when_the_block_raises(
    run_cli: Callable[..., Any], tmp_path: Path
) -> None:
    state = tmp_path / "run.json"
    make().save(state)
    with pytest.raises(KeyError), ephe.open(state) as opt:
        raise KeyError("the evaluation failed")
    assert not opt.locked
    assert run_cli("ask", "--state", state).returncode == 0


@needs_proc_locks
def test_open_with_wait_waits_for_the_lock(tmp_path: Path) -> None:
    state = tmp_path / "run.json"
    make().save(state)
    got: list[Any] = []
    with ephe.open(state) as holder:
        waiter = threading.Thread(target=lambda: got.append(ephe.open(state, wait=True)))
        waiter.start()
        wait_for_lock_waiter(tmp_path / "run.json.lock")  # blocked in flock, without the GIL
        assert got == []
        holder.tell(returns_of(holder.ask()))
        holder.save()
    waiter.join(60)
    assert not waiter.is_alive() and len(got) == 1
    opened = got[0]
    assert opened.locked and opened.generation == 1  # it read the file after the save
    opened.release()


@pytest.mark.parametrize("kind", ["missing", "directory"])
def test_open_of_no_state_file_fails_and_creates_nothing(kind: str, tmp_path: Path) -> None:
    target = tmp_path / "run.json"
    if kind == "directory":
        target.mkdir()
    before = sorted(os.listdir(tmp_path))
    with pytest.raises(ephe.EpheError, match="is not a state file"):
        ephe.open(target)
    with pytest.raises(ephe.EpheError, match="is not a state file"):
        ephe.open(target, wait=True)
    assert sorted(os.listdir(tmp_path)) == before  # no run.json.lock
    with pytest.raises(ephe.EpheError):
        ephe.open(tmp_path / "no" / "dir" / "run.json")
    assert sorted(os.listdir(tmp_path)) == before


# --- ephe.optimize(checkpoint=) holds the lock for the whole run ------------------------


def test_optimize_holds_the_checkpoint_lock_for_the_whole_run(
    run_cli: Callable[..., Any], tmp_path: Path
) -> None:
    state = tmp_path / "run.json"
    opt = make()
    opt.save(state)
    seen: list[tuple[int, int]] = []

    def callback(report: ephe.Report, o: ephe.Optimizer) -> None:
        # The checkpoint of this generation is written, and still locked.
        seen.append((report.generation, ephe.load(state).generation))
        assert_in_use(run_cli("ask", "--state", state))
        assert o.path == str(state.resolve())

    result = ephe.optimize(value, opt, generations=3, checkpoint=state, callback=callback)
    assert len(result.reports) == 3
    assert seen == [(0, 1), (1, 2), (2, 3)]
    asked = run_cli("ask", "--state", state)
    assert asked.returncode == 0, asked.stderr
    params = np.array([c["params"] for c in json.loads(asked.stdout)["candidates"]])
    assert params.tobytes() == opt.ask().tobytes()  # the last checkpoint is the final state
    # The optimizer's reference is the last checkpoint, which the CLI's ask left as it
    # was (its candidates are recorded beside it): the optimizer saves over it, its
    # candidates pending, and the CLI's tell of them goes on from there ...
    opt.save()
    (tmp_path / "r.json").write_text(json.dumps(returns_of(params).tolist()))
    told = run_cli("tell", "--state", state, "--returns", tmp_path / "r.json")
    assert told.returncode == 0, told.stderr
    # ... after which the file changed since the optimizer saved it.
    with pytest.raises(ephe.EpheError, match="changed since"):
        opt.save()


def test_optimize_refuses_a_checkpoint_that_changed_since_it_was_read(
    run_cli: Callable[..., Any], tmp_path: Path
) -> None:
    state = tmp_path / "run.json"
    make().save(state)
    opt = ephe.load(state)
    cli_ask_tell(run_cli, state, tmp_path)
    text = state.read_text()
    calls: list[int] = []

    def objective(params: np.ndarray, seed: int) -> float:
        calls.append(seed)
        return value(params, seed)

    with pytest.raises(ephe.EpheError, match="changed since"):
        ephe.optimize(objective, opt, generations=2, checkpoint=state)
    assert calls == [] and state.read_text() == text and opt.generation == 0


def test_optimize_with_an_open_state_shares_its_lock(
    run_cli: Callable[..., Any], tmp_path: Path
) -> None:
    state = tmp_path / "run.json"
    make().save(state)
    with ephe.open(state) as opt:

        def callback(report: ephe.Report, o: ephe.Optimizer) -> None:
            if report.generation == 0:
                assert o.locked
                o.save()  # its lock, and the checkpoint just written is its reference
                o.release()  # the optimizer lets go; the run keeps its share
                assert not o.locked
            else:
                # without its own lock, a save contends with the run's
                with pytest.raises(ephe.EpheError, match="in use"):
                    o.save()
            assert_in_use(run_cli("ask", "--state", state))

        ephe.optimize(value, opt, generations=2, checkpoint=state, callback=callback)
        assert not opt.locked
        assert ephe.load(state) == opt and opt.generation == 2
    assert run_cli("ask", "--state", state).returncode == 0


def test_optimize_refuses_a_checkpoint_locked_by_someone_else(
    run_cli: Callable[..., Any], tmp_path: Path
) -> None:
    state = tmp_path / "run.json"
    make().save(state)
    with ephe.open(state):
        with pytest.raises(ephe.EpheError, match="in use"):
            ephe.optimize(value, make(), generations=1, checkpoint=state)
    assert ephe.load(state).generation == 0


# --- symbolic links: one file, one lock ---------------------------------------------------


def test_a_save_through_a_link_writes_its_target_and_keeps_the_link(tmp_path: Path) -> None:
    real, link = tmp_path / "real.json", tmp_path / "link.json"
    link.symlink_to("real.json")
    opt = make()
    opt.save(link)
    assert link.is_symlink() and os.readlink(link) == "real.json"
    assert real.is_file() and not real.is_symlink() and real.read_text() == opt.to_json()
    assert opt.path == str(real.resolve())
    assert (tmp_path / "real.json.lock").exists() and not (tmp_path / "link.json.lock").exists()
    loaded = ephe.load(link)
    loaded.tell(returns_of(loaded.ask()))
    loaded.save(link)
    assert link.is_symlink() and ephe.load(real) == loaded
    # the fingerprint is of the one file, whichever name saves
    opt.tell(returns_of(opt.ask()))
    with pytest.raises(ephe.EpheError, match="changed since"):
        opt.save(real)


def test_the_link_and_the_real_name_share_one_lock(
    run_cli: Callable[..., Any], tmp_path: Path
) -> None:
    real, link = tmp_path / "real.json", tmp_path / "link.json"
    link.symlink_to("real.json")
    opt = make()
    opt.ask()
    opt.save(real)  # with its candidates pending
    returns = tmp_path / "r.json"
    returns.write_text(json.dumps(returns_of(opt.ask()).tolist()))
    with ephe.open(real):
        assert_in_use(run_cli("tell", "--state", link, "--returns", returns))
    with ephe.open(link):
        assert_in_use(run_cli("tell", "--state", real, "--returns", returns))
        with pytest.raises(ephe.EpheError, match="in use"):
            make().save(real)
    assert ephe.load(real) == opt
    told = run_cli("tell", "--state", link, "--returns", returns)
    assert told.returncode == 0, told.stderr
    assert ephe.load(real).generation == 1 and link.is_symlink()
    assert not (tmp_path / "link.json.lock").exists()


@needs_proc_locks
def test_a_cli_tell_through_the_link_queues_behind_a_python_save_by_the_real_name(
    ephe_bin: Path, tmp_path: Path
) -> None:
    real, link = tmp_path / "real.json", tmp_path / "link.json"
    link.symlink_to("real.json")
    make().save(real)
    twin = make()  # the same run entirely in Python
    with ephe.open(real) as opt:
        opt.tell(returns_of(opt.ask()))
        twin.tell(returns_of(twin.ask()))
        second = returns_of(opt.ask())  # the returns of generation 1, told by the CLI
        (tmp_path / "r.json").write_text(json.dumps(second.tolist()))
        cli = subprocess.Popen(
            [str(ephe_bin), "tell", "--wait", "--state", str(link), "--returns",
             str(tmp_path / "r.json")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            wait_for_lock_waiter(tmp_path / "real.json.lock")  # the CLI waits for our lock
            opt.save(real)  # generation 1, with its candidates pending
        finally:
            opt.release()
            _, err = cli.communicate(timeout=120)
    assert cli.returncode == 0, err
    twin.ask()
    twin.tell(second)
    assert ephe.load(real) == twin and twin.generation == 2 and link.is_symlink()


# --- a NaN return is an invalid episode --------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("batch", [False, True])
def test_a_non_finite_return_is_an_invalid_episode_retried(bad: float, batch: bool) -> None:
    opt = make()
    generations = 3
    first = {
        opt.episode_seed(0, attempt=0, generation=g) for g in range(generations)
    }  # candidate 0, attempt 0
    calls: list[int] = []

    def per_candidate(params: np.ndarray, seed: int) -> float:
        calls.append(seed)
        return bad if seed in first else value(params, seed)

    def batched(params: np.ndarray, seeds: np.ndarray) -> list[float]:
        return [per_candidate(p, int(s)) for p, s in zip(params, seeds)]

    result = ephe.optimize(batched if batch else per_candidate, opt, generations=generations,
                           batch=batch)  # fmt: skip
    assert result.stop == "max_generations" and len(result.reports) == generations
    assert result.invalid == generations and result.episodes == generations * (N + 1)
    for g in range(generations):
        assert (
            opt.episode_seed(0, attempt=1, generation=g) in calls
        )  # retried with attempt 1's seed
    # The same run as with None for those episodes (the rule for an invalid episode).
    twin = make()
    ephe.optimize(lambda p, s: None if s in first else value(p, s), twin, generations=generations)
    assert twin == opt


def test_an_objective_that_always_returns_nan_ends_as_invalid() -> None:
    opt = make()
    calls: list[int] = []

    def objective(params: np.ndarray, seed: int) -> float:
        calls.append(seed)
        return float("nan")

    with pytest.raises(
        ephe.EpheError,
        match=r"candidate 0 of generation 0 was invalid 3 times \(last: the return is NaN",
    ):
        ephe.optimize(objective, opt, generations=5, max_invalid=2)
    # every candidate, attempts 0, 1 and 2 (candidate 0 first in each round)
    assert len(calls) == 3 * N
    assert calls[::N] == [
        opt.episode_seed(0, attempt=attempt, generation=0) for attempt in range(3)
    ]
    assert opt.generation == 0 and opt.pending  # the generation is left untold


# --- ask and tell release the GIL --------------------------------------------------------


def test_ask_and_tell_release_the_gil() -> None:
    """(CMA-ES at 300 parameters: long enough to be run without the GIL; shorter calls keep
    it.) With a switch interval of 1000 s, a thread waiting for the GIL gets it only when the
    running thread releases it. A thread woken just before a loop of native ask/tell calls
    (no Python code in between that could release the GIL) must run during one of them,
    and then finds the optimizer borrowed (it runs inside the call, not between calls)."""
    opt = ephe.CMAES(np.zeros(300), 1.0, seed=1)
    state = opt._state
    returns = np.arange(float(opt.population))
    state.ask()
    state.tell(returns)  # the first generation outside the measurement

    def run_during(work: Callable[[list[str]], None]) -> list[str]:
        go = threading.Lock()
        go.acquire()
        seen: list[str] = []

        def probe() -> None:
            with go:
                try:
                    seen.append(f"generation {state.generation}")
                except RuntimeError as e:  # PyO3: the optimizer is mutably borrowed
                    seen.append(f"busy: {e}")

        thread = threading.Thread(target=probe)
        thread.start()  # it waits on `go`, without the GIL
        old = sys.getswitchinterval()
        sys.setswitchinterval(1000.0)
        try:
            go.release()  # the probe wakes, then waits for the GIL
            work(seen)
            result = list(seen)  # what the probe did before the GIL was released here
        finally:
            sys.setswitchinterval(old)
        thread.join(60)
        assert not thread.is_alive()
        return result

    def busy(seen: list[str]) -> None:  # the control: Python code that never releases the GIL
        end = time.perf_counter() + 0.2
        while time.perf_counter() < end:
            pass

    assert run_during(busy) == []  # the harness does detect a thread that kept the GIL

    def ask_tell(seen: list[str]) -> None:
        # Generations until the probe has run (or 2 s): each call without the GIL lasts
        # about 1 ms at 300 parameters, and the probe may need several of them before it is
        # scheduled, on a loaded machine or when other threads (a logger's) wait for the GIL
        # too. Reading `seen` here is Python code, which never releases the GIL.
        end = time.perf_counter() + 2.0
        while not seen and time.perf_counter() < end:
            state.ask()
            state.tell(returns)

    seen = run_during(ask_tell)
    assert len(seen) == 1 and seen[0].startswith("busy"), seen


# --- a fresh optimizer never replaces a run unasked (issue 18) ------------------------------


def test_a_fresh_optimizer_does_not_overwrite_an_existing_run(tmp_path: Path) -> None:
    state = tmp_path / "run.json"

    def objective(p: np.ndarray, seed: int) -> float:
        return -float(np.sum(p**2))

    first = ephe.EPHE(np.zeros(2), 1.0, weights="rank")
    ephe.optimize(objective, first, generations=3, checkpoint=state)
    before = state.read_bytes()
    for attempt in (
        lambda: ephe.EPHE(np.zeros(2), 1.0, weights="rank").save(state),
        lambda: ephe.optimize(
            objective, ephe.EPHE(np.zeros(2), 1.0, weights="rank"), generations=1, checkpoint=state
        ),
    ):
        with pytest.raises(ephe.EpheError, match=r"already exists.*load it.*overwrite=True"):
            attempt()
        assert state.read_bytes() == before
    # Loaded, the run goes on; asked, a fresh one replaces it.
    ephe.optimize(objective, ephe.load(state), generations=5, checkpoint=state)
    assert ephe.load(state).generation == 5
    fresh = ephe.EPHE(np.zeros(2), 1.0, weights="rank")
    ephe.optimize(objective, fresh, generations=1, checkpoint=state, overwrite=True)
    assert ephe.load(state).generation == 1
    other = tmp_path / "empty.json"
    other.write_bytes(b"")
    ephe.EPHE(np.zeros(2), 1.0).save(other)  # an empty file holds no run
    assert ephe.load(other).generation == 0


def test_a_gym_objective_without_end_generation_warns_once() -> None:
    gym = pytest.importorskip("ephe.gym")
    objective = gym.GymObjective("CartPole-v1", max_steps=2)
    params = np.zeros(objective.dim)
    with pytest.warns(RuntimeWarning, match="end_generation") as caught:
        for seed in range(gym.UPDATE_WARNING_EPISODES + 5):
            objective(params, seed)
    assert len([w for w in caught if "end_generation" in str(w.message)]) == 1
    objective.end_generation()  # resets the count: no warning within a generation
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for seed in range(20):
            objective(params, seed)
    assert "GymObjective" in dir(gym) and "np" not in dir(gym) and "Any" not in dir(gym)
    assert "optimize" in dir(ephe) and "np" not in dir(ephe)
