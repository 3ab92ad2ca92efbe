"""The token file of ephe.ray.init_local: private, never written through a link, deleted.

Ray is not started: ``ray.init`` is replaced by a stub, so that these tests reach the token
code of ``init_local`` in a second (the token is written before ``ray.init`` is called).
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

# Before ray is first imported (it reads them then), as init_local wants.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
ray = pytest.importorskip(
    "ray", reason="ephe.ray needs ray: pip install ray (scripts/test.sh does)"
)

import ephe.ray  # noqa: E402  (after the skip: it imports ray)
from ephe.ray import _pool  # noqa: E402


@pytest.fixture
def no_ray(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[dict[str, Any]]]:
    """init_local without a Ray: ray.init records its arguments and starts nothing."""
    if ray.is_initialized():
        pytest.skip("a Ray session of this process is running")
    calls: list[dict[str, Any]] = []
    monkeypatch.setattr(ray, "init", lambda **kw: calls.append(kw))
    monkeypatch.delenv("RAY_AUTH_TOKEN_PATH", raising=False)
    _pool._remove_token_file()  # a token of an earlier test of this process
    yield calls
    _pool._remove_token_file()


def token_path() -> Path:
    path = os.environ.get("RAY_AUTH_TOKEN_PATH")
    assert path is not None, "init_local set no RAY_AUTH_TOKEN_PATH"
    return Path(path)


def plant(link: Path, victim: Path) -> list[Path]:
    """A symlink at ``link`` to ``victim``; returns what was created (to remove later)."""
    made = []
    if not link.parent.exists():
        link.parent.mkdir(parents=True)
        made.append(link.parent)
    if link.is_symlink() or link.exists():
        link.unlink()
    link.symlink_to(victim)
    made.insert(0, link)
    return made


@pytest.mark.parametrize("session", [False, True], ids=["default", "temp_dir"])
def test_a_planted_symlink_at_the_old_path_is_not_followed(
    no_ray: list[dict[str, Any]], tmp_path: Path, session: bool
) -> None:
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    temp_dir = tmp_path / "session" if session else None
    # Where the token used to go: a fixed name in a fixed folder.
    old = (temp_dir if temp_dir is not None else Path("/tmp") / "ephe-ray") / (
        f"auth_token.{os.getpid()}"
    )
    made = plant(old, victim)
    try:
        ephe.ray.init_local(num_cpus=1, temp_dir=temp_dir)
        assert victim.read_text() == "precious\n"
        token = token_path()
        assert token != old and not token.is_symlink() and token.is_file()
        assert len(no_ray) == 1 and no_ray[0]["include_dashboard"] is False
    finally:
        _pool._remove_token_file()
        for p in made:
            if p.is_dir() and not p.is_symlink():
                p.rmdir()
            else:
                p.unlink()


def test_the_token_file_is_0600_in_a_0700_directory_of_its_own(
    no_ray: list[dict[str, Any]], tmp_path: Path
) -> None:
    ephe.ray.init_local(num_cpus=1, temp_dir=tmp_path / "session")
    token = token_path()
    folder = token.parent
    assert stat.S_IMODE(token.lstat().st_mode) == 0o600 and stat.S_ISREG(token.lstat().st_mode)
    assert stat.S_IMODE(folder.lstat().st_mode) == 0o700 and stat.S_ISDIR(folder.lstat().st_mode)
    assert folder.parent == tmp_path / "session" and folder.name.startswith("ephe-ray-")
    assert [p.name for p in folder.iterdir()] == ["auth_token"]
    text = token.read_text()
    assert len(text) == 64 and int(text, 16) >= 0  # 32 random bytes in hex
    # A second session gets another directory (not a predictable name) and another token.
    _pool.shutdown_local()
    ephe.ray.init_local(num_cpus=1, temp_dir=tmp_path / "session")
    assert token_path().parent != folder and token_path().read_text() != text


def test_shutdown_deletes_the_token_file_and_its_directory(
    no_ray: list[dict[str, Any]], tmp_path: Path
) -> None:
    ephe.ray.init_local(num_cpus=1)  # in the system's temporary directory
    token = token_path()
    assert token.is_file()
    _pool.shutdown_local()
    assert not token.exists() and not token.parent.exists()
    assert "RAY_AUTH_TOKEN_PATH" not in os.environ


def test_after_a_bare_ray_shutdown_the_next_session_removes_the_old_token(
    no_ray: list[dict[str, Any]],
) -> None:
    ephe.ray.init_local(num_cpus=1)
    first = token_path()
    ray.shutdown()  # not shutdown_local: the file stays until the next session (or exit)
    ephe.ray.init_local(num_cpus=1)
    assert not first.exists() and not first.parent.exists()
    assert token_path() != first and token_path().is_file()


def test_a_token_path_of_the_user_is_left_alone(
    no_ray: list[dict[str, Any]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mine = tmp_path / "my_token"
    mine.write_text("ab" * 32)
    monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(mine))
    ephe.ray.init_local(num_cpus=1)
    _pool.shutdown_local()
    assert os.environ["RAY_AUTH_TOKEN_PATH"] == str(mine) and mine.read_text() == "ab" * 32


def test_a_session_never_shut_down_leaves_no_token_at_exit(tmp_path: Path) -> None:
    script = (
        "import os, ray, ephe.ray\n"
        "ray.init = lambda **kw: None\n"
        "ephe.ray.init_local(num_cpus=1)\n"
        "print(os.environ['RAY_AUTH_TOKEN_PATH'])\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "RAY_AUTH_TOKEN_PATH"}
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120
    )
    assert done.returncode == 0, done.stderr
    token = Path(done.stdout.strip())
    assert token.name == "auth_token" and token.parent.name.startswith("ephe-ray-")
    assert not token.exists() and not token.parent.exists()
