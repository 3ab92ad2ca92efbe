"""Logs and plots from Python (issue 18, item 3): ephe.plot and OptimizeResult.plot
(matplotlib), the TensorBoard and Weights & Biases callbacks (offline), each checked by
reading back what it wrote. Skipped, with the reason, where a package is missing."""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import ephe
import numpy as np
import pytest


def sphere(p: np.ndarray, seed: int) -> float:
    return -float(np.sum((p - 0.5) ** 2)) - (seed % 7) * 1e-3


def run(**kw: Any) -> tuple[ephe.Optimizer, ephe.OptimizeResult]:
    opt = ephe.EPHE(np.zeros(3), 1.0, seed=4, weights="rank")
    return opt, ephe.optimize(sphere, opt, generations=5, eval_every=2, eval_episodes=2, **kw)


def test_curve_of_a_result_a_json_log_and_a_csv_log_agree(tmp_path: Path) -> None:
    _, result = run(log=tmp_path / "log.jsonl")
    run(log=tmp_path / "log.csv")
    a = ephe.curve(result)
    b = ephe.curve(tmp_path / "log.jsonl")
    c = ephe.curve(tmp_path / "log.csv")
    assert a == b
    assert a.episodes == [20, 40, 60, 80, 100] and a.eval_generation == [2, 4]
    # CSV numbers are Rust's shortest round trip: the same floats.
    assert (c.mean_return, c.mean_std, c.eval_return) == (a.mean_return, a.mean_std, a.eval_return)
    assert c.eval_episodes == a.eval_episodes == [40, 80]
    with pytest.raises(ValueError, match="not an ephe log"):
        (tmp_path / "bad.jsonl").write_text('{"x": 1}\n')
        ephe.curve(tmp_path / "bad.jsonl")


def test_plot_draws_and_saves_the_curve(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib", reason="matplotlib is not installed (pip install ephe[plot])")
    _, result = run(log=tmp_path / "log.jsonl")
    fig = result.plot(tmp_path / "curve.png", threshold=-0.1)
    top = fig.axes[0]
    labels = [line.get_label() for line in top.get_lines()]
    assert "mean return" in labels and "mean policy (evaluation)" in labels
    mean_line = top.get_lines()[labels.index("mean return")]
    assert list(mean_line.get_xdata()) == [20, 40, 60, 80, 100]
    assert list(mean_line.get_ydata()) == [r.mean_return for r in result.reports]
    png = (tmp_path / "curve.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 5000
    fig2 = ephe.plot(tmp_path / "log.jsonl", tmp_path / "c.svg", x="generation")
    assert list(fig2.axes[0].get_lines()[0].get_xdata()) == [1, 2, 3, 4, 5]
    assert (tmp_path / "c.svg").read_text().lstrip().startswith("<?xml")
    with pytest.raises(ValueError, match="x must be"):
        ephe.plot(result, x="time")


def test_to_dataframe_has_one_row_per_generation() -> None:
    pytest.importorskip("pandas", reason="pandas is not installed (pip install ephe[pandas])")
    _, result = run()
    df = result.to_dataframe()
    assert list(df["generation"]) == [0, 1, 2, 3, 4]
    assert list(df["mean_return"]) == [r.mean_return for r in result.reports]


def _tf_records(path: Path) -> list[bytes]:
    """The records of a TFRecord file (length, its CRC, the data, its CRC)."""
    data, out, at = path.read_bytes(), [], 0
    while at < len(data):
        (n,) = struct.unpack("<Q", data[at : at + 8])
        out.append(data[at + 12 : at + 12 + n])
        at += 12 + n + 4
    return out


def test_tensorboard_writes_every_generation(tmp_path: Path) -> None:
    pytest.importorskip("tensorboardX", reason="tensorboardX is not installed (ephe[tensorboard])")
    from ephe.loggers import TensorBoard
    from tensorboardX.proto.event_pb2 import Event

    tb = TensorBoard(tmp_path / "tb")
    _, result = run(callback=tb)
    tb.close()
    (events,) = list((tmp_path / "tb").glob("events.out.tfevents.*"))
    seen: dict[str, list[tuple[int, float]]] = {}
    for record in _tf_records(events):
        event = Event.FromString(record)
        for v in event.summary.value:
            seen.setdefault(v.tag, []).append((event.step, v.simple_value))
    means = [r.mean_return for r in result.reports]
    assert [s for s, _ in seen["ephe/mean_return"]] == [20, 40, 60, 80, 100]
    assert [v for _, v in seen["ephe/mean_return"]] == pytest.approx(means, rel=1e-6)
    evals = [e["mean_return"] for e in result.evaluations]
    assert [s for s, _ in seen["ephe/eval_return"]] == [40, 80]
    assert [v for _, v in seen["ephe/eval_return"]] == pytest.approx(evals, rel=1e-6)
    assert len(seen["ephe/mean_std"]) == 5


def test_wandb_offline_logs_every_generation(tmp_path: Path, monkeypatch: Any) -> None:
    pytest.importorskip("wandb", reason="wandb is not installed (pip install ephe[wandb])")
    from ephe.loggers import TensorBoard, WandB

    monkeypatch.setenv("WANDB_SILENT", "true")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path))
    wb = WandB(project="ephe-test", mode="offline", dir=str(tmp_path))
    tb = TensorBoard(tmp_path / "tb", step="generation")
    _, result = run(callback=[wb, tb])
    summary = dict(wb.run.summary)
    wb.close()
    tb.close()
    assert summary["ephe/step"] == 100
    assert summary["ephe/mean_return"] == result.reports[-1].mean_return
    assert summary["ephe/eval_return"] == result.evaluations[-1]["mean_return"]
    (path,) = list(tmp_path.glob("wandb/offline-run-*/run-*.wandb"))
    history = _wandb_history(path)
    assert [h["ephe/step"] for h in history] == [20, 40, 60, 80, 100]
    assert [h["ephe/max_return"] for h in history] == [r.max_return for r in result.reports]
    assert [h.get("ephe/eval_return") for h in history] == [
        None,
        result.evaluations[0]["mean_return"],
        None,
        result.evaluations[1]["mean_return"],
        None,
    ]


def _wandb_history(path: Path) -> list[dict[str, Any]]:
    """The history rows of an offline run's ``.wandb`` file: a LevelDB-style log (a
    7-byte header ``:W&B``, magic, version; 32 KiB blocks of chunks, each with a CRC, a
    length and a type: 1 full, 2 first, 3 middle, 4 last) of ``Record`` protobufs."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = path.read_bytes()
    assert data[:4] == b":W&B"
    records, pending, at, block = [], b"", 7, 32768
    while at + 7 <= len(data):
        left = block - at % block
        if left < 7:
            at += left
            continue
        length, kind = struct.unpack("<HB", data[at + 4 : at + 7])
        chunk = data[at + 7 : at + 7 + length]
        at += 7 + length
        if kind == 0:
            continue
        pending = chunk if kind in (1, 2) else pending + chunk
        if kind in (1, 4):
            records.append(pending)
    history = []
    for raw in records:
        record = pb.Record()
        record.ParseFromString(raw)
        if record.WhichOneof("record_type") == "history":
            items = record.history.item
            row = {i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in items}
            history.append(row)
    return history
