from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from ssmdp import demo
from ssmdp.config import PPOSettings
from ssmdp.ppo import build_ppo
from ssmdp.victim import MODEL_FILE, VECNORMALIZE_FILE, Victim

REPO = Path(__file__).resolve().parent.parent
TASK = "Hopper-v5"


def tiny_params(task: str = TASK) -> dict:
    """The repo's params.yaml cut down to one task and a budget of seconds (a fresh copy each call)."""
    return demo.tiny_params(yaml.safe_load((REPO / "params.yaml").read_text()), task)


@pytest.fixture(scope="session")
def victim_dir(tmp_path_factory) -> Path:
    """An untrained (randomly initialised) SB3 victim for Hopper with real VecNormalize statistics."""
    out = tmp_path_factory.mktemp("victim")
    ppo = {**tiny_params()["victim"]["ppo"], "log_std_init": -1.0}
    venv = VecNormalize(make_vec_env(TASK, n_envs=2, seed=0), clip_obs=10.0)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(50):  # move the running statistics away from (0, 1)
        venv.step(rng.uniform(-1, 1, size=(2, 3)).astype(np.float32))
    model = build_ppo(PPOSettings.model_validate(ppo), venv, seed=0)
    model.save(out / MODEL_FILE)
    venv.save(out / VECNORMALIZE_FILE)
    return out


@pytest.fixture(scope="session")
def victim(victim_dir) -> Victim:
    return Victim.load(victim_dir, TASK)
