"""A real two-node Ray cluster with every listener on loopback: the recipe of docs/distributed.md.

``ray start --head --node-ip-address=127.0.0.1`` still binds the GCS and the raylet to every
interface (Ray 2.61), and ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` refuses a second node; a
network namespace holding only ``lo`` is what keeps a multi-node cluster on one machine
private. Here a head and a worker node (one CPU each) and a driver run inside
``unshare --net``, with token authentication; the driver runs a CartPole job through
ephe.ray on both nodes, and its final state must equal the same run in this process, bit for
bit. Every process of the namespace is killed by its id at the end.

Needs root, ``unshare``, ``ip`` and ``ss`` (util-linux, iproute2); skipped otherwise. About
30 s on 2 cores.
"""

from __future__ import annotations

import ipaddress
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

pytest.importorskip("ray", reason="ephe.ray needs ray: pip install ray (scripts/test.sh does)")
pytest.importorskip("gymnasium", reason="the job is CartPole-v1: pip install gymnasium")

import ephe
from ephe.gym import GymObjective

#: The job, in the driver and in this process.
JOB = {"dim": 10, "seed": 3, "episode_seed": 103, "generations": 4}

#: Runs in the namespace: both nodes, then the driver (logs and results in $1).
SCRIPT = """\
set -u
out=$1
readlink /proc/self/ns/net > "$out/netns"
ip link set lo up
ip -o link show > "$out/links.txt"
ray start --head --node-ip-address=127.0.0.1 --port=6379 --num-cpus=1 \\
    --include-dashboard=false --disable-usage-stats --temp-dir="$out/ray" \\
    > "$out/head.log" 2>&1 || exit 3
ray start --address=127.0.0.1:6379 --node-ip-address=127.0.0.1 --num-cpus=1 \\
    > "$out/worker.log" 2>&1 || exit 4
"$EPHE_TEST_PYTHON" "$out/driver.py" "$out" > "$out/driver.log" 2>&1 || exit 5
"""

#: The driver: joins the head, runs the job on two actors (one per node), records which
#: nodes ran episodes and what listens while the actors are alive.
DRIVER = """\
import json, os, subprocess, sys

import ray

import ephe
import ephe.ray
from ephe.gym import GymObjective

out = sys.argv[1]
job = json.loads(os.environ["EPHE_TEST_JOB"])
ray.init(address="127.0.0.1:6379", logging_level="ERROR")
alive = sorted(n["NodeID"] for n in ray.nodes() if n["Alive"])
log = os.path.join(out, "episodes")
os.makedirs(log, exist_ok=True)


class OnNode:
    # CartPole, writing the id of its actor's node for every episode it runs.
    def __init__(self):
        self.inner = GymObjective("CartPole-v1")
        self.normalizer = self.inner.normalizer
        self.node = ray.get_runtime_context().get_node_id()

    def __call__(self, params, seed):
        with open(os.path.join(log, str(os.getpid())), "a") as f:
            f.write(self.node + "\\n")
        return self.inner(params, seed)


opt = ephe.EPHE([0.0] * job["dim"], 1.0, seed=job["seed"], episode_seed=job["episode_seed"],
                weights="rank")
with ephe.ray.ActorPool(OnNode, 2) as pool:
    pool.wait_ready()
    listen = subprocess.run(["ss", "-ltunH"], capture_output=True, text=True, check=True).stdout
    ephe.ray.optimize(pool, opt, generations=job["generations"])
opt.save(os.path.join(out, "state.json"))
used = sorted({line.strip() for f in os.listdir(log) for line in open(os.path.join(log, f))})
with open(os.path.join(out, "driver.json"), "w") as f:
    json.dump({"alive": alive, "used": used, "listen": listen}, f)
"""


def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, process group, start time in ticks) of a process, or None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()
    return fields[0], int(fields[2]), int(fields[19])


def _ours(netns: str | None, pgid: int, mark: str, since: int) -> list[int]:
    """Live processes started by this test (not older than its first one): in its namespace,
    or with its marker in the environment (Ray's agents overwrite theirs with their titles),
    or, if the namespace is unknown (the script died first), in its process group."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        pid = int(entry.name)
        st = _stat(pid)
        if st is None or st[0] == "Z" or st[2] < since:
            continue
        try:
            ns = os.readlink(f"/proc/{pid}/ns/net")
        except OSError:
            ns = None
        try:
            marked = mark.encode() in Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
        except OSError:
            marked = False
        if (ns == netns if netns is not None else st[1] == pgid) or marked:
            found.append(pid)
    return found


def _kill_all(netns: str | None, pgid: int, mark: str, since: int) -> list[int]:
    """SIGTERM, then SIGKILL (gcs_server and Ray's agents may ignore SIGTERM), until none of
    the test's processes is left; returns those still alive after that (none, normally)."""
    for sig, grace in ((signal.SIGTERM, 3.0), (signal.SIGKILL, 5.0), (signal.SIGKILL, 5.0)):
        pids = _ours(netns, pgid, mark, since)
        if not pids:
            return []
        for pid in pids:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        end = time.monotonic() + grace
        while time.monotonic() < end and _ours(netns, pgid, mark, since):
            time.sleep(0.1)
    return _ours(netns, pgid, mark, since)


def _is_loopback(local: str) -> bool:
    """Whether an ss "address:port" (``127.0.0.1:6379``, ``[::ffff:127.0.0.1]:6379``,
    ``*:6379``, ``127.0.0.53%lo:53``) is a loopback address."""
    host = local.rsplit(":", 1)[0].strip("[]").split("%")[0]
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:  # "*": every address
        return False
    mapped = getattr(addr, "ipv4_mapped", None)
    return addr.is_loopback or (mapped is not None and mapped.is_loopback)


def test_is_loopback_reads_ss_addresses() -> None:
    assert _is_loopback("127.0.0.1:6379") and _is_loopback("[::ffff:127.0.0.1]:40979")
    assert _is_loopback("[::1]:80") and _is_loopback("127.0.0.53%lo:53")
    assert not _is_loopback("*:6379") and not _is_loopback("0.0.0.0:6379")
    assert not _is_loopback("[::]:6379") and not _is_loopback("192.0.2.2:35287")


def _requirements() -> Path:
    """The ``ray`` command, or a skip naming what this machine lacks."""
    if os.geteuid() != 0:
        pytest.skip("a network namespace needs root (unshare --net)")
    for tool in ("unshare", "ip", "ss"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} is not installed")
    ray_cli = Path(sys.executable).with_name("ray")
    if not ray_cli.is_file():
        found = shutil.which("ray")
        if found is None:
            pytest.skip("the ray command is not installed")
        ray_cli = Path(found)
    probe = subprocess.run(
        ["unshare", "--net", "--fork", "true"], capture_output=True, text=True, timeout=30
    )
    if probe.returncode != 0:
        pytest.skip(f"unshare --net fails here: {probe.stderr.strip()}")
    return ray_cli


def test_a_two_node_cluster_in_a_loopback_only_namespace() -> None:
    ray_cli = _requirements()
    work = Path(tempfile.mkdtemp(prefix="ephe-rc-"))  # short: Ray's socket paths must fit
    (work / "run.sh").write_text(SCRIPT)
    (work / "driver.py").write_text(DRIVER)
    mark = f"EPHE_TEST_RAY_CLUSTER={secrets.token_hex(8)}"
    env = {
        k: v
        for k, v in os.environ.items()
        # The cluster's own settings only: no other cluster, token, or single-node switch
        # (test_ray.py sets RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0, which refuses a second node).
        if k not in ("RAY_ADDRESS", "RAY_AUTH_TOKEN_PATH", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER")
    }
    env.update(
        PATH=f"{ray_cli.parent}{os.pathsep}{env.get('PATH', '')}",
        RAY_AUTH_MODE="token",
        RAY_AUTH_TOKEN=secrets.token_hex(32),
        RAY_USAGE_STATS_ENABLED="0",
        EPHE_TEST_PYTHON=sys.executable,
        EPHE_TEST_JOB=json.dumps(JOB),
    )
    env[mark.split("=")[0]] = mark.split("=")[1]

    def logs() -> str:
        return "\n".join(
            f"--- {p.name}:\n{p.read_text(errors='replace')[-3000:]}"
            for p in sorted(work.glob("*.log"))
        )

    started = time.monotonic()
    proc = subprocess.Popen(
        ["unshare", "--net", "--fork", "bash", str(work / "run.sh"), str(work)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,  # its own process group, which ray start's daemons keep
    )
    first = _stat(proc.pid)
    since = first[2] if first is not None else 0
    try:
        try:
            output, _ = proc.communicate(timeout=240)
        except subprocess.TimeoutExpired:
            proc.kill()
            output, _ = proc.communicate()
            pytest.fail(f"the cluster run took more than 240 s\n{logs()}")
        ran = time.monotonic() - started
        assert proc.returncode == 0, f"exit {proc.returncode}: {output.decode()}\n{logs()}"
        # The namespace: loopback alone, no other interface.
        links = (work / "links.txt").read_text().splitlines()
        assert [line.split(":")[1].strip() for line in links] == ["lo"], links
        driver = json.loads((work / "driver.json").read_text())
        # Two live nodes, and both ran episodes of the job.
        assert len(driver["alive"]) == 2 and driver["used"] == driver["alive"], driver
        # Every socket listening in the namespace (GCS, raylets, agents, workers, driver).
        lines = [line.split() for line in driver["listen"].splitlines() if line.strip()]
        local = [f[4] for f in lines]
        assert any(a.endswith(":6379") for a in local), driver["listen"]  # the GCS is there
        assert len(local) >= 6 and all(_is_loopback(a) for a in local), driver["listen"]
        # The job's result is the in-process one, bit for bit (the whole state).
        reference = ephe.EPHE(
            [0.0] * JOB["dim"],
            1.0,
            seed=JOB["seed"],
            episode_seed=JOB["episode_seed"],
            weights="rank",
        )
        ephe.optimize(GymObjective("CartPole-v1"), reference, generations=JOB["generations"])
        state = ephe.load(work / "state.json")
        # (the normaliser included: the state's objective section)
        assert state.generation == JOB["generations"] and state == reference
        print(f"cluster run {ran:.1f} s")
    finally:
        netns_file = work / "netns"
        netns = (netns_file.read_text().strip() or None) if netns_file.is_file() else None
        left = _kill_all(netns, proc.pid, mark, since)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        shutil.rmtree(work, ignore_errors=True)
    assert not left, f"processes of the namespace still alive: {left}"
