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
from ssmdp.victim import Victim, save_victim

REPO = Path(__file__).resolve().parent.parent
TASK = "Hopper-v5"


def notebook_errors(path: Path) -> list:
    """The error outputs of an executed notebook."""
    import nbformat

    nb = nbformat.read(path, as_version=4)
    return [
        o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"
    ]


def run_stage_notebook(name: str, tmp_path: Path, params: dict | None = None, **parameters) -> Path:
    """Execute ``notebooks/<name>.ipynb`` with papermill on ``params`` (default: tiny params for
    ``TASK``); return the executed copy, asserting it has no error output."""
    import papermill as pm

    params_path = tmp_path / "params.yaml"
    params_path.write_text(yaml.safe_dump(params or tiny_params()))
    executed = tmp_path / f"{name}.ipynb"
    pm.execute_notebook(
        REPO / "notebooks" / f"{name}.ipynb",
        executed,
        parameters={"task": TASK, "params_path": str(params_path), **parameters},
        kernel_name="python3",
        progress_bar=False,
    )
    assert not notebook_errors(executed)
    return executed


def tiny_params(task: str = TASK) -> dict:
    """The repo's params.yaml cut down to one task and a budget of seconds (a fresh copy each call)."""
    return demo.tiny_params(yaml.safe_load((REPO / "params.yaml").read_text()), task)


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
