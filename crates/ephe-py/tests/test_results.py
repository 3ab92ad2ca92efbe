"""ephe.results.write_results: the directory of ``ephe run``, written from Python by the same
Rust writer; compared with one the CLI wrote."""

from __future__ import annotations

import csv
import hashlib
import math
import subprocess
from pathlib import Path
from typing import Any

import ephe
import numpy as np
import pytest
from ephe.results import FinalEvaluation, Row, RunRecord, write_results

# The package supports Python 3.9; the TOML reader of the checks is 3.11's.
tomllib = pytest.importorskip("tomllib")

ROOT = Path(__file__).resolve().parents[3]

CLI_FINAL_NOTE = (
    "The final mean (theta for FD) on the task's evaluation protocol; a run succeeds when at "
    "least 9 of its 10 evaluation episodes succeed."
)


def read_csv(path: Path) -> tuple[str, list[str], list[list[str]]]:
    """The hash line, the header and the rows of a CSV file ephe wrote."""
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# config sha256 ")
    rows = list(csv.reader(lines[1:]))
    return lines[0], rows[0], rows[1:]


def opt(cell: str) -> float | None:
    return None if cell == "" else float(cell)


def records_from_cli(out: Path) -> list[RunRecord]:
    """The CLI's runs, read back from its curves.csv and final.csv."""
    _, head, rows = read_csv(out / "curves.csv")
    col = {c: i for i, c in enumerate(head)}
    _, fhead, finals = read_csv(out / "final.csv")
    fcol = {c: i for i, c in enumerate(fhead)}
    records = []
    for f in finals:
        label, run = f[fcol["method"]], int(f[fcol["run"]])
        mine = [r for r in rows if r[col["method"]] == label and int(r[col["run"]]) == run]
        records.append(
            RunRecord(
                label=label,
                run=run,
                rows=[
                    Row(
                        iteration=int(r[col["iteration"]]),
                        mean_return=float(r[col["mean_return"]]),
                        max_return=float(r[col["max_return"]]),
                        min_return=float(r[col["min_return"]]),
                        eval_return=opt(r[col["eval_return"]]),
                        mean_std=opt(r[col["mean_std"]]),
                        diverged=r[col["diverged"]] == "1",
                    )
                    for r in mine
                ],
                final_params=[float(x) for x in f[fcol["diverged_at"] + 1 :]],
                evaluation=FinalEvaluation(
                    mean=float(f[fcol["eval_return"]]),
                    successes=int(f[fcol["eval_successes"]]),
                    episodes=10,
                    success=f[fcol["success"]] == "1",
                ),
                diverged_at=None if f[fcol["diverged_at"]] == "" else int(f[fcol["diverged_at"]]),
            )
        )
    return records


def without_cli_sections(summary: str) -> str:
    """summary.md without the CLI's own sections (the claims, the discussion)."""
    start = min(
        (summary.index(h) for h in ("\n## The paper's claims", "\n## Discussion") if h in summary),
        default=None,
    )
    if start is None:
        return summary
    return summary[:start] + summary[summary.index("\n## Figures") :]


@pytest.fixture(scope="module")
def cli_dir(ephe_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli")
    done = subprocess.run(
        [
            str(ephe_bin),
            "run",
            str(ROOT / "experiments" / "fig2_cartpole.toml"),
            "--runs",
            "2",
            "--iterations",
            "3",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return out / "fig2_cartpole"


def test_a_python_directory_is_the_clis(cli_dir: Path, tmp_path: Path) -> None:
    config = tomllib.loads((cli_dir / "config.toml").read_text())
    paper = {m["label"]: m["paper_success"] for m in config["methods"] if "paper_success" in m}
    _, final_head, _ = read_csv(cli_dir / "final.csv")
    out = tmp_path / "py"
    write_results(
        out,
        name=config["name"],
        title=config["title"],
        task=config["task"]["task"],
        description=config["description"],
        config=config,
        runs=records_from_cli(cli_dir),
        seconds=1.5,
        param_names=final_head[6:],
        iterations=config["iterations"],
        paper_success=paper,
        final_policies_note=CLI_FINAL_NOTE,
    )
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(p.name for p in cli_dir.iterdir())
    assert names == [
        "config.toml",
        "curves.csv",
        "curves.png",
        "curves.svg",
        "eval_curves.png",
        "eval_curves.svg",
        "final.csv",
        "success.png",
        "success.svg",
        "summary.md",
        "timing.json",
    ]

    # config.toml: the same configuration (keys sorted), its hash the CLI's rule.
    text = (out / "config.toml").read_text()
    first, second, body = text.split("\n", 2)
    assert first == f"# ephe experiment {config['name']}, fully resolved (defaults filled in)."
    digest = hashlib.sha256(body.encode()).hexdigest()[:16]
    assert second == f"# config sha256 {digest}"
    assert tomllib.loads(body) == config

    # The CSV files: the same header and rows, byte for byte; the hash line is ours.
    for name in ("curves.csv", "final.csv"):
        mine, theirs = (out / name).read_text(), (cli_dir / name).read_text()
        assert mine.split("\n", 1)[0] == f"# config sha256 {digest}"
        assert mine.split("\n", 1)[1] == theirs.split("\n", 1)[1], name

    # summary.md: the CLI's but for the hash and its own sections.
    cli_hash = (cli_dir / "config.toml").read_text().split("\n")[1].split()[-1]
    theirs = without_cli_sections((cli_dir / "summary.md").read_text())
    assert (out / "summary.md").read_text() == theirs.replace(cli_hash, digest)

    assert (out / "timing.json").read_text() == '{"seconds":1.5}\n'
    for stem in ("curves", "eval_curves", "success"):
        assert (out / f"{stem}.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
        assert (out / f"{stem}.svg").read_text().startswith("<svg")


def ray_like_rows(n: int, base: float) -> list[dict[str, Any]]:
    """Rows as ephe.ray reports them (numpy numbers, NaN where not evaluated, extra keys)."""
    return [
        {
            "iteration": np.int64(i),
            "mean_return": np.float64(base + i),
            "max_return": base + i + 1.0,
            "min_return": base + i - 1.0,
            "eval_return": base if i % 2 == 0 else math.nan,
            "mean_std": 0.5 / i,
            "episodes": 20 * i,
        }
        for i in range(1, n + 1)
    ]


def test_python_data_nested_configs_and_runs_that_stop_early(tmp_path: Path) -> None:
    runs = [
        RunRecord(
            label="ephe",
            run=r,
            rows=[Row.from_dict(d) for d in ray_like_rows(4 - r, 10.0 * r)],
            final_params=list(np.array([1.0, 2.0]) * r),
            evaluation=FinalEvaluation.from_returns([480.0] * 9 + [10.0], success_return=475.0),
        )
        for r in range(2)
    ]
    runs.append(RunRecord(label="cmaes", run=0, rows=ray_like_rows(4, 5.0), final_params=[0, 0]))
    config = {
        "seed": np.int64(3),
        "optimizer": {"method": "ephe", "std": np.float64(0.5), "bounds": None},
        "env": "CartPole-v1",
        "sizes": (1, 2),
        "weights": np.array([0.25, 0.75]),
    }
    out = tmp_path / "ray"
    write_results(
        out,
        name="cartpole",
        title="CartPole",
        task="CartPole-v1",
        config=config,
        runs=runs,
        seconds=2.0,
        success_return=475.0,
        parameters_figure=True,
        threads=4,
    )
    text = (out / "config.toml").read_text()
    assert tomllib.loads(text.split("\n", 2)[2]) == {
        "seed": 3,
        "env": "CartPole-v1",
        "sizes": [1, 2],
        "weights": [0.25, 0.75],
        "optimizer": {"method": "ephe", "std": 0.5},
    }
    _, head, rows = read_csv(out / "curves.csv")
    assert head == [
        "method",
        "run",
        "iteration",
        "mean_return",
        "max_return",
        "min_return",
        "eval_return",
        "mean_std",
        "diverged",
    ]
    assert len(rows) == 4 + 3 + 4
    assert rows[0] == ["ephe", "0", "1", "1", "2", "0", "", "0.5", "0"]
    assert rows[1][6] == "0"
    _, fhead, finals = read_csv(out / "final.csv")
    assert fhead == [
        "method",
        "run",
        "eval_return",
        "eval_successes",
        "success",
        "diverged_at",
        "p0",
        "p1",
    ]
    assert finals[1] == ["ephe", "1", "433", "9", "1", "", "1", "2"]
    assert finals[2] == ["cmaes", "0", "0", "0", "0", "", "0", "0"]
    summary = (out / "summary.md").read_text()
    assert "Task `CartPole-v1`; 2 runs of 4 iterations per method; seed 3;" in summary
    assert "| ephe | 433.0 ± 0.0 | 2/2 | 100 % (34-100 %) | 0 | 1.250e-1 |" in summary
    assert "| paper |" not in summary
    assert "![parameters.png](parameters.png)" in summary
    assert (out / "timing.json").read_text() == '{"seconds":2.0,"threads":4}\n'
    assert "success return" in (out / "curves.svg").read_text()


def test_data_that_do_not_fit_are_refused(tmp_path: Path) -> None:
    run = RunRecord(label="a", run=0, rows=ray_like_rows(2, 0.0), final_params=[1.0, 2.0])
    common: dict[str, Any] = {"name": "x", "title": "x", "task": "t", "seconds": 0.0}
    with pytest.raises(ephe.EpheError, match="final parameters"):
        write_results(tmp_path / "a", config={}, runs=[run], param_names=["only"], **common)
    with pytest.raises(ephe.EpheError, match="config"):
        write_results(tmp_path / "b", config={"bad": object()}, runs=[run], **common)
    with pytest.raises(ephe.EpheError, match="0 iterations"):
        write_results(tmp_path / "c", config={}, runs=[], **common)
