"""CLI ask + tell at n parameters, a process each (issue 21, item 3).

For every method: `ephe init` a state of DIM parameters, then ROUNDS generations of
`ephe ask` and `ephe tell` (returns 1 + (7 i mod N), so the distribution keeps moving),
each timed around its own process; prints the median and the maximum of ask, tell and
ask + tell per generation (the first generation left out: it warms the page cache), and
the state file's size. With several binaries, each generation runs with each in turn,
starting with the next one each time.

    python3 scripts/cli_bench.py [--dim 256] [--rounds 15] [--encodings json,cbor]
                                 [--pause SECONDS] BINARY ...

With `--encodings json,cbor` each method runs with a JSON state file and with a CBOR one
(`<name>.cbor`, the binary encoding). With `--pause`, the machine idles that long before
each command, as it does between an ask and a tell while a robot or a simulator runs the
episodes (back to back, each command finds the CPU awake and the memory that the one before
freed still backed by the host: the best case on a virtual machine). The wall time of
`true` before and after the table is the machine's floor for a command (copy the binaries
to compare in the same minute: an older copy of one binary ran 14 % slower than a fresh one
here).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import tempfile
import time
from functools import partial
from pathlib import Path

PGPE_RATES = ["--learning-rate-mean", "0.1", "--learning-rate-std", "0.05"]
METHODS = {
    "ephe": ["--method", "ephe", "--initial-std", "0.3"],
    "ephe_full": ["--method", "ephe_full", "--initial-std", "0.3"],
    "pgpe": ["--method", "pgpe", "--initial-std", "0.3", *PGPE_RATES],
    "fd": ["--method", "fd", "--perturbation", "0.1", "--learning-rate", "0.01"],
    "cmaes": ["--method", "cmaes", "--initial-std", "0.3"],
    "ars": ["--method", "ars"],
}


def timed(command: list[str], pause: float = 0.0) -> tuple[float, bytes]:
    """Runs a command after `pause` seconds of idling; its wall time in ms and its stdout."""
    time.sleep(pause)
    start = time.perf_counter()
    done = subprocess.run(command, check=True, capture_output=True)
    return (time.perf_counter() - start) * 1e3, done.stdout


def process_start_ms(rounds: int = 50) -> float:
    """The median wall time of `/bin/true` (a process start and exit), the machine's floor
    for any command: on a virtual machine it moves by half with the host's load, and the
    table's figures with it."""
    return statistics.median(timed(["true"])[0] for _ in range(rounds))


def run(
    binaries: list[str],
    method: str,
    dim: int,
    rounds: int,
    directory: Path,
    suffix: str,
    pause: float = 0.0,
) -> list[dict[str, float]]:
    """One method's figures with each binary and one state encoding (the file's suffix):
    each binary has its own state, and every generation runs with each binary in turn, so
    that a slow minute of the machine falls on all of them alike."""
    states = [directory / f"{i}-{Path(b).name}-{method}.{suffix}" for i, b in enumerate(binaries)]
    mean = json.dumps([0.5] * dim)
    for binary, state in zip(binaries, states):
        subprocess.run([binary, "init", "--state", str(state), "--initial-mean", mean,
                        *METHODS[method]], check=True, capture_output=True)  # fmt: skip
    asks: list[list[float]] = [[] for _ in binaries]
    tells: list[list[float]] = [[] for _ in binaries]
    returns = directory / "returns.json"
    timed_after_pause = partial(timed, pause=pause)
    for g in range(rounds + 1):
        # Each generation starts with the next binary, so that none is always first.
        order = [(g + j) % len(binaries) for j in range(len(binaries))]
        for i in order:
            binary, state = binaries[i], states[i]
            ask, out = timed_after_pause([binary, "ask", "--state", str(state)])
            k = len(json.loads(out)["candidates"])
            returns.write_text(json.dumps([1.0 + (7 * j) % k for j in range(k)]))
            tell, _ = timed_after_pause(
                [binary, "tell", "--state", str(state), "--returns", str(returns)]
            )
            asks[i].append(ask)
            tells[i].append(tell)
    figures = []
    for a, t, state in zip(asks, tells, states):
        a, t = a[1:], t[1:]
        both = [x + y for x, y in zip(a, t)]
        figures.append({
            "ask": statistics.median(a),
            "tell": statistics.median(t),
            "ask+tell": statistics.median(both),
            "max ask+tell": max(both),
            "state kB": state.stat().st_size / 1024,
        })  # fmt: skip
    return figures


def main() -> None:
    """Runs the benchmark and prints its table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("binaries", nargs="+")
    parser.add_argument("--dim", type=int, default=256)
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument(
        "--encodings",
        default="json",
        help="state file suffixes to run, comma-separated: json, cbor (the binary state)",
    )
    parser.add_argument(
        "--pause", type=float, default=0.0, help="seconds of idling before each command"
    )
    args = parser.parse_args()
    pause = f", {args.pause} s idle before each command" if args.pause else ""
    print(f"n = {args.dim}, {args.rounds} generations{pause}; median ms (max of ask + tell)")
    print(f"`true` (a process start) before: {process_start_ms():.2f} ms")
    head = ("method", "binary", "ask", "tell", "ask+tell", "max", "state kB")
    print("{:<10} {:<5} {:<28} {:>6} {:>6} {:>9} {:>6} {:>9}".format(head[0], "file", *head[1:]))
    with tempfile.TemporaryDirectory() as tmp:
        for method in args.methods.split(","):
            for suffix in args.encodings.split(","):
                results = run(
                    args.binaries, method, args.dim, args.rounds, Path(tmp), suffix, args.pause
                )
                for binary, r in zip(args.binaries, results):
                    figures = (
                        r["ask"], r["tell"], r["ask+tell"], r["max ask+tell"], r["state kB"]
                    )  # fmt: skip
                    line = "{:<10} {:<5} {:<28} {:6.1f} {:6.1f} {:9.1f} {:6.1f} {:9.0f}"
                    print(line.format(method, suffix, binary[-28:], *figures))
    print(f"`true` (a process start) after: {process_start_ms():.2f} ms")


if __name__ == "__main__":
    main()
