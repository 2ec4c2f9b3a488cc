"""Periodic checkpoints of a PPO training, so that an interrupted stage resumes where it stopped.

A checkpoint is taken at the start of a rollout, when PPO holds no half-collected data: the policy
and optimizer, PPO's counters and last observation, VecNormalize's statistics, every environment's
exact MuJoCo integration state (``mj_getState``), step counter and random generator, the global
random generators, the selection callback's record and the best artefact saved so far. A resumed
run therefore continues the same trajectory and reaches the same weights as one never interrupted
(``tests/test_checkpoint.py`` kills one and compares).

Checkpoints are written only when ``SSMDP_CHECKPOINTS`` names a folder (:mod:`ssmdp.stage` sets
it per stage and deletes it once the stage has succeeded). Each run has a file named by its
``what`` and is used only if its fingerprint — hyperparameters, seed, steps, starting weights and
the victim and adversary inside the env — equals the new run's; anything else starts afresh. The
file is read with ``torch.load(weights_only=True)``: it holds tensors, numbers and strings only.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import re
from collections import deque
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper, VecNormalize

from ssmdp.io import atomic_save

ENV_VAR = "SSMDP_CHECKPOINTS"
_MJ_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
# OrderEnforcing's and PassiveEnvChecker's "has it happened yet": restored so that their first-call
# checks, which need the reset that came before the checkpoint, are not run again.
_FLAGS = ("_has_reset", "checked_reset", "checked_step", "checked_render", "checked_data_reuse")


def checkpoint_path(what: str) -> Path | None:
    """Where the run called ``what`` keeps its checkpoint, or None if checkpoints are off."""
    root = os.environ.get(ENV_VAR)
    if not root:
        return None
    return Path(root) / (re.sub(r"[^A-Za-z0-9_.=@-]+", "_", what) + ".pt")


# --- the parts of the state ----------------------------------------------------------------------


def _wrappers(venv: VecEnv) -> list[VecEnv]:
    chain = [venv]
    while isinstance(chain[-1], VecEnvWrapper):
        chain.append(chain[-1].venv)
    return chain


def _tensor(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.array(a, copy=True))


def _rms(rms) -> dict:
    return {"mean": _tensor(rms.mean), "var": _tensor(rms.var), "count": float(rms.count)}


def _set_rms(rms, state: dict) -> None:
    rms.mean, rms.var, rms.count = state["mean"].numpy(), state["var"].numpy(), state["count"]


def _gym_env_state(env) -> dict:
    """One environment: MuJoCo's integration state and what its wrappers count."""
    base = env.unwrapped
    state = np.empty(mujoco.mj_stateSize(base.model, _MJ_STATE))
    mujoco.mj_getState(base.model, base.data, state, _MJ_STATE)
    out: dict[str, Any] = {"mujoco": _tensor(state), "np_random": base.np_random.bit_generator.state}
    layer = env
    while True:
        name = type(layer).__name__
        if hasattr(layer, "_elapsed_steps"):
            out[f"{name}._elapsed_steps"] = layer._elapsed_steps
        for flag in _FLAGS:
            if hasattr(layer, flag):
                out[f"{name}.{flag}"] = bool(getattr(layer, flag))
        if isinstance(layer, Monitor):
            out["monitor"] = {
                "rewards": [float(r) for r in layer.rewards],
                "needs_reset": bool(layer.needs_reset),
                "total_steps": int(layer.total_steps),
            }
        if layer is base:
            return out
        layer = layer.env


def _set_gym_env_state(env, state: dict) -> None:
    base = env.unwrapped
    mujoco.mj_setState(base.model, base.data, state["mujoco"].numpy(), _MJ_STATE)
    base.np_random.bit_generator.state = state["np_random"]
    layer = env
    while True:
        name = type(layer).__name__
        if f"{name}._elapsed_steps" in state:
            layer._elapsed_steps = state[f"{name}._elapsed_steps"]
        for flag in _FLAGS:
            if f"{name}.{flag}" in state:
                setattr(layer, flag, state[f"{name}.{flag}"])
        if isinstance(layer, Monitor):
            m = state["monitor"]
            layer.rewards, layer.needs_reset, layer.total_steps = (
                list(m["rewards"]),
                m["needs_reset"],
                m["total_steps"],
            )
        if layer is base:
            return
        layer = layer.env


def _venv_state(venv: VecEnv) -> dict:
    out: dict[str, Any] = {}
    for layer in _wrappers(venv):
        if isinstance(layer, VecNormalize):
            # vars(): VecNormalize makes no obs_rms when norm_obs is off, and attribute lookup
            # would fall through to the wrapped env.
            stats = {k: _rms(v) for k, v in vars(layer).items() if k in ("obs_rms", "ret_rms")}
            out["vecnormalize"] = {**stats, "returns": _tensor(layer.returns)}
        # vars(), here and below: a VecEnvWrapper's attribute lookup falls through to the env it wraps.
        if vars(layer).get("_x") is not None:  # VictimInTheLoop: the current x
            out["x"] = _tensor(layer._x)
        if isinstance(layer, DummyVecEnv):
            out["envs"] = [_gym_env_state(e) for e in layer.envs]
    if "envs" not in out:
        raise TypeError("checkpoints need SB3's DummyVecEnv at the bottom of the env chain")
    return out


def _set_venv_state(venv: VecEnv, state: dict) -> None:
    for layer in _wrappers(venv):
        if isinstance(layer, VecNormalize):
            s = state["vecnormalize"]
            for name in ("obs_rms", "ret_rms"):
                if name in s:
                    _set_rms(vars(layer)[name], s[name])
            layer.returns = s["returns"].numpy()
        if "_x" in vars(layer) and "x" in state:
            layer._x = state["x"].numpy()
        if isinstance(layer, DummyVecEnv):
            for env, s in zip(layer.envs, state["envs"], strict=True):
                _set_gym_env_state(env, s)
            # The seeds given at construction apply to the first reset only, which happened before
            # the checkpoint; later resets draw from each env's own generator, restored above.
            layer._reset_seeds()
            layer._reset_options()


def _rng_state() -> dict:
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {"kind": kind, "keys": _tensor(keys), "pos": pos, "has_gauss": has_gauss, "cached": cached},
        "python": repr(random.getstate()),
    }


def _set_rng_state(state: dict) -> None:
    import ast

    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy(), n["pos"], n["has_gauss"], n["cached"]))
    random.setstate(ast.literal_eval(state["python"]))


def _model_state(model: PPO) -> dict:
    return {
        "policy": model.policy.state_dict(),
        "optimizer": model.policy.optimizer.state_dict(),
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(model._n_updates),
        "episode_num": int(model._episode_num),
        "last_obs": _tensor(model._last_obs),
        "last_episode_starts": _tensor(model._last_episode_starts),
        "ep_info_buffer": [dict(e) for e in (model.ep_info_buffer or [])],
        "ep_success_buffer": list(model.ep_success_buffer or []),
    }


def _set_model_state(model: PPO, state: dict) -> None:
    model.policy.load_state_dict(state["policy"])
    model.policy.optimizer.load_state_dict(state["optimizer"])
    model.num_timesteps = state["num_timesteps"]
    model._n_updates = state["n_updates"]
    model._episode_num = state["episode_num"]
    model._last_obs = state["last_obs"].numpy()
    model._last_episode_starts = state["last_episode_starts"].numpy()
    model.ep_info_buffer = deque(state["ep_info_buffer"], maxlen=model._stats_window_size)
    model.ep_success_buffer = deque(state["ep_success_buffer"], maxlen=model._stats_window_size)


def fingerprint(model: PPO, what: str, timesteps: int) -> str:
    """What makes two runs the same run: hyperparameters, seed, steps, starting weights, the env."""
    h = hashlib.sha256()
    hyper = {
        k: getattr(model, k)
        for k in ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "ent_coef", "vf_coef", "seed")
    }
    hyper |= {"lr0": model.lr_schedule(1.0), "lr_half": model.lr_schedule(0.5), "clip": model.clip_range(1.0)}
    hyper |= {"max_grad_norm": model.max_grad_norm, "n_envs": model.n_envs, "policy": repr(model.policy)}
    h.update(json.dumps({"what": what, "timesteps": int(timesteps), **hyper}, sort_keys=True).encode())
    for name, t in model.policy.state_dict().items():
        h.update(name.encode())
        h.update(t.detach().cpu().numpy().tobytes())
    for layer in _wrappers(model.get_env()):
        own = vars(layer)
        victim = own.get("victim")
        if victim is not None:
            h.update(str(getattr(victim, "fingerprint", None)).encode())
            for p in victim.actor.parameters() if hasattr(victim, "actor") else []:
                h.update(p.detach().cpu().numpy().tobytes())
        for attr in ("epsilon", "attack_cost", "show_delta", "penalty"):
            if attr in own:
                h.update(f"{type(layer).__name__}.{attr}={own[attr]}".encode())
        adversary = own.get("adversary")
        if adversary is not None:
            h.update(str(getattr(adversary, "sha256", None)).encode())
        if isinstance(layer, DummyVecEnv):  # the task and how it was made (adversary.env_kwargs)
            h.update(repr(layer.envs[0].unwrapped.spec).encode())
    return h.hexdigest()


# --- saving and resuming -------------------------------------------------------------------------


class Checkpointer(BaseCallback):
    """Saves the training's state to ``path`` every ``every`` env steps, at the start of a rollout.

    Args:
        path: the checkpoint file.
        every: env steps between checkpoints (rounded up to whole rollouts).
        key: the run's :func:`fingerprint`.
        selection: the :class:`~ssmdp.ppo.SelectBest` whose record and best artefact are kept with it.
        artefacts: the files ``selection`` writes when it saves a new best.
    """

    def __init__(self, path: Path, every: int, key: str, selection, artefacts: list[Path]):
        super().__init__()
        self.path, self.every, self.key = path, every, key
        self.selection, self.artefacts = selection, [Path(a) for a in artefacts]
        self._last = 0  # env step of the last checkpoint (or of the start, fresh or resumed)

    def _on_training_start(self) -> None:
        self._last = self.model.num_timesteps

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        if self.model.num_timesteps - self._last >= self.every:
            self.save(finished=False)

    def _on_training_end(self) -> None:
        self.save(finished=True)

    def save(self, finished: bool) -> None:
        self._last = self.model.num_timesteps
        state = {
            "key": self.key,
            "finished": finished,
            "model": _model_state(self.model),
            "env": _venv_state(self.model.get_env()),
            "rng": _rng_state(),
            "selection": self.selection.state(),
            "artefacts": [p.read_bytes() if p.is_file() else None for p in self.artefacts],
        }
        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic_save(self.path, lambda p: torch.save(state, p))


def load_checkpoint(path: Path, key: str) -> dict | None:
    """The checkpoint at ``path`` if it belongs to the run ``key``; None if absent, foreign or unreadable."""
    if not path.is_file():
        return None
    try:
        state = torch.load(path, weights_only=True)
    except Exception as err:  # a checkpoint is a convenience: an unreadable one means start afresh
        print(f"[checkpoint] ignoring unreadable {path}: {err}", flush=True)
        return None
    if not isinstance(state, dict) or state.get("key") != key:
        print(f"[checkpoint] {path} belongs to another run; starting afresh", flush=True)
        return None
    return state


def resume(model: PPO, state: dict, selection, artefacts: list[Path]) -> None:
    """Put ``model``, its env, the random generators, ``selection`` and the best artefact (written
    to ``artefacts``, the paths given to :class:`Checkpointer` in the same order) back as they were
    when ``state`` was saved."""
    _set_model_state(model, state["model"])
    _set_venv_state(model.get_env(), state["env"])
    _set_rng_state(state["rng"])
    selection.load_state(state["selection"])
    for path, data in zip(artefacts, state["artefacts"], strict=True):
        if data is not None:
            atomic_save(Path(path), lambda p, d=data: Path(p).write_bytes(d))
