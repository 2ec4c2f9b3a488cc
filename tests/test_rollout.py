"""The one rollout loop: deterministic in the seeds, batched, with honest bookkeeping."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import TASK

from ssmdp.rollout import rollout


def test_same_seeds_same_returns_different_seeds_differ(victim):
    a = rollout(victim, TASK, [1, 2, 3], n_envs=2)
    b = rollout(victim, TASK, [1, 2, 3], n_envs=2)
    c = rollout(victim, TASK, [4, 5, 6], n_envs=2)
    np.testing.assert_array_equal(a.returns, b.returns)
    np.testing.assert_array_equal(a.lengths, b.lengths)
    assert not np.allclose(a.returns, c.returns)


def test_results_do_not_depend_on_batch_layout(victim):
    seeds = [10, 11, 12, 13, 14]
    one = rollout(victim, TASK, seeds, n_envs=1)
    many = rollout(victim, TASK, seeds, n_envs=3)
    np.testing.assert_array_equal(one.lengths, many.lengths)
    np.testing.assert_allclose(one.returns, many.returns, rtol=1e-5)


def test_matches_a_plain_gymnasium_episode(victim):
    env = gym.make(TASK)
    obs, _ = env.reset(seed=7)
    total, steps, done = 0.0, 0, False
    while not done:
        action = victim.act(victim.normalize(obs[None]))[0]
        obs, r, term, trunc, _ = env.step(action)
        total, steps, done = total + r, steps + 1, term or trunc
    res = rollout(victim, TASK, [7])
    assert res.lengths[0] == steps
    assert res.returns[0] == pytest.approx(total, rel=1e-6)


def test_no_attack_means_attack_rate_zero_and_summary(victim):
    res = rollout(victim, TASK, [1, 2], n_envs=2)
    s = res.summary()
    assert s["attack_rate"] == 0.0 and s["episodes"] == 2
    assert list(res.to_frame().columns) == ["seed", "return", "length", "attack_rate"]
    assert s["mean"] == pytest.approx(res.returns.mean())


def test_on_step_sees_every_step(victim):
    counted = np.zeros(3, dtype=int)

    def count(step):
        np.add.at(counted, step.episodes, 1)
        assert step.x.shape[1] == victim.obs_dim

    res = rollout(victim, TASK, [1, 2, 3], n_envs=2, on_step=count)
    np.testing.assert_array_equal(counted, res.lengths)


def test_bad_input(victim):
    with pytest.raises(ValueError, match="at least one seed"):
        rollout(victim, TASK, [])
    with pytest.raises(ValueError, match="needs an adversary"):
        rollout(victim, TASK, [1], gate=object())
    with pytest.raises(ValueError, match="victim expects 11"):
        rollout(victim, "HalfCheetah-v5", [1])
