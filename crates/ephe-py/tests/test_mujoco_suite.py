"""The MuJoCo suite's smoke run (issue 20): seconds of Swimmer-v5 for two methods, through the
same script and run directories as the full suite (crates/ephe-py/bench/mujoco_suite.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SUITE = Path(__file__).resolve().parents[1] / "bench" / "mujoco_suite.py"


def test_the_smoke_suite_leaves_whole_records_and_a_table(tmp_path: Path) -> None:
    pytest.importorskip(
        "mujoco", reason="MuJoCo is not installed (pip install 'gymnasium[mujoco]')"
    )
    out = tmp_path / "suite"
    done = subprocess.run(
        [sys.executable, str(SUITE), "--smoke", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    for method in ("ephe_smooth_mirror", "ars"):
        run = out / "Swimmer-v5" / method / "seed0"
        for name in ("state.json", "final.csv", "timing.json", "summary.md", "policy.json"):
            assert (run / name).is_file(), f"{run / name} is missing"
    table = (out / "README.md").read_text(encoding="utf-8")
    assert "| Swimmer-v5 (60 episodes) | ars | 1 |" in table, table
    assert "| Swimmer-v5 (60 episodes) | ephe_smooth_mirror | 1 |" in table, table
    # The task's figure, linked from the table.
    figure = out / "figures" / "Swimmer-v5.svg"
    assert figure.read_text(encoding="utf-8").lstrip().startswith("<?xml"), figure
    assert "(figures/Swimmer-v5.svg)" in table, table
    # A second call finds both runs finished and runs nothing.
    again = subprocess.run(
        [sys.executable, str(SUITE), "--smoke", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert again.returncode == 0 and "==" not in again.stdout, again.stdout


def test_an_unknown_method_or_seed_is_refused_before_anything_runs(tmp_path: Path) -> None:
    for flags, wanted in (
        (["--methods", "ephe,nope"], "unknown method nope"),
        (["--tasks", "Ant-v5"], "unknown task Ant-v5"),
        (["--seeds", "0,x"], "--seeds takes non-negative integers"),
    ):
        done = subprocess.run(
            [sys.executable, str(SUITE), *flags, "--out", str(tmp_path / "suite")],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 2 and wanted in done.stderr, done.stderr
        assert not (tmp_path / "suite").exists()
