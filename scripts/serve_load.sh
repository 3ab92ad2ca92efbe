#!/usr/bin/env bash
# The load test of `ephe serve` (docs/serve.md): a drive run of 30 generations, `ephe serve`
# on a free loopback port, then 20 clients for SECONDS (default 60) against it, with the
# server's memory (VmRSS, VmHWM) before and after. Stops the server it started by its pid.
#
#   scripts/serve_load.sh [SECONDS] [CLIENTS]
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-60}"
clients="${2:-20}"
cargo build --quiet --release -p ephe-cli -p ephe-serve --example load
ephe="$(pwd)/target/release/ephe"
load="$(pwd)/target/release/examples/load"
dir="$(mktemp -d)"
trap 'kill "$server" 2>/dev/null || true; rm -rf "$dir"' EXIT
(cd "$dir" && "$ephe" drive --state run.json --generations 30 --workers 2 --method ephe \
    --initial-mean "[1, 1, 10, 1]" --initial-std 35 --seed 3 \
    -- python3 "$OLDPWD/examples/cartpole_evaluator.py" >/dev/null)
"$ephe" serve "$dir" --port 0 >"$dir/serve.out" &
server=$!
for _ in $(seq 50); do
    grep -q "^ephe serve: http" "$dir/serve.out" 2>/dev/null && break
    sleep 0.1
done
base="$(head -1 "$dir/serve.out" | sed 's/^ephe serve: //; s:/$::')"
id="$(python3 -c 'import json, sys, urllib.request; print(json.load(urllib.request.urlopen(sys.argv[1] + "/api/runs"))["runs"][0]["id"])' "$base")"
echo "server pid $server at $base, run $id; $(nproc) cores, load average: $(cut -d' ' -f1-3 /proc/loadavg)"
"$load" "$base" "$id" "$seconds" "$server" "$clients"
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
