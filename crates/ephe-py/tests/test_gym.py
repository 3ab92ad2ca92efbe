"""The gymnasium adapter: linear policies, the frozen normaliser, and CartPole-v1 learned."""

from __future__ import annotations

import ephe
import gymnasium
import numpy as np
import pytest
from ephe.gym import GymObjective, LinearPolicy, RunningNormalizer
from gymnasium import spaces


def test_linear_policy_discrete_and_continuous() -> None:
    box = spaces.Box(-np.inf, np.inf, shape=(4,))
    discrete = LinearPolicy(box, spaces.Discrete(3, start=1))
    assert discrete.dim == 3 * 5
    params = np.zeros(15)
    params[2 * 5 + 1] = 1.0  # row 2 weighs obs[1]
    w, b = discrete.weights(params)
    assert discrete.act(w, b, np.array([0.0, 2.0, 0.0, 0.0])) == 3  # argmax 2, start 1
    assert discrete.act(w, b, np.array([0.0, -2.0, 0.0, 0.0])) == 1  # ties: first row
    cont = LinearPolicy(box, spaces.Box(-2.0, 2.0, shape=(1,)))
    assert cont.dim == 5
    w, b = cont.weights([1.0, 0.0, 0.0, 0.0, 0.5])
    assert cont.act(w, b, np.array([1.0, 9.0, 9.0, 9.0]))[0] == 1.5
    assert cont.act(w, b, np.array([100.0, 0.0, 0.0, 0.0]))[0] == 2.0  # clipped
    assert cont.act(w, b, np.array([-100.0, 0.0, 0.0, 0.0]))[0] == -2.0
    with pytest.raises(ValueError, match="takes 5 parameters"):
        cont.weights(np.zeros(4))
    with pytest.raises(TypeError, match="Box observation space"):
        LinearPolicy(spaces.Discrete(3), spaces.Discrete(2))
    with pytest.raises(TypeError, match="Box or Discrete action space"):
        LinearPolicy(box, spaces.MultiBinary(2))


def test_the_normaliser_is_frozen_until_updated() -> None:
    n = RunningNormalizer(2)
    x = np.array([3.0, -1.0])
    assert n.normalize(x).tobytes() == x.tobytes()  # identity before any update
    data = np.random.default_rng(0).normal([5.0, -2.0], [2.0, 0.5], size=(1000, 2))
    n.record(data[:600])
    n.record(data[600:])
    assert n.normalize(x).tobytes() == x.tobytes()  # recorded, not yet used
    n.update()
    assert np.allclose(n.mean, data.mean(axis=0)) and n.count == 1000
    assert np.allclose(np.sqrt(n.m2 / n.count), data.std(axis=0))
    restored = RunningNormalizer(2)
    restored.load_state_dict(n.state_dict())
    assert restored.normalize(x).tobytes() == n.normalize(x).tobytes()
    assert np.abs(n.normalize(np.array([1e9, 0.0]))).max() == n.clip
    # Loading an empty (initial) state resets to the identity, whatever was frozen before.
    n.load_state_dict(RunningNormalizer(2).state_dict())
    assert n.normalize(x).tobytes() == x.tobytes()


def test_returns_are_deterministic_within_a_generation() -> None:
    obj = GymObjective("CartPole-v1")
    assert obj.dim == 10
    params = np.random.default_rng(1).normal(size=10)
    first = obj(params, 123)
    other = obj(params * 0.5, 7)  # records observations meanwhile
    assert obj(params, 123) == first
    assert obj.normalizer is not None and obj.normalizer.count == 0
    obj.end_generation()
    assert obj.normalizer.count > 0
    again = GymObjective("CartPole-v1")
    assert again(params, 123) == first and again(params * 0.5, 7) == other


def test_two_runs_with_the_same_seeds_are_identical() -> None:
    runs = []
    for _ in range(2):
        obj = GymObjective("Pendulum-v1", max_steps=50)
        opt = ephe.EPHE(np.zeros(obj.dim), 1.0, weights="shifted", population=6, elite=3)
        ephe.optimize(obj, opt, generations=3)
        runs.append(opt)
    assert runs[0] == runs[1] and runs[0].generation == 3


# Measured before the budget was set (seeds 0-9, N = 20, K = 10, sigma_0 = 1, zero start):
# every seed had all 20 candidates at 500 within 6 to 17 generations (median 10.5).
CARTPOLE_SEEDS = range(10)
CARTPOLE_GENERATIONS = 25
CARTPOLE_FAILURES = 2


def test_ephe_learns_cartpole_through_the_adapter() -> None:
    """Success: a generation in which every candidate returns 500 (the time limit), within
    25 generations; at most 2 of the 10 seeds may fail."""
    failures = []
    for seed in CARTPOLE_SEEDS:
        obj = GymObjective("CartPole-v1")
        opt = ephe.EPHE(np.zeros(obj.dim), 1.0, seed=seed, episode_seed=seed)
        result = ephe.optimize(
            obj,
            opt,
            generations=CARTPOLE_GENERATIONS,
            callback=lambda report, _opt: report.min_return >= 500.0,
        )
        if result.stop != "observer":
            failures.append(seed)
        else:
            # The learned mean is a deployable policy: a fresh episode lasts to the limit.
            act = obj.policy(opt.mean)
            env = gymnasium.make("CartPole-v1")
            obs, _ = env.reset(seed=10_000 + seed)
            steps = 0
            while True:
                obs, _, terminated, truncated, _ = env.step(act(obs))
                steps += 1
                if terminated or truncated:
                    break
            assert steps == 500, (seed, steps)
    assert len(failures) <= CARTPOLE_FAILURES, failures


def test_a_training_reward_offset_shifts_training_returns_only() -> None:
    # CartPole pays 1 per step: with the offset 1 (the ARS paper's removal of a survival
    # bonus) a training episode returns 0, while the evaluation keeps the true return.
    plain = GymObjective("CartPole-v1", normalize=False)
    shifted = GymObjective("CartPole-v1", normalize=False, train_reward_offset=1.0)
    params = np.full(plain.dim, 0.1)
    true = plain(params, 7)
    assert true > 0
    assert shifted(params, 7) == 0.0
    assert shifted.evaluate_policy(params, [7]) == [true]
    half = GymObjective("CartPole-v1", normalize=False, train_reward_offset=0.25)
    assert half(params, 7) == true * 0.75
    with pytest.raises(ValueError, match="finite"):
        GymObjective("CartPole-v1", train_reward_offset=float("nan"))
