"""Every error of the Rust config and of tell arrives as EpheError with its message, and a
rejected tell leaves the optimizer unchanged."""

from __future__ import annotations

import fcntl
import math
import os
from pathlib import Path
from typing import Any, Callable

import ephe
import numpy as np
import pytest

NAN = math.nan

# (builder, the Rust message, exactly or as its start)
CONFIG_ERRORS: list[tuple[Callable[[], Any], str]] = [
    (lambda: ephe.EPHE([0.0], 1.0, population=0),
     "population size N=0; set N to at least 1 (the paper uses N=20)"),
    (lambda: ephe.EPHE([0.0], 1.0, elite=0),
     "elite count K=0 must lie in 1..=N with population N=20; raise K to at least 1"),
    (lambda: ephe.EPHE([0.0], 1.0, population=5, elite=6),
     "elite count K=6 must lie in 1..=N with population N=5; lower K or raise N"),
    (lambda: ephe.EPHE([], 1.0),
     "the initial mean has no entries; give one value per policy parameter"),
    (lambda: ephe.EPHE([0.0, 1.0], [1.0]),
     "initial_std has 1 entries but the policy has 2 parameters; give one value per "
     "parameter or a single scalar"),
    (lambda: ephe.EPHE([0.0], -1.0), "initial_std[0]=-1 must be finite and > 0"),
    (lambda: ephe.EPHE([0.0], NAN), "initial_std[0]=NaN must be finite and > 0"),
    (lambda: ephe.EPHE([0.0, NAN], 1.0), "initial_mean[1]=NaN must be finite"),
    (lambda: ephe.EPHE([0.0], 1.0, std_floor=0.0), "std_floor[0]=0 must be finite and > 0"),
    (lambda: ephe.EPHE([0.0], 1.0, population=2**21),
     "population = 2097152 is too large: it must be at most 1048576; lower the population N"),
    (lambda: ephe.EPHEFull([0.0], 1.0, population=3),
     "elite count K=10 must lie in 1..=N with population N=3; lower K or raise N"),
    (lambda: ephe.PGPE([0.0], 1.0, 0.1, 0.1, population=5, symmetric=True),
     "symmetric sampling pairs candidates (eta + eps, eta - eps), so N=5 must be even; use "
     "N=6 or turn symmetric sampling off"),
    (lambda: ephe.PGPE([0.0], 1.0, 0.0, 0.1), "learning_rate_mean[0]=0 must be finite and > 0"),
    (lambda: ephe.PGPE([0.0, 0.0], 1.0, 0.1, [0.1, -2.0]),
     "learning_rate_std[1]=-2 must be finite and > 0"),
    (lambda: ephe.FD([0.0], -1.0, 0.1), "perturbation[0]=-1 must be finite and > 0"),
    (lambda: ephe.FD([0.0], 1.0, [0.1, 0.2]),
     "learning_rate has 2 entries but the policy has 1 parameters"),
    (lambda: ephe.CMAES([0.0, 0.0], 1.0, population=1),
     "CMA-ES population lambda=1 is too small: it must be at least 2 (the default for this "
     "dimension is 6); raise population or leave it unset"),
    (lambda: ephe.CMAES([0.0], math.inf), "initial_std[0]=inf must be finite and > 0"),
]  # fmt: skip

# Errors of the settings' types and names (serde's messages, and the Python layer's).
SETTING_ERRORS: list[tuple[Callable[[], Any], str]] = [
    (lambda: ephe.EPHE([0.0], 1.0, weights="bogus"), "unknown variant `bogus`"),
    (lambda: ephe.EPHE([0.0], 1.0, population=-3), "invalid value"),
    (lambda: ephe.EPHE([0.0], 1.0, population=2.5), "invalid type"),
    (lambda: ephe.PGPE([0.0], 1.0, 0.1, 0.1, symmetric="yes"), "invalid type"),
    (lambda: ephe.EPHE([[0.0, 1.0]], 1.0), "initial_mean must be a 1-D array"),
    (lambda: ephe.EPHE(["a"], 1.0), "initial_mean must be numbers, got strings"),
    (lambda: ephe.EPHE([0.0], 1.0, episode_seed=-1), "episode_seed must lie in 0..2**64"),
    (lambda: ephe.EPHE([0.0], 1.0, seed=2**64), "invalid type: integer `18446744073709551616`"),
]  # fmt: skip


@pytest.mark.parametrize(("build", "message"), CONFIG_ERRORS)
def test_config_errors_carry_the_rust_message(build: Callable[[], Any], message: str) -> None:
    with pytest.raises(ephe.EpheError) as e:
        build()
    assert isinstance(e.value, ValueError)
    assert str(e.value).startswith(message), str(e.value)


@pytest.mark.parametrize(("build", "message"), SETTING_ERRORS)
def test_setting_errors_are_clear(build: Callable[[], Any], message: str) -> None:
    with pytest.raises(ephe.EpheError) as e:
        build()
    assert message in str(e.value), str(e.value)


def test_the_base_class_is_abstract() -> None:
    with pytest.raises(TypeError, match=r"use ephe\.EPHE"):
        ephe.Optimizer()


def fresh() -> ephe.Optimizer:
    return ephe.EPHE(np.zeros(3), 1.0, population=6, elite=3, seed=4)


def test_a_tell_without_ask_is_refused() -> None:
    opt = fresh()
    before = opt.to_json()
    with pytest.raises(ephe.EpheError) as e:
        opt.tell(np.ones(6))
    assert str(e.value) == "tell without a pending ask: call ask() for generation 0 first"
    assert opt.to_json() == before


# (returns, the message); each told to a pending generation of 6 candidates.
TELL_ERRORS: list[tuple[Any, str]] = [
    (np.ones(5),
     "tell got 5 returns but generation 0 has 6 candidates; give one return per candidate, in "
     "the order of ask()"),
    ([1.0, 2.0, 3.0, NAN, 5.0, 6.0],
     "return of candidate 3 is NaN; every return must be finite (report a failed episode as "
     "a low finite return)"),
    (np.array([1, 2, 3, 4, 5, np.inf]),
     "return of candidate 5 is inf; every return must be finite"),
    ([2.0, 1.0, 0.0, -1.0, -2.0, -3.0],
     "EPHE with weights = \"raw\" needs strictly positive returns (the paper's assumption), "
     "but elite candidate 2 returned 0; make the reward positive (e.g. exp(-cost)) or set "
     "weights = \"shifted\""),
    (np.ones((2, 3)), "the returns must be a 1-D array, got shape (2, 3)"),
    (np.ones((6, 1)), "the returns must be a 1-D array, got shape (6, 1)"),
    (3.0, "the returns must be a 1-D array, got shape ()"),
    ("123456", "the returns must be numbers, got the string '123456'"),
    (["1", "2", "3", "4", "5", "6"], "the returns must be numbers, got strings"),
    ([1.0, None, 3.0, 4.0, 5.0, 6.0], "the returns[1] is None, not a number"),
    ([1.0, "x", 3.0, 4.0, 5.0, 6.0], "the returns must be numbers, got strings"),
    ([True] * 6, "the returns must be numbers, got booleans"),
    (np.ones(6) * (1 + 1j), "the returns must be real numbers, got dtype complex128"),
    ([[1.0], [2.0, 3.0]], "the returns must be a 1-D array of numbers"),
]  # fmt: skip


@pytest.mark.parametrize(("returns", "message"), TELL_ERRORS)
def test_a_rejected_tell_changes_nothing(returns: Any, message: str) -> None:
    opt = fresh()
    asked = opt.ask()
    before = opt.to_json()
    with pytest.raises(ephe.EpheError) as e:
        opt.tell(returns)
    assert str(e.value).startswith(message), str(e.value)
    assert opt.to_json() == before
    assert opt.generation == 0 and opt.pending
    assert opt.ask().tobytes() == asked.tobytes()
    # The corrected tell goes through.
    assert opt.tell(np.arange(1.0, 7.0)).generation == 0


def test_a_diverging_pgpe_update_is_refused_and_changes_nothing() -> None:
    opt = ephe.PGPE([0.0], 1.0, 1e300, 1e-3, population=4, seed=1)
    x = opt.ask()
    before = opt.to_json()
    with pytest.raises(ephe.EpheError, match="pgpe update") as e:
        opt.tell(1e300 * np.sign(x[:, 0]) + np.arange(4))
    assert "the optimizer is unchanged" in str(e.value) or "diverged" in str(e.value)
    assert opt.to_json() == before


def test_any_real_1d_array_like_is_accepted_alike() -> None:
    values = np.arange(1.0, 7.0)
    reference = fresh()
    reference.ask()
    expected = reference.tell(values)
    long = np.zeros(12)
    long[::2] = values
    for returns in (
        values.astype(np.float32),
        long[::2],  # not contiguous
        values.tolist(),
        tuple(values),
        values.astype(np.int64),
        [np.float32(v) for v in values],
        [int(v) for v in values],
    ):
        opt = fresh()
        opt.ask()
        report = opt.tell(returns)
        assert report.mean.tobytes() == expected.mean.tobytes()
        assert opt == reference
    # The native state copies a strided float64 vector itself.
    raw = fresh()._state
    raw.ask()
    assert raw.tell(long[::2]).mean.tobytes() == expected.mean.tobytes()


def test_state_text_errors() -> None:
    with pytest.raises(ephe.EpheError, match="not a valid ephe state file"):
        ephe.from_json("{")
    text = fresh().to_json().replace("ephe-state/2", "ephe-state/9")
    with pytest.raises(ephe.EpheError, match='its format is "ephe-state/9"'):
        ephe.from_json(text)
    cmaes = ephe.CMAES([0.0, 0.0], 1.0).to_json()
    with pytest.raises(ephe.EpheError, match="the state is of method 'cmaes', not 'ephe'"):
        ephe.EPHE.from_json(cmaes)
    assert type(ephe.CMAES.from_json(cmaes)) is ephe.CMAES


def test_load_and_save_errors(tmp_path: Path) -> None:
    with pytest.raises(ephe.EpheError, match="reading the state file"):
        ephe.load(tmp_path / "missing.json")
    # The path is resolved first (ephe::files::resolve): its directory must exist.
    with pytest.raises(ephe.EpheError, match=r"the directory .*/no/dir of .*No such file"):
        fresh().save(tmp_path / "no" / "dir" / "run.json")
    assert not (tmp_path / "no").exists()


def test_save_is_refused_while_an_ephe_command_holds_the_lock(tmp_path: Path) -> None:
    state = tmp_path / "run.json"
    opt = fresh()
    opt.save(state)
    with open(tmp_path / "run.json.lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.write("4242")
        held.flush()
        opt.ask()
        with pytest.raises(ephe.EpheError, match=r"run\.json is in use by process 4242"):
            opt.save(state)
    assert ephe.load(state).pending is False  # the file on disk is the earlier one
    opt.save(state)
    assert ephe.load(state).pending is True


def test_save_replaces_atomically_and_leaves_no_temporary_file(tmp_path: Path) -> None:
    state = tmp_path / "run.json"
    opt = fresh()
    for _ in range(3):
        opt.tell(np.arange(1.0, 7.0) + opt.ask()[:, 0] ** 2)
        opt.save(state)
        assert ephe.load(state) == opt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.json", "run.json.lock"]


# --- structured errors: a class per kind, the Rust error's fields as attributes -----------


def test_setting_errors_name_their_key() -> None:
    with pytest.raises(ephe.SettingError) as e:
        ephe.EPHE([0.0], 1.0, elite=0)
    assert e.value.key == "elite"
    with pytest.raises(ephe.SettingError) as e:
        ephe.EPHE([0.0, 0.0], [1.0, -2.0])
    assert (e.value.key, e.value.index, e.value.value) == ("initial_std", 1, -2.0)
    with pytest.raises(ephe.SettingError) as e:
        ephe.Restarts(fresh(), population_factor=0)
    assert e.value.key is None
    assert isinstance(e.value, ephe.EpheError) and isinstance(e.value, ValueError)


def test_tell_errors_carry_the_generation_or_the_candidate() -> None:
    opt = fresh()
    with pytest.raises(ephe.TellError) as e:
        opt.tell(np.ones(6))
    assert (e.value.generation, e.value.index) == (0, None)
    opt.ask()
    with pytest.raises(ephe.TellError) as e:
        opt.tell(np.ones(5))
    assert e.value.generation == 0
    with pytest.raises(ephe.TellError) as e:
        opt.tell([1.0, 2.0, math.nan, 4.0, 5.0, 6.0])
    assert e.value.index == 2 and math.isnan(e.value.value)
    with pytest.raises(ephe.TellError) as e:
        opt.tell([-1.0, -2.0, -3.0, -4.0, -5.0, -6.0])  # raw weights need positive returns
    assert e.value.index is not None and e.value.value <= 0


def test_an_update_error_names_the_method() -> None:
    opt = ephe.PGPE([0.0], 1.0, 1e300, 1e-3, population=4, seed=1)
    x = opt.ask()
    with pytest.raises(ephe.UpdateError) as e:
        opt.tell(1e300 * np.sign(x[:, 0]) + np.arange(4))
    assert e.value.method == "pgpe"


def test_an_invalid_episode_carries_candidate_generation_attempts_and_reason() -> None:
    with pytest.raises(ephe.InvalidEpisode) as e:
        ephe.optimize(lambda p, s: None, fresh(), generations=3, max_invalid=2)
    err = e.value
    assert (err.candidate, err.generation, err.attempts) == (0, 0, 3)
    assert isinstance(err.reason, str) and err.reason


def test_a_state_in_use_names_its_holder(tmp_path: Path) -> None:
    path = tmp_path / "run.json"
    fresh().save(path)
    with ephe.open(path), pytest.raises(ephe.StateInUse) as e:
        ephe.open(path)
    assert e.value.pid == os.getpid() and e.value.path.endswith("run.json")


def test_a_text_that_is_no_state_is_a_state_error() -> None:
    with pytest.raises(ephe.StateError) as e:
        ephe.from_json('{"format": "nothing"}')
    assert e.value.kind is None


def test_a_file_error_keeps_its_kind(tmp_path: Path) -> None:
    with pytest.raises(ephe.StateError) as e:
        ephe.load(tmp_path / "missing.json")
    assert e.value.kind == "NotFound", str(e.value)
    assert "missing.json" in str(e.value)


def test_an_unreadable_file_is_permission_denied(tmp_path: Path) -> None:
    if os.geteuid() == 0:
        pytest.skip("running as root, which reads a file of mode 000")
    locked = tmp_path / "locked.json"
    locked.write_text("{}")
    locked.chmod(0)
    with pytest.raises(ephe.StateError) as e:
        ephe.load(locked)
    assert e.value.kind == "PermissionDenied", str(e.value)


def test_open_and_load_of_a_bad_file_are_state_errors(tmp_path: Path) -> None:
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "nothing"}')
    for read in (ephe.load, ephe.open):
        with pytest.raises(ephe.StateError) as e:
            read(broken)
        assert "broken.json" in str(e.value) and e.value.kind is None
    with pytest.raises(ephe.StateError) as e:
        ephe.open(tmp_path / "missing.json")
    assert e.value.kind == "NotFound"
