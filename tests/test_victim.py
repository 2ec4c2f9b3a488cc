"""The Victim interface every attack uses: shapes, determinism, clipping, clear errors."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
from conftest import TASK

from ssmdp.victim import MODEL_FILE, VECNORMALIZE_FILE, CheckpointError, SB3Actor, Victim


def test_shapes_and_batching(victim):
    assert (victim.obs_dim, victim.act_dim) == (11, 3)
    obs = np.random.default_rng(0).normal(size=(7, 11))
    x = victim.normalize(obs)
    a = victim.act(x)
    assert x.shape == (7, 11) and x.dtype == np.float32
    assert a.shape == (7, 3)
    # batching changes nothing: row by row gives the same actions
    rows = np.concatenate([victim.act(x[i : i + 1]) for i in range(7)])
    np.testing.assert_allclose(rows, a, atol=1e-6)


def test_normalize_matches_vecnormalize(victim, victim_dir):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from ssmdp.envs import make_env

    vn = VecNormalize.load(str(victim_dir / VECNORMALIZE_FILE), DummyVecEnv([lambda: make_env(TASK)]))
    obs = np.random.default_rng(1).normal(scale=5, size=(5, 11))
    np.testing.assert_allclose(victim.normalize(obs), vn.normalize_obs(obs), rtol=1e-5, atol=1e-5)
    assert np.abs(victim.normalize(obs * 1e6)).max() <= 10.0


def test_deterministic_and_matches_sb3_predict(victim, victim_dir):
    from stable_baselines3 import PPO

    x = victim.normalize(np.random.default_rng(2).normal(size=(4, 11)))
    np.testing.assert_array_equal(victim.act(x), victim.act(x))
    model = PPO.load(victim_dir / MODEL_FILE, device="cpu")
    expected, _ = model.predict(x, deterministic=True)
    np.testing.assert_allclose(victim.act(x), expected, atol=1e-6)


def test_actions_clipped_to_box(victim):
    x = np.full((3, 11), 10.0, dtype=np.float32) * np.array([[1], [-1], [0.5]], dtype=np.float32)
    with_scale = Victim(victim.normalizer, _Huge(), victim.action_low, victim.action_high)
    a = with_scale.act(x)
    assert (a <= victim.action_high).all() and (a >= victim.action_low).all()
    assert np.isin(a, [-1.0, 1.0]).any()


class _Huge:
    def eval(self):
        return self

    def __call__(self, x):
        return 1e3 * x[:, :3]


def test_wrong_observation_size(victim):
    with pytest.raises(ValueError, match=r"shape \(n, 11\)"):
        victim.normalize(np.zeros((2, 17)))
    with pytest.raises(ValueError, match=r"shape \(n, 11\)"):
        victim.act(np.zeros(11))


def test_missing_checkpoint(tmp_path):
    with pytest.raises(CheckpointError, match="missing"):
        Victim.load(tmp_path, TASK)


def test_corrupt_checkpoint(tmp_path, victim_dir):
    shutil.copy(victim_dir / VECNORMALIZE_FILE, tmp_path / VECNORMALIZE_FILE)
    (tmp_path / MODEL_FILE).write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match="not a readable SB3 PPO"):
        Victim.load(tmp_path, TASK)
    shutil.copy(victim_dir / MODEL_FILE, tmp_path / MODEL_FILE)
    (tmp_path / VECNORMALIZE_FILE).write_bytes(b"\x80\x04garbage")
    with pytest.raises(CheckpointError, match="not a readable VecNormalize"):
        Victim.load(tmp_path, TASK)


def test_victim_of_another_task(victim_dir):
    with pytest.raises(CheckpointError, match=r"HalfCheetah-v5 gives \(17,\)"):
        Victim.load(victim_dir, "HalfCheetah-v5")


def test_unknown_task(victim_dir):
    with pytest.raises(ValueError, match="unknown task"):
        Victim.load(victim_dir, "Humanoid-v9")


def test_sb3_actor_is_exactly_the_distribution_mode(victim_dir):
    from stable_baselines3 import PPO

    policy = PPO.load(victim_dir / MODEL_FILE, device="cpu").policy
    x = torch.as_tensor(np.random.default_rng(4).normal(0, 3, (64, 11)).astype(np.float32))
    with torch.no_grad():
        expected = policy.get_distribution(x).get_actions(deterministic=True)
        assert torch.equal(SB3Actor(policy)(x), expected)  # bit for bit: committed results rely on it


def test_sb3_actor_refuses_a_discrete_policy(tmp_path):
    from stable_baselines3 import PPO

    policy = PPO("MlpPolicy", "CartPole-v1", device="cpu").policy
    with pytest.raises(TypeError, match="diagonal Gaussian"):
        SB3Actor(policy)
