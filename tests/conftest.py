from __future__ import annotations

import sys
import types
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from ssmdp.config import PPOSettings
from ssmdp.ppo import build_ppo
from ssmdp.victim import Victim, save_victim

from helpers import FAKE_CLASSES, FAKE_MODULE, TASK, tiny_params


@pytest.fixture(scope="session")
def victim_dir(tmp_path_factory) -> Path:
    """An untrained (randomly initialised) SB3 victim artefact for Hopper with real VecNormalize
    statistics, written as the victim stage writes it."""
    out = tmp_path_factory.mktemp("victim")
    ppo = {**tiny_params()["victim"]["ppo"], "log_std_init": -1.0}
    venv = VecNormalize(make_vec_env(TASK, n_envs=2, seed=0), clip_obs=10.0)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(50):  # move the running statistics away from (0, 1)
        venv.step(rng.uniform(-1, 1, size=(2, 3)).astype(np.float32))
    model = build_ppo(PPOSettings.model_validate(ppo), venv, seed=0)
    save_victim(out, TASK, model, venv.obs_rms.mean, venv.obs_rms.var, venv.clip_obs, venv.epsilon)
    return out


@pytest.fixture(scope="session")
def victim(victim_dir) -> Victim:
    return Victim.load(victim_dir, TASK)


@pytest.fixture
def fake_module():
    """Register the stand-ins under FAKE_MODULE while saving; gone again before anything loads."""
    module = types.ModuleType(FAKE_MODULE)
    saved = {}
    for obj in FAKE_CLASSES:
        saved[obj] = obj.__module__
        obj.__module__ = FAKE_MODULE
        setattr(module, obj.__name__, obj)
    sys.modules[FAKE_MODULE] = module
    yield
    sys.modules.pop(FAKE_MODULE, None)
    for obj, name in saved.items():
        obj.__module__ = name


@pytest.fixture(scope="session")
def adversary(tmp_path_factory, victim):
    """An untrained adversary artefact for ``victim``, loaded as the gate stage loads it."""
    from ssmdp.attacks import OptimalAttack, write_adversary_manifest
    from ssmdp.io import atomic_save
    from ssmdp.mdp import SAMDP

    out = tmp_path_factory.mktemp("adversary")
    ppo = PPOSettings.model_validate(tiny_params()["adversary"]["ppo"])
    model = build_ppo(ppo, SAMDP(make_vec_env(TASK, n_envs=1, seed=0), victim, 0.075), seed=0)
    atomic_save(out / "model.zip", model.save)
    write_adversary_manifest(out, TASK, victim, 0.075, model.policy)
    return OptimalAttack.load(out, 0.075, victim)
