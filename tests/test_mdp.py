"""The SA-MDP and SS-MDP: reward is exactly −r (− λ·g), and the victim really sees the perturbed x."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

from ssmdp.mdp import SAMDP, TerminationPenalty
from ssmdp.ss_mdp import SSMDP

from helpers import TASK


class Spy:
    """Wraps the victim and records every x it acts on."""

    def __init__(self, victim):
        self.victim, self.seen = victim, []
        self.obs_dim, self.normalizer = victim.obs_dim, victim.normalizer

    def normalize(self, obs):
        return self.victim.normalize(obs)

    def act(self, x):
        self.seen.append(x.copy())
        return self.victim.act(x)


def _twin(n=2, seed=3):
    """Two copies of the same seeded raw task: one to wrap, one to replay the victim's actions in."""
    return make_vec_env(TASK, n_envs=n, seed=seed), make_vec_env(TASK, n_envs=n, seed=seed)


def test_samdp_reward_is_minus_r_and_victim_sees_x_plus_eps_a(victim):
    eps = 0.075
    wrapped, replay = _twin()
    spy = Spy(victim)
    env = SAMDP(wrapped, spy, eps)
    assert env.action_space.shape == (11,) and env.observation_space.shape == (11,)
    x = env.reset()
    np.testing.assert_allclose(x, victim.normalize(replay.reset()), rtol=1e-6)
    rng = np.random.default_rng(0)
    for _ in range(40):
        a = rng.uniform(-3, 3, size=(2, 11)).astype(np.float32)  # out of the box on purpose: clipped
        x_next, reward, done, _ = env.step(a)
        seen = spy.seen[-1]
        np.testing.assert_allclose(seen, x + eps * np.clip(a, -1, 1), rtol=1e-6, atol=1e-7)
        assert np.abs(seen - x).max() <= eps + 1e-6
        _, r, d, _ = replay.step(victim.act(seen))
        np.testing.assert_allclose(reward, -r, rtol=1e-6)
        np.testing.assert_array_equal(done, d)
        x = x_next


@pytest.mark.parametrize(
    "kwargs, ends",
    [
        ({"healthy_z_range": (1.3, 2.0)}, "fall"),  # the torso starts at z = 1.25: every step is a fall
        ({"max_episode_steps": 5}, "time limit"),  # too soon to fall: every episode ends at the limit
    ],
)
def test_termination_penalty_charges_falls_only(victim, kwargs, ends):
    penalty = 7.0
    plain = SAMDP(make_vec_env(TASK, n_envs=3, seed=3, env_kwargs=kwargs), victim, 0.3)
    charged = TerminationPenalty(
        SAMDP(make_vec_env(TASK, n_envs=3, seed=3, env_kwargs=kwargs), victim, 0.3), penalty
    )
    plain.reset(), charged.reset()
    rng = np.random.default_rng(0)
    n_done = 0
    for _ in range(20):
        a = rng.uniform(-1, 1, size=(3, 11)).astype(np.float32)
        _, r, done, infos = plain.step(a)
        _, r_charged, done_charged, _ = charged.step(a)
        np.testing.assert_array_equal(done, done_charged)
        assert all(
            i.get("TimeLimit.truncated", False) == (ends == "time limit")
            for i, d in zip(infos, done, strict=True)
            if d
        )
        np.testing.assert_allclose(r_charged, r - penalty * done * (ends == "fall"), rtol=1e-6)
        n_done += done.sum()
    assert n_done > 0
    with pytest.raises(ValueError, match="penalty"):
        TerminationPenalty(plain, -1.0)


def test_samdp_refuses_bad_input(victim):
    with pytest.raises(ValueError, match="epsilon must be > 0"):
        SAMDP(make_vec_env(TASK, n_envs=1), victim, 0.0)
    with pytest.raises(ValueError, match="victim expects"):
        SAMDP(make_vec_env("HalfCheetah-v5", n_envs=1), victim, 0.1)


class Fixed:
    epsilon = 0.1

    def perturb(self, x):
        return np.full_like(x, 0.1)


@pytest.mark.parametrize("cost", [0.0, 0.5])
def test_ssmdp_reward_is_minus_r_minus_lambda_g(victim, cost):
    wrapped, replay = _twin()
    spy = Spy(victim)
    env = SSMDP(wrapped, spy, Fixed(), attack_cost=cost)
    x = env.reset()
    replay.reset()
    for t in range(30):
        g = np.array([t % 2, 1])
        x_next, reward, _, _ = env.step(g)
        np.testing.assert_allclose(spy.seen[-1], x + g[:, None] * 0.1, rtol=1e-6)
        _, r, _, _ = replay.step(victim.act(spy.seen[-1]))
        np.testing.assert_allclose(reward, -r - cost * g, rtol=1e-6)
        x = x_next


def test_ssmdp_spaces(victim):
    env = SSMDP(make_vec_env(TASK, n_envs=1), victim, Fixed())
    assert env.action_space.n == 2 and env.observation_space.shape == (11,)
    shown = SSMDP(make_vec_env(TASK, n_envs=1), victim, Fixed(), show_delta=True)
    assert shown.observation_space.shape == (22,)
    np.testing.assert_allclose(shown.reset()[:, 11:], 0.1)
    with pytest.raises(ValueError, match="attack_cost"):
        SSMDP(make_vec_env(TASK, n_envs=1), victim, Fixed(), attack_cost=-1)


class _Push:
    """A deterministic adversary that changes what the untrained victim does."""

    epsilon = 0.3

    def perturb(self, x):
        return np.where(x > 0, -0.3, 0.3).astype(np.float32)


def _first_episode_return(env, g: int) -> tuple[float, int]:
    env.reset()
    total, steps = 0.0, 0
    while True:
        _, reward, done, _ = env.step(np.array([g]))
        total, steps = total - float(reward[0]), steps + 1
        if done[0]:
            return total, steps


@pytest.mark.parametrize("g", [0, 1])
def test_ssmdp_constant_gate_reproduces_clean_and_full_time_episodes(victim, g):
    """Lemma 1's MDP with g ≡ 1 is the Optimal Attack's episode, with g ≡ 0 the clean one."""
    from ssmdp.gates import Always, Never
    from ssmdp.rollout import rollout

    seed = 11  # SB3 seeds env 0 of make_vec_env(seed=s) with s, as rollout seeds its episode
    env = SSMDP(make_vec_env(TASK, n_envs=1, seed=seed), victim, _Push())
    total, steps = _first_episode_return(env, g)
    gate = Always() if g else Never()
    res = rollout(victim, TASK, [seed], adversary=_Push(), gate=gate, n_envs=1)
    assert steps == res.lengths[0]
    assert total == pytest.approx(res.returns[0], rel=1e-6)
    assert res.attack_rates[0] == g
    other = rollout(victim, TASK, [seed], adversary=_Push(), gate=Never() if g else Always(), n_envs=1)
    assert other.returns[0] != pytest.approx(res.returns[0], rel=1e-3), "the adversary must matter here"


def test_attacker_env_is_made_with_env_kwargs_and_names_a_bad_one(victim):
    from ssmdp.adversary_training import attacker_env
    from ssmdp.config import parse_params

    from helpers import tiny_params

    raw = tiny_params()
    raw["adversary"]["env_kwargs"][TASK] = {"max_episode_steps": 5}
    raw["adversary"]["termination_penalty"][TASK] = 2.0
    env = attacker_env(TASK, parse_params(raw), 2, victim)
    assert isinstance(env, TerminationPenalty) and env.penalty == 2.0
    env.reset()
    dones = [env.step(np.zeros((2, 11), dtype=np.float32))[2] for _ in range(5)]
    assert dones[-1].all() and not any(d.any() for d in dones[:-1])  # the 5-step limit holds

    raw["adversary"]["env_kwargs"][TASK] = {"no_such_argument": 1}
    with pytest.raises(ValueError, match=f"adversary.env_kwargs.{TASK}"):
        attacker_env(TASK, parse_params(raw), 2, victim)
