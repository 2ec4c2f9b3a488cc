"""Gates gate: what they decide, and that the rollout applies exactly what they decide."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

from ssmdp.config import PPOSettings
from ssmdp.gate_training import bias_towards_attack, save_gate
from ssmdp.gates import Always, LearnedGate, Never, RandomGate, Tentative
from ssmdp.ppo import build_ppo
from ssmdp.rollout import rollout
from ssmdp.ss_mdp import SSMDP
from ssmdp.victim import CheckpointError

from helpers import TASK, tiny_params


class Push:
    epsilon = 0.3

    def perturb(self, x):
        return np.where(x > 0, -0.3, 0.3).astype(np.float32)


def test_constant_gates():
    x = np.zeros((4, 11), dtype=np.float32)
    np.testing.assert_array_equal(Always().decide(x, x), 1)
    np.testing.assert_array_equal(Never().decide(x, x), 0)


def test_random_gate_rate_and_seed():
    x = np.zeros((20_000, 3), dtype=np.float32)
    g = RandomGate(0.3, seed=1).decide(x, x)
    assert abs(g.mean() - 0.3) < 0.02
    np.testing.assert_array_equal(g, RandomGate(0.3, seed=1).decide(x, x))
    with pytest.raises(ValueError, match=r"p must be in \[0, 1\]"):
        RandomGate(1.5, seed=0)


def test_rollout_attack_rate_follows_the_gate(victim):
    seeds = [1, 2, 3, 4]
    never = rollout(victim, TASK, seeds, adversary=Push(), gate=Never(), n_envs=2)
    clean = rollout(victim, TASK, seeds, n_envs=2)
    np.testing.assert_array_equal(never.returns, clean.returns)
    assert never.summary()["attack_rate"] == 0.0
    always = rollout(victim, TASK, seeds, adversary=Push(), gate=Always(), n_envs=2)
    full = rollout(victim, TASK, seeds, adversary=Push(), n_envs=2)
    np.testing.assert_array_equal(always.returns, full.returns)
    assert always.summary()["attack_rate"] == 1.0
    half = rollout(victim, TASK, seeds, adversary=Push(), gate=RandomGate(0.5, seed=0), n_envs=2)
    assert 0.3 < half.summary()["attack_rate"] < 0.7


def _q_prefers_zero_action(x, a):
    return -np.square(a).sum(axis=1)


def test_tentative_extremes_and_monotone_in_beta(victim):
    gate = Tentative(_q_prefers_zero_action, victim, beta=0.0)
    x = victim.normalize(np.random.default_rng(0).normal(size=(256, 11)))
    delta = Push().perturb(x)
    t = gate.tentative(x, delta)
    assert t.shape == (256,) and np.isfinite(t).all()
    betas = np.linspace(-1, 1, 21)
    rates = [Tentative(_q_prefers_zero_action, victim, b).decide(x, delta).mean() for b in betas]
    assert all(a >= b for a, b in itertools.pairwise(rates)), "the gated fraction rose with β"
    assert rates[0] > rates[-1]
    assert Tentative(_q_prefers_zero_action, victim, np.inf).decide(x, delta).sum() == 0
    assert Tentative(_q_prefers_zero_action, victim, -np.inf).decide(x, delta).all()
    with pytest.raises(ValueError, match="nan"):
        Tentative(_q_prefers_zero_action, victim, float("nan"))


def test_tentative_at_infinite_beta_is_clean_and_at_minus_infinity_is_full_time(victim):
    seeds = [5, 6]
    q = _q_prefers_zero_action
    high = rollout(victim, TASK, seeds, adversary=Push(), gate=Tentative(q, victim, np.inf), n_envs=2)
    low = rollout(victim, TASK, seeds, adversary=Push(), gate=Tentative(q, victim, -np.inf), n_envs=2)
    np.testing.assert_array_equal(high.returns, rollout(victim, TASK, seeds, n_envs=2).returns)
    np.testing.assert_array_equal(
        low.returns, rollout(victim, TASK, seeds, adversary=Push(), n_envs=2).returns
    )
    assert high.summary()["attack_rate"] == 0.0 and low.summary()["attack_rate"] == 1.0


@pytest.mark.parametrize("show_delta", [False, True])
def test_learned_gate_round_trip_and_start_bias(tmp_path, victim, adversary, show_delta):
    ppo = PPOSettings.model_validate(tiny_params()["adversary"]["ppo"])
    env = SSMDP(make_vec_env(TASK, n_envs=2, seed=0), victim, adversary, show_delta=show_delta)
    model = build_ppo(ppo, env, seed=0)
    bias_towards_attack(model.policy, 0.95)
    save_gate(model, tmp_path / "gate", victim, adversary, show_delta)
    gate = LearnedGate.load(tmp_path / "gate" / "model.zip", victim, show_delta, adversary)
    x = victim.normalize(np.random.default_rng(0).normal(size=(64, 11)))
    np.testing.assert_array_equal(gate.decide(x, adversary.perturb(x)), 1)  # deterministic: argmax
    import torch

    probs = model.policy.get_distribution(torch.as_tensor(env.reset())).distribution.probs[:, 1]
    assert torch.allclose(probs, torch.tensor(0.95), atol=0.02)
    with pytest.raises(CheckpointError, match=f"show_delta is {show_delta}, expected {not show_delta}"):
        LearnedGate.load(tmp_path / "gate" / "model.zip", victim, not show_delta, adversary)
    with pytest.raises(CheckpointError, match="missing"):
        LearnedGate.load(tmp_path / "nope.zip", victim, show_delta, adversary)
