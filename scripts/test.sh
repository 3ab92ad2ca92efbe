#!/usr/bin/env bash
# The tests, Rust and Python: the README's one test command.
#
# 1. a virtual environment under target/py-venv (created if missing) with maturin, numpy,
#    pytest, gymnasium with MuJoCo (the suite's smoke run), ruff, ray and psutil (for the ephe.ray tests), and the optional
#    extras the tests cover (matplotlib, pandas, tensorboardX, wandb) from PyPI;
# 2. the Python package installed into it from crates/ephe-py (pip, maturin as the PEP 517
#    backend, the [gym] extra), built in target/py-build;
# 3. cargo test --workspace --release (which also builds target/release/ephe, used below);
# 4. pytest crates/ephe-py/tests (the CLI round trips use target/release/ephe).
set -euo pipefail
cd "$(dirname "$0")/.."
root="$(pwd)"
venv="$root/target/py-venv"
python="${PYTHON:-python3}"

export PATH="$venv/bin:$PATH"  # maturin, the PEP 517 backend, runs from the venv

echo "== python venv ($venv)"
if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet "maturin>=1.16,<2" "numpy>=1.21" pytest \
    "gymnasium[mujoco]>=1.0" ruff ray psutil matplotlib pandas tensorboardX wandb

echo "== pip install ./crates/ephe-py[gym]"
# The documented install command, with the build tools of the venv (--no-build-isolation)
# and a fresh build every time (--force-reinstall; the dependencies are installed above).
# Its own target directory, so that the extension build (which maturin configures with
# PYO3_BUILD_EXTENSION_MODULE) does not invalidate the workspace's cargo builds.
CARGO_TARGET_DIR="$root/target/py-build" "$venv/bin/python" -m pip install --quiet \
    --no-build-isolation --force-reinstall --no-deps "./crates/ephe-py[gym]"

echo "== cargo test --workspace --release"
cargo test --workspace --release

echo "== pytest crates/ephe-py/tests"
# The binary cargo test built for the CLI's tests (a separate `cargo build -p ephe-cli`
# would build it again, with the features of ephe-cli alone).
test -x "$root/target/release/ephe" || { echo "cargo test left no target/release/ephe" >&2; exit 1; }
# --durations: the slowest tests, so that the loop's time is visible in every run.
EPHE_BIN="$root/target/release/ephe" "$venv/bin/python" -m pytest -q -rs --durations=12 crates/ephe-py/tests
