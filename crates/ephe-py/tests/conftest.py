"""Shared fixtures: the `ephe` binary (the CLI the package must agree with) and a runner."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any, Callable

import pytest

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="session")
def ephe_bin() -> Path:
    """target/release/ephe (or $EPHE_BIN); scripts/test.sh builds it before pytest."""
    path = Path(os.environ.get("EPHE_BIN", ROOT / "target" / "release" / "ephe"))
    if not path.is_file():
        pytest.fail(f"the ephe binary {path} is missing: run `cargo build --release -p ephe-cli`")
    return path


CliRunner = Callable[..., Any]


@pytest.fixture
def cli(ephe_bin: Path) -> CliRunner:
    """Runs `ephe ARGS...`; returns its stdout parsed as JSON (or the text when it is not)."""

    def run(*args: str, json_out: bool = True) -> Any:
        done = subprocess.run(
            [str(ephe_bin), *args], capture_output=True, text=True, check=False, timeout=120
        )
        assert done.returncode == 0, f"ephe {' '.join(args)} failed: {done.stderr}"
        return json.loads(done.stdout) if json_out else done.stdout

    return run
