"""A run moves between Python and the CLI: same candidates, bit for bit, and one state file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import ephe
import numpy as np
import pytest

MEAN = [0.5, -1.0, 2.0]
COMMON = ["--seed", "11", "--episode-seed", "5", "--initial-mean", json.dumps(MEAN)]

# (CLI flags, the same optimizer built in Python)
CASES: dict[str, tuple[list[str], Callable[[], ephe.Optimizer]]] = {
    "ephe": (
        ["--method", "ephe", "--initial-std", "0.7", "--population", "8", "--elite", "3"],
        lambda: ephe.EPHE(MEAN, 0.7, population=8, elite=3, seed=11, episode_seed=5),
    ),
    "ephe_full": (
        ["--method", "ephe_full", "--initial-std", "[0.7, 0.2, 1.5]", "--population", "8",
         "--elite", "4"],
        lambda: ephe.EPHEFull(
            MEAN, [0.7, 0.2, 1.5], population=8, elite=4, seed=11, episode_seed=5
        ),
    ),
    "pgpe": (
        [
            "--method", "pgpe", "--initial-std", "[0.7, 0.2, 1.5]", "--learning-rate-mean",
            "0.2", "--learning-rate-std", "0.05", "--population", "6", "--symmetric",
        ],
        lambda: ephe.PGPE(
            MEAN, [0.7, 0.2, 1.5], 0.2, 0.05, population=6, symmetric=True, seed=11,
            episode_seed=5,
        ),
    ),
    "fd": (
        ["--method", "fd", "--perturbation", "0.3", "--learning-rate", "0.1", "--population", "7"],
        lambda: ephe.FD(MEAN, 0.3, 0.1, population=7, seed=11, episode_seed=5),
    ),
    "cmaes": (
        ["--method", "cmaes", "--initial-std", "0.7"],
        lambda: ephe.CMAES(MEAN, 0.7, seed=11, episode_seed=5),
    ),
    "ars": (
        ["--method", "ars", "--set", "directions=3", "--set", "top=2", "--set", "noise=0.2"],
        lambda: ephe.ARS(MEAN, directions=3, top=2, noise=0.2, seed=11, episode_seed=5),
    ),
}  # fmt: skip


def returns_of(params: np.ndarray) -> np.ndarray:
    """Positive, distinct returns (EPHE's raw weights need them)."""
    return 1.0 + np.exp(-((params - 0.3) ** 2).sum(axis=1))


def cli_candidates(out: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    params = np.array([c["params"] for c in out["candidates"]], dtype=np.float64)
    seeds = np.array([c["seed"] for c in out["candidates"]], dtype=np.uint64)
    return params, seeds


@pytest.mark.parametrize("method", sorted(CASES))
def test_python_asks_what_the_cli_asks_bit_for_bit(
    method: str, cli: Callable[..., Any], tmp_path: Path
) -> None:
    flags, build = CASES[method]
    state = tmp_path / "run.json"
    cli("init", "--state", str(state), *flags, *COMMON)
    made = build()
    # The same config gives the same state file, byte for byte.
    assert made.to_json() == state.read_text()
    loaded = ephe.load(state)
    assert type(loaded) is type(made) and loaded == made
    cli_params, cli_seeds = cli_candidates(cli("ask", "--state", str(state)))
    for opt in (made, loaded):
        x = opt.ask()
        assert x.dtype == np.float64 and x.shape == cli_params.shape
        assert x.tobytes() == cli_params.tobytes()
        assert opt.seeds is not None and opt.seeds.tobytes() == cli_seeds.tobytes()
        assert [opt.episode_seed(i) for i in range(len(x))] == cli_seeds.tolist()


@pytest.mark.parametrize("method", sorted(CASES))
def test_a_state_saved_by_python_goes_on_under_the_cli_and_back(
    method: str, cli: Callable[..., Any], tmp_path: Path
) -> None:
    _, build = CASES[method]
    opt = build()
    twin = build()  # the same run, told the same returns, entirely in Python
    for _ in range(2):
        for o in (opt, twin):
            o.tell(returns_of(o.ask()))
    state = tmp_path / "run.json"
    opt.save(state)
    status = cli("status", "--state", str(state))
    assert status["method"] == method and status["generation"] == 2
    assert status["pending"] is False
    assert np.array(status["mean"]).tobytes() == opt.mean.tobytes()
    assert status["last_report"]["returns"]["max"] == opt.last_report.max_return
    assert status == opt.status()
    params, _ = cli_candidates(cli("ask", "--state", str(state)))
    assert params.tobytes() == twin.ask().tobytes()
    returns = returns_of(params)
    (tmp_path / "r.json").write_text(json.dumps(returns.tolist()))
    report = cli("tell", "--state", str(state), "--returns", str(tmp_path / "r.json"))
    back = ephe.load(state)
    twin.tell(returns)
    assert back.generation == 3
    assert np.array(report["mean"]).tobytes() == back.mean.tobytes()
    assert back == twin
    assert back.to_json() == twin.to_json()


@pytest.mark.parametrize("method", ["cmaes", "ephe_full", "ephe"])
def test_a_cbor_state_file_holds_the_same_run(
    method: str, cli: Callable[..., Any], tmp_path: Path
) -> None:
    """`save("run.cbor")` writes CBOR (the tag d9 d9 f7 first) that the CLI goes on from
    and Python loads back equal; the same run in JSON gives the same candidates."""
    _, build = CASES[method]
    opt = build()
    opt.tell(returns_of(opt.ask()))
    binary, text = tmp_path / "run.cbor", tmp_path / "run.json"
    opt.save(binary)
    opt.save(text, overwrite=True)
    assert binary.read_bytes()[:3] == b"\xd9\xd9\xf7"
    assert ephe.load(binary) == ephe.load(text) == opt
    assert cli("status", "--state", str(binary)) == opt.status()
    asked = [cli_candidates(cli("ask", "--state", str(p)))[0] for p in (binary, text)]
    assert asked[0].tobytes() == asked[1].tobytes() == opt.ask().tobytes()


def test_python_goes_on_from_an_ask_of_the_cli(cli: Callable[..., Any], tmp_path: Path) -> None:
    """`ephe ask` records its candidates beside the state, and leaves the state as it was
    but for CMA-ES's first decomposition, which its draw made (kept so that the tell does not
    decompose again); Python's load picks the ask up (pending, the same candidates) and its
    tell is the CLI's."""
    flags, build = CASES["cmaes"]
    state = tmp_path / "run.json"
    cli("init", "--state", str(state), *flags, *COMMON)
    before = json.loads(state.read_bytes())
    params, _ = cli_candidates(cli("ask", "--state", str(state)))
    after = json.loads(state.read_bytes())
    assert after["optimizer"].pop("decomposition")["generation"] == 0
    assert after == before
    assert (tmp_path / "run.json.asked.json").exists()
    loaded = ephe.load(state)
    assert loaded.status()["pending"] is True
    assert loaded.ask().tobytes() == params.tobytes()
    twin = build()
    twin.ask()
    loaded.tell(returns_of(params))
    twin.tell(returns_of(params))
    assert loaded == twin
