"""A training killed with SIGKILL and run again resumes from its checkpoint and ends exactly where an
uninterrupted run ends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
import yaml
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from ssmdp.checkpoint import ENV_VAR
from ssmdp.config import PPOSettings
from ssmdp.ppo import SelectBest, build_ppo, learn
from ssmdp.ss_mdp import SSMDP
from ssmdp.victim import Victim

from helpers import REPO, TASK, tiny_params

TRAIN = """
import sys, yaml
from ssmdp.config import Params
from ssmdp.victim_training import train_victim
params = Params.model_validate(yaml.safe_load(open(sys.argv[1])))
train_victim(sys.argv[2], params, sys.argv[3])
"""


def _params(tmp_path: Path) -> Path:
    raw = tiny_params()
    raw["victim"].update(timesteps={TASK: 2048}, eval_every=256)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _train(params: Path, out: Path, checkpoints: Path | None) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if k != ENV_VAR}
    if checkpoints is not None:
        env[ENV_VAR] = str(checkpoints)
    return subprocess.Popen(
        [sys.executable, "-c", TRAIN, str(params), TASK, str(out)],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _weights(out: Path) -> list[np.ndarray]:
    return [p.detach().numpy().copy() for p in Victim.load(out, TASK).actor.parameters()]


def _checkpoint_step(path: Path) -> int:
    try:
        return torch.load(path, weights_only=True)["model"]["num_timesteps"]
    except Exception:  # not written yet
        return -1


def test_killed_training_resumes_to_the_same_weights(tmp_path):
    params = _params(tmp_path)
    plain = _train(params, tmp_path / "plain", None)
    assert plain.wait() == 0, plain.stdout.read()

    checkpoints = tmp_path / "checkpoints"
    first = _train(params, tmp_path / "killed", checkpoints)
    path = checkpoints / f"victim@{TASK}.pt"
    deadline = time.monotonic() + 300
    while _checkpoint_step(path) < 512 and first.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert first.poll() is None, "the run ended before it could be killed"
    first.send_signal(signal.SIGKILL)
    first.wait()
    killed_at = _checkpoint_step(path)
    assert 512 <= killed_at < 2048

    second = _train(params, tmp_path / "killed", checkpoints)
    log = second.communicate()[0]
    assert second.returncode == 0, log
    assert f"resumed at env step {killed_at:,}" in log

    for a, b in zip(_weights(tmp_path / "plain"), _weights(tmp_path / "killed"), strict=True):
        np.testing.assert_array_equal(a, b)
    for name in ("normalizer.npz",):
        assert (tmp_path / "plain" / name).read_bytes() == (tmp_path / "killed" / name).read_bytes()
    curves = [
        pd.read_csv(tmp_path / d / "curve.csv").drop(columns="wall_seconds") for d in ("plain", "killed")
    ]
    pd.testing.assert_frame_equal(*curves)
    assert torch.load(path, weights_only=True)["finished"]


def test_a_checkpoint_of_another_run_is_ignored(tmp_path, capsys):
    from ssmdp.checkpoint import load_checkpoint

    path = tmp_path / "run.pt"
    torch.save({"key": "another run"}, path)
    assert load_checkpoint(path, "this run") is None
    path.write_bytes(b"not a checkpoint")
    assert load_checkpoint(path, "this run") is None
    assert "unreadable" in capsys.readouterr().out


class _Interrupt(Exception):
    pass


def _gate_run(victim, adversary, interrupt_after: Path | None = None):
    """A gate training as the gate stage sets it up: the SS-MDP, rewards normalized, observations
    not. With ``interrupt_after``, the selection raises once that checkpoint is on disk, as a kill
    at that moment would."""
    venv = VecNormalize(
        SSMDP(make_vec_env(TASK, n_envs=2, seed=3), victim, adversary, attack_cost=0.5),
        norm_obs=False,
        norm_reward=True,
    )
    settings = PPOSettings.model_validate(tiny_params()["gate"]["ppo"])
    model = build_ppo(settings, venv, seed=3)

    def evaluate(m) -> dict:
        if interrupt_after is not None and _checkpoint_step(interrupt_after) > 0:
            raise _Interrupt
        return {"score": float(m.num_timesteps % 3)}

    return model, SelectBest(256, evaluate, lambda m: None)


def test_an_interrupted_gate_training_resumes_to_the_same_weights(tmp_path, monkeypatch, victim, adversary):
    model, select = _gate_run(victim, adversary)
    learn(model, 1024, select, "gate")
    plain = [p.detach().clone() for p in model.policy.parameters()]

    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    model, select = _gate_run(victim, adversary, interrupt_after=tmp_path / "gate.pt")
    with pytest.raises(_Interrupt):
        learn(model, 1024, select, "gate")
    assert _checkpoint_step(tmp_path / "gate.pt") == 256
    model, select = _gate_run(victim, adversary)
    learn(model, 1024, select, "gate")
    assert select._resumed and model.num_timesteps == 1024
    for a, b in zip(plain, model.policy.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
