"""The policy artifact (issue 18, item 1): a trained gymnasium policy saved with its
normaliser, loaded in a fresh interpreter, scores the same returns bit for bit; a policy is
refused by an environment whose spaces differ."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import ephe
import gymnasium
import numpy as np
import pytest
from ephe.gym import GymObjective, Policy, load_policy

SEEDS = list(range(100, 120))


@pytest.fixture(scope="module")
def trained() -> tuple[GymObjective, np.ndarray]:
    """CartPole-v1 with normalised observations, 4 generations of EPHE: returns well above
    a random policy's, not yet all 500."""
    objective = GymObjective("CartPole-v1")
    opt = ephe.EPHE(np.zeros(objective.dim), 1.0, seed=3, episode_seed=3)
    ephe.optimize(objective, opt, generations=4)
    return objective, opt.mean


def test_a_saved_policy_scores_the_same_in_a_fresh_interpreter(
    trained: tuple[GymObjective, np.ndarray], tmp_path: Path
) -> None:
    objective, mean = trained
    assert objective.normalizer is not None and objective.normalizer.count > 0
    # The returns of the trained objective itself (its frozen normaliser), in this process.
    here = [objective.rollout(mean, s, record=False) for s in SEEDS]
    assert len(set(here)) > 3 and 30 < np.mean(here) < 500, here  # not trivial
    policy = objective.policy(mean)
    assert isinstance(policy, Policy)
    assert policy.evaluate("CartPole-v1", SEEDS).tolist() == here
    path = tmp_path / "cartpole.policy.json"
    policy.save(path)
    assert not [p for p in tmp_path.iterdir() if p.name != path.name]  # no temporary left
    saved = json.loads(path.read_text())
    assert saved["format"] == "ephe-policy/1" and saved["kind"] == "gym-linear"
    assert saved["env_id"] == "CartPole-v1"
    assert saved["observation_space"]["shape"] == [4]
    assert saved["action_space"] == {"type": "Discrete", "n": 2, "start": 0}
    assert saved["normalizer"]["count"] == objective.normalizer.count
    code = (
        "import json, sys; from ephe.gym import load_policy; "
        "p = load_policy(sys.argv[1], 'CartPole-v1'); "
        "print(json.dumps([float(r).hex() for r in p.evaluate(None, json.loads(sys.argv[2]))]))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(path), json.dumps(SEEDS)],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    assert json.loads(out.stdout) == [float(r).hex() for r in here]
    # The bug of issue 18: the same parameters with a fresh objective's (identity)
    # normaliser score differently, so the normaliser is what the file carries.
    fresh = GymObjective("CartPole-v1").policy(mean)
    assert fresh.evaluate(None, SEEDS).tolist() != here
    # and the actions of the loaded policy are those of the trained one, observation by
    # observation.
    loaded = load_policy(path)
    env = gymnasium.make("CartPole-v1")
    obs, _ = env.reset(seed=5)
    for _ in range(50):
        assert loaded(obs) == policy(obs)
        obs, _, done, trunc, _ = env.step(policy(obs))
        if done or trunc:
            obs, _ = env.reset()


def test_a_continuous_policy_round_trips(tmp_path: Path) -> None:
    objective = GymObjective("Pendulum-v1")
    opt = ephe.EPHE(np.zeros(objective.dim), 0.5, seed=1, episode_seed=1, weights="rank")
    ephe.optimize(objective, opt, generations=2)
    policy = objective.policy(opt.mean)
    policy.save(tmp_path / "p.json")
    loaded = load_policy(tmp_path / "p.json", "Pendulum-v1")
    assert loaded.to_dict() == policy.to_dict()
    seeds = [1, 2, 3]
    assert loaded.evaluate(None, seeds).tolist() == [
        objective.rollout(opt.mean, s, record=False) for s in seeds
    ]
    a = loaded(np.array([1.0, 0.0, 0.0], dtype=np.float32))
    assert a.shape == (1,) and -2.0 <= a[0] <= 2.0


def test_a_policy_is_refused_by_an_environment_that_does_not_fit(
    trained: tuple[GymObjective, np.ndarray], tmp_path: Path
) -> None:
    objective, mean = trained
    path = tmp_path / "p.json"
    objective.policy(mean).save(path)
    with pytest.raises(ephe.EpheError, match=r"does not fit Pendulum-v1: observation_space"):
        load_policy(path, "Pendulum-v1")
    with pytest.raises(ephe.EpheError, match=r"action_space: the policy's is a Discrete"):
        load_policy(path).evaluate("Pendulum-v1", [0])
    # CartPole with float64 observations: the same id, another observation space.
    wrapped = gymnasium.wrappers.DtypeObservation(gymnasium.make("CartPole-v1"), np.float64)
    with pytest.raises(
        ephe.EpheError,
        match=r"observation_space.dtype: the policy's is "
        r"\"float32\", the environment's \"float64\"",
    ):
        load_policy(path, wrapped)
    # Not a policy file, another kind, an edited shape.
    (tmp_path / "state.json").write_text('{"format": "ephe-state/1"}')
    with pytest.raises(ephe.EpheError, match="is not an ephe policy"):
        load_policy(tmp_path / "state.json")
    d = json.loads(path.read_text())
    d["kind"] = "rbf"
    (tmp_path / "k.json").write_text(json.dumps(d))
    with pytest.raises(ephe.EpheError, match="of kind 'rbf'"):
        load_policy(tmp_path / "k.json")
    d = json.loads(path.read_text())
    d["params"] = d["params"][:-1]
    (tmp_path / "short.json").write_text(json.dumps(d))
    with pytest.raises((ephe.EpheError, ValueError), match="takes 10 parameters"):
        load_policy(tmp_path / "short.json")


def test_a_policy_without_normaliser(tmp_path: Path) -> None:
    objective = GymObjective("CartPole-v1", normalize=False)
    params = np.random.default_rng(4).normal(size=objective.dim)
    policy = objective.policy(params)
    policy.save(tmp_path / "raw.json")
    assert json.loads((tmp_path / "raw.json").read_text())["normalizer"] is None
    loaded = load_policy(tmp_path / "raw.json")
    assert loaded.evaluate(None, [7, 8]).tolist() == [
        objective.rollout(params, s, record=False) for s in (7, 8)
    ]
