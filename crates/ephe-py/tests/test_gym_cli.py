"""``python -m ephe.gym`` (issue 18, item 6): one command line for gymnasium runs, in this
process by default, that leaves the whole record (state, log, policy, and the results layout
of ``ephe run`` from the Rust writer); a run killed mid-way and resumed by the same command
ends with the same files, byte for byte."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import ephe
import numpy as np
import pytest

pytest.importorskip("gymnasium")
from ephe.gym import load_policy
from ephe.gym._cli import EVAL_GENERATION, main

FLAGS = ["--env", "CartPole-v1", "--generations", "12", "--seed", "3", "--final-episodes", "4"]
RECORD = ["state.json", "log.jsonl", "policy.json", "curves.csv", "final.csv", "summary.md"]


def test_a_run_leaves_the_whole_record(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main([*FLAGS, "--out", str(out), "--progress", "--no-progress"]) == 0
    names = {p.name for p in out.iterdir()}
    # The results layout of `ephe run` (the same writer), and the run's own record.
    for name in [*RECORD, "config.toml", "timing.json", "curves.svg", "curves.png"]:
        assert name in names, name
    header = (out / "curves.csv").read_text().splitlines()[1]
    assert header == (
        "method,run,iteration,mean_return,max_return,min_return,eval_return,mean_std,diverged"
    )
    rows = list(csv.DictReader((out / "curves.csv").read_text().splitlines()[1:]))
    assert len(rows) == 12 and all(r["eval_return"] for r in rows)  # evaluated every generation
    state = ephe.load(out / "state.json")
    assert state.generation == 12 and len(state.progress["evaluations"]) == 12
    # The saved policy is the final mean with the run's normaliser: it scores what final.csv
    # says, on the final evaluation's seeds.
    policy = load_policy(out / "policy.json")
    assert np.array_equal(policy.params, state.mean)
    seeds = [state.episode_seed(k, attempt=1, generation=EVAL_GENERATION) for k in range(4)]
    returns = policy.evaluate("CartPole-v1", seeds)
    final = next(csv.DictReader((out / "final.csv").read_text().splitlines()[1:]))
    assert float(final["eval_return"]) == float(np.mean(returns))


def test_a_killed_run_resumed_by_the_same_command_ends_the_same(tmp_path: Path) -> None:
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    flags = [*FLAGS, "--generations", "25", "--eval-episodes", "1", "--max-steps", "100"]
    assert main([*flags, "--out", str(straight)]) == 0
    child = subprocess.Popen(
        [sys.executable, "-m", "ephe.gym", *flags, "--out", str(killed)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    log = killed / "log.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and child.poll() is None:
        if log.is_file() and log.read_bytes().count(b"\n") >= 3:
            break
        time.sleep(0.005)
    if child.poll() is not None:
        pytest.fail("the run ended before it could be killed")
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    # The log line of a generation is written before its checkpoint: the kill may land
    # between the two, leaving the log one line ahead of the state (trimmed on resume).
    cut = ephe.load(killed / "state.json").generation
    assert 2 <= cut < 25 and not (killed / "summary.md").exists()
    assert main([*flags, "--out", str(killed)]) == 0  # the same command resumes
    for name in ["state.json", "log.jsonl", "policy.json", "curves.csv", "final.csv"]:
        assert (killed / name).read_bytes() == (straight / name).read_bytes(), name


def test_every_method_runs_and_bad_settings_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    short = ["--env", "CartPole-v1", "--generations", "2", "--final-episodes", "1"]
    for method, extra in [
        ("cmaes", []),
        ("ephe_full", []),
        ("fd", ["--set", "perturbation=0.1", "--set", "learning_rate=0.01"]),
        ("pgpe", ["--set", "learning_rate_mean=0.01", "--set", "learning_rate_std=0.005"]),
        ("restarts", ["--base", "ephe", "--restart-set", "patience=5"]),
        ("ephe", ["--set", 'sigma_estimate="unbiased"', "--set", "step_size_control=true"]),
    ]:
        out = tmp_path / method
        assert main([*short, "--method", method, *extra, "--out", str(out)]) == 0, method
        assert ephe.load(out / "state.json").method == method
    # PGPE has no default learning rates: the message says how to give them.
    assert main([*short, "--method", "pgpe", "--out", str(tmp_path / "p2")]) == 1
    assert "--set" in capsys.readouterr().err
    assert main([*short, "--set", "nonsense", "--out", str(tmp_path / "x")]) == 1
    assert "KEY=JSON" in capsys.readouterr().err
    # Another config in the same directory is refused; --fresh starts over.
    out = tmp_path / "cmaes"
    assert main([*short, "--method", "cmaes", "--population", "8", "--out", str(out)]) == 1
    assert "another config" in capsys.readouterr().err
    assert (
        main([*short, "--method", "cmaes", "--population", "8", "--out", str(out), "--fresh"]) == 0
    )
    assert ephe.load(out / "state.json").population == 8
