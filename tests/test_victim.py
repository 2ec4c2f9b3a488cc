"""The Victim interface every attack uses: shapes, determinism, clipping, clear errors."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from ssmdp.artefacts import sha256_file
from ssmdp.io import read_json, write_json
from ssmdp.victim import MODEL_FILE, NORMALIZER_FILE, CheckpointError, SB3Actor, Victim

from helpers import TASK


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

    with np.load(victim_dir / NORMALIZER_FILE, allow_pickle=False) as stats:
        vn = VecNormalize(
            DummyVecEnv([lambda: make_env(TASK)]),
            training=False,
            clip_obs=float(stats["clip_obs"]),
            epsilon=float(stats["epsilon"]),
        )
        vn.obs_rms.mean, vn.obs_rms.var = stats["mean"], stats["var"]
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


def _vouch(directory):
    """Make the manifest list the files as they are now, so the loader gets to parse them."""
    manifest = read_json(directory / "manifest.json")
    manifest["files"] = {name: sha256_file(directory / name) for name in manifest["files"]}
    write_json(directory / "manifest.json", manifest)


def test_corrupt_checkpoint(tmp_path, victim_dir):
    d = tmp_path / "victim"
    shutil.copytree(victim_dir, d)
    (d / MODEL_FILE).write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match="incomplete or mismatched"):
        Victim.load(d, TASK)
    _vouch(d)
    with pytest.raises(CheckpointError, match="not a readable SB3 PPO"):
        Victim.load(d, TASK)
    shutil.copy(victim_dir / MODEL_FILE, d / MODEL_FILE)
    (d / NORMALIZER_FILE).write_bytes(b"\x80\x04garbage")
    _vouch(d)
    with pytest.raises(CheckpointError, match="not a readable normalizer"):
        Victim.load(d, TASK)
    (d / NORMALIZER_FILE).unlink()
    with pytest.raises(CheckpointError, match=r"missing: .*normalizer\.npz"):
        Victim.load(d, TASK)


def test_victim_of_another_task(victim_dir):
    with pytest.raises(CheckpointError, match=r"task is 'Hopper-v5', expected 'HalfCheetah-v5'"):
        Victim.load(victim_dir, "HalfCheetah-v5")


def test_unknown_task(victim_dir):
    with pytest.raises(ValueError, match="unknown task"):
        Victim.load(victim_dir, "Humanoid-v9")


def test_sb3_actor_is_exactly_the_distribution_mode(victim_dir, victim):
    from stable_baselines3 import PPO

    policy = PPO.load(victim_dir / MODEL_FILE, device="cpu").policy  # our own fixture: trusted
    x = torch.as_tensor(np.random.default_rng(4).normal(0, 3, (64, 11)).astype(np.float32))
    with torch.no_grad():
        expected = policy.get_distribution(x).get_actions(deterministic=True)
        assert torch.equal(SB3Actor(policy)(x), expected)  # bit for bit: committed results rely on it
        # The policy rebuilt from the weights alone (Victim.load) is the same, bit for bit.
        assert torch.equal(victim.actor(x), expected)


def test_sb3_actor_refuses_a_discrete_policy(tmp_path):
    from stable_baselines3 import PPO

    policy = PPO("MlpPolicy", "CartPole-v1", device="cpu").policy
    with pytest.raises(TypeError, match="diagonal Gaussian"):
        SB3Actor(policy)
