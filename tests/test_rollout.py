"""The one rollout loop: deterministic in the seeds, batched, with honest bookkeeping."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from ssmdp.rollout import rollout

from helpers import TASK


def test_same_seeds_same_returns_different_seeds_differ(victim):
    a = rollout(victim, TASK, [1, 2, 3], n_envs=2)
    b = rollout(victim, TASK, [1, 2, 3], n_envs=2)
    c = rollout(victim, TASK, [4, 5, 6], n_envs=2)
    np.testing.assert_array_equal(a.returns, b.returns)
    np.testing.assert_array_equal(a.lengths, b.lengths)
    assert not np.allclose(a.returns, c.returns)


def test_results_agree_across_batch_layouts(victim):
    # Not bit for bit in general: a batch of another size sums its matrix products in another order.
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


class _NaNVictim:
    """A victim whose action turns NaN at the second step."""

    def __init__(self, victim):
        self.victim, self.calls = victim, 0
        self.obs_dim, self.act_dim = victim.obs_dim, victim.act_dim

    def normalize(self, obs):
        return self.victim.normalize(obs)

    def act(self, x):
        self.calls += 1
        a = self.victim.act(x)
        return a * np.nan if self.calls > 1 else a


def test_a_non_finite_action_stops_the_rollout_naming_task_and_step(victim):
    with pytest.raises(FloatingPointError, match=rf"{TASK}: non-finite action at rollout step 2"):
        rollout(_NaNVictim(victim), TASK, [1, 2], n_envs=2)


def test_a_non_finite_value_stops_training_naming_what_and_step():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecEnvWrapper

    from ssmdp.config import PPOSettings
    from ssmdp.ppo import SelectBest, build_ppo, learn

    class NaNReward(VecEnvWrapper):
        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            obs, reward, done, info = self.venv.step_wait()
            return obs, reward * np.nan, done, info

    ppo = PPOSettings.model_validate(
        {"n_envs": 1, "n_steps": 16, "batch_size": 16, "n_epochs": 1, "learning_rate": 1e-3,
         "anneal_lr": False, "gamma": 0.99, "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0,
         "vf_coef": 0.5, "max_grad_norm": 0.5, "log_std_init": 0.0, "net_arch": [8], "activation": "tanh"}
    )  # fmt: skip
    model = build_ppo(ppo, NaNReward(make_vec_env(TASK, n_envs=1, seed=0)), seed=0)
    select = SelectBest(10**9, lambda m: {"score": 0.0}, lambda m: None)
    with pytest.raises(FloatingPointError, match=r"victim@Hopper-v5: non-finite value at env step"):
        learn(model, 64, select, f"victim@{TASK}")
