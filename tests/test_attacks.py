"""Preliminary adversaries: the L∞ bound holds for any input, by construction."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ssmdp.attacks import OptimalAttack, RandomAttack
from ssmdp.rollout import rollout
from ssmdp.victim import CheckpointError

from helpers import TASK


class _Wild(torch.nn.Module):
    """A stand-in adversary network with outputs far outside [−1, 1]."""

    def forward(self, x):
        return 1e4 * torch.sin(x) + x**3


finite = st.floats(-1e6, 1e6, allow_nan=False, width=32)


@settings(max_examples=60, deadline=None)
@given(
    x=arrays(np.float32, st.tuples(st.integers(1, 8), st.just(11)), elements=finite),
    eps=st.floats(1e-4, 0.99),
)
def test_optimal_attack_is_bounded(x, eps):
    delta = OptimalAttack(_Wild(), eps, 11).perturb(x)
    assert delta.shape == x.shape
    assert np.abs(delta).max() <= eps


@settings(max_examples=30, deadline=None)
@given(
    x=arrays(np.float32, st.tuples(st.integers(1, 8), st.just(11)), elements=finite),
    eps=st.floats(1e-4, 0.99),
    seed=st.integers(0, 2**31),
)
def test_random_attack_is_bounded(x, eps, seed):
    delta = RandomAttack(eps, seed).perturb(x)
    assert delta.shape == x.shape and np.abs(delta).max() <= eps


def test_optimal_attack_is_eps_times_clipped_mean():
    class Lin(torch.nn.Module):
        def forward(self, x):
            return 2 * x

    x = np.array([[0.1, -0.3, 2.0, -5.0]], dtype=np.float32)
    np.testing.assert_allclose(OptimalAttack(Lin(), 0.1, 4).perturb(x), [[0.02, -0.06, 0.1, -0.1]], rtol=1e-6)


def test_random_attack_is_seeded():
    x = np.zeros((3, 5), dtype=np.float32)
    np.testing.assert_array_equal(RandomAttack(0.1, 7).perturb(x), RandomAttack(0.1, 7).perturb(x))
    assert not np.array_equal(RandomAttack(0.1, 7).perturb(x), RandomAttack(0.1, 8).perturb(x))


@pytest.mark.parametrize("eps", [0.0, -0.1])
def test_non_positive_epsilon_is_refused(eps):
    with pytest.raises(ValueError, match="epsilon must be > 0"):
        RandomAttack(eps, 0)
    with pytest.raises(ValueError, match="epsilon must be > 0"):
        OptimalAttack(_Wild(), eps, 11)


def test_wrong_size_is_refused():
    with pytest.raises(ValueError, match=r"shape \(n, 11\)"):
        OptimalAttack(_Wild(), 0.1, 11).perturb(np.zeros((2, 17), dtype=np.float32))


class _Zero:
    """δ ≡ 0: an attack with no budget."""

    epsilon = 1e-9

    def perturb(self, x):
        return np.zeros_like(x)


def test_zero_perturbation_leaves_every_return_unchanged(victim):
    seeds = [3, 4, 5]
    clean = rollout(victim, TASK, seeds, n_envs=2)
    attacked = rollout(victim, TASK, seeds, adversary=_Zero(), n_envs=2)
    np.testing.assert_array_equal(clean.returns, attacked.returns)
    np.testing.assert_array_equal(attacked.attack_rates, 1.0)


def test_load_checks_epsilon_and_size(tmp_path, victim_dir, victim):
    import shutil

    from stable_baselines3 import PPO

    from ssmdp.attacks import write_adversary_manifest

    with pytest.raises(CheckpointError, match="missing"):
        OptimalAttack.load(tmp_path, 0.075, victim)
    shutil.copy(victim_dir / "model.zip", tmp_path / "model.zip")  # a PPO whose action is 3-d, not 11-d
    policy = PPO.load(tmp_path / "model.zip", device="cpu").policy  # our own fixture: trusted
    write_adversary_manifest(tmp_path, TASK, victim, 0.05, policy)
    with pytest.raises(CheckpointError, match=r"epsilon is 0\.05, expected 0\.075"):
        OptimalAttack.load(tmp_path, 0.075, victim)
    write_adversary_manifest(tmp_path, TASK, victim, 0.075, policy)
    with pytest.raises(CheckpointError, match=r"policy action_shape is \[3\], expected \[11\]"):
        OptimalAttack.load(tmp_path, 0.075, victim)
    assert not (tmp_path / "metrics.json").exists()  # ε lives in the manifest
