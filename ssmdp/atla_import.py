"""Zhang et al.'s released victim and Optimal Attack, written as this project's own artefacts.

A task whose ``source`` in params.yaml is ``{atla: <attack-ppo-*.model>}`` gets its victim and
adversary stages from that file instead of training: the victim embedded in it (the one its
adversary was trained against) becomes an SB3 PPO ``model.zip`` + ``normalizer.npz`` pair, the
adversary an SB3 PPO over the SA-MDP, each directory with its ``manifest.json``
(:mod:`ssmdp.artefacts`). Every later stage then loads them as it loads its own, so Robust Sarsa,
the β search, the gate and the evaluation run on them unchanged.

The translation is exact up to float rounding, and checked: before anything is written, the SB3
copies must act like :mod:`ssmdp.atla`'s reading of the file on a batch of observations.

* Policy: their ``affine_layers`` (tanh) and ``final_mean`` are SB3's ``mlp_extractor.policy_net``
  and ``action_net``; ``log_stdev`` is ``log_std``. The value head is left at its initialisation:
  no stage uses it.
* Normalizer: theirs is ``(o − μ) / (σ + 1e-8)``, the project's (VecNormalize's)
  ``(o − μ) / sqrt(var + epsilon)``; so ``var = (σ + 1e-8)²`` and ``epsilon = 0``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from ssmdp.artefacts import ACTIVATIONS
from ssmdp.atla import AtlaMLP, load_atla_attack
from ssmdp.attacks import OptimalAttack, evaluate_adversary, write_adversary_manifest
from ssmdp.config import AtlaSource, Params
from ssmdp.envs import check_task, make_env
from ssmdp.io import atomic_save, write_json
from ssmdp.layout import CURVE_FILE, METRICS_FILE
from ssmdp.mdp import SAMDP
from ssmdp.rollout import rollout
from ssmdp.seeds import episode_seeds
from ssmdp.victim import MODEL_FILE, CheckpointError, ObsNormalizer, SB3Actor, Victim, save_victim

#: The largest difference in action (or perturbation) allowed between the SB3 copy and the original.
TOLERANCE = 1e-5


def _sb3_copy(network: AtlaMLP, env: VecEnv) -> PPO:
    """An SB3 PPO over ``env`` whose actor is ``network``: same layers, same weights."""
    hidden = [layer.out_features for layer in network.affine_layers]
    model = PPO(
        "MlpPolicy",
        env,
        policy_kwargs=dict(
            net_arch=dict(pi=hidden, vf=hidden), activation_fn=ACTIVATIONS["tanh"], log_std_init=0.0
        ),
        device="cpu",
        seed=0,
    )
    sb3_linears = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for ours, theirs in zip(sb3_linears, network.affine_layers, strict=True):
            ours.weight.copy_(theirs.weight)
            ours.bias.copy_(theirs.bias)
        model.policy.action_net.weight.copy_(network.final_mean.weight)
        model.policy.action_net.bias.copy_(network.final_mean.bias)
        model.policy.log_std.copy_(network.log_stdev)
    return model


def _probe_observations(victim: Victim, n: int = 512, seed: int = 0) -> np.ndarray:
    """Raw observations around the normalizer's mean, 3 σ spread (some beyond the clip of x)."""
    rng = np.random.default_rng(seed)
    z = rng.normal(scale=3.0, size=(n, victim.obs_dim))
    return (victim.normalizer.mean + z * victim.normalizer.scale).astype(np.float32)


def _max_diff(a: np.ndarray, b: np.ndarray, what: str, path: Path) -> float:
    diff = float(np.max(np.abs(a - b)))
    if not diff <= TOLERANCE:
        raise CheckpointError(f"{path}: the SB3 copy of the {what} differs from the original by {diff:g}")
    return diff


def _selection_curve(score: float, summary: dict, wall: float, **extra) -> pd.DataFrame:
    """The one-point "training curve" of an imported model: its selection score, at 0 steps."""
    return pd.DataFrame(
        [
            {
                "timesteps": 0,
                "score": score,
                "return_mean": summary["mean"],
                "return_std": summary["std"],
                "wall_seconds": wall,
                **extra,
            }
        ]
    )


def import_victim(task: str, params: Params, source: AtlaSource, out_dir: str | Path) -> dict:
    """Write the victim embedded in ``source``'s attack file as ``model.zip`` + ``normalizer.npz`` +
    ``manifest.json``, with ``metrics.json`` and ``curve.csv`` as
    :func:`~ssmdp.victim_training.train_victim` does."""
    check_task(task)
    torch.set_num_threads(params.torch_threads)
    t0 = time.perf_counter()
    path = Path(source.atla)
    victim, _ = load_atla_attack(path, task, params.epsilon[task])
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    model = _sb3_copy(victim.actor, DummyVecEnv([lambda: make_env(task)]))
    mean, var, clip = (
        victim.normalizer.mean.copy(),
        np.square(victim.normalizer.scale),
        victim.normalizer.clip,
    )
    space = model.action_space
    copy = Victim(
        ObsNormalizer.from_stats(mean, var, clip, 0.0), SB3Actor(model.policy), space.low, space.high
    )
    obs = _probe_observations(victim)
    x = victim.normalize(obs)
    x_diff = _max_diff(copy.normalize(obs), x, "normalizer", path)
    a_diff = _max_diff(copy.act(x), victim.act(x), "policy", path)
    save_victim(out_dir, task, model, mean, var, clip, 0.0)

    victim = Victim.load(out_dir, task)  # from now on, exactly what the later stages load
    s, n = params.victim, params.rollout_envs
    selection = rollout(
        victim, task, episode_seeds(params.seeds.victim_selection, s.selection_episodes), n_envs=n
    )
    final = rollout(victim, task, episode_seeds(params.seeds.evaluation, s.final_episodes), n_envs=n)
    wall = time.perf_counter() - t0
    sel = selection.summary()
    curve = _selection_curve(-sel["mean"], sel, wall)
    atomic_save(out_dir / CURVE_FILE, lambda p: curve.to_csv(p, index=False))
    metrics = {
        "task": task,
        "source": f"atla: {path.name} (the victim embedded in it)",
        "return_mean": final.summary()["mean"],
        "return_std": final.summary()["std"],
        "episodes": s.final_episodes,
        "episode_seeds": "seeds.evaluation",
        "best_timesteps": 0,
        "best_selection_return": sel["mean"],
        "timesteps": 0,
        "wall_seconds": wall,
        "conversion_max_abs_diff": {"x": x_diff, "action": a_diff},
    }
    write_json(out_dir / METRICS_FILE, metrics)
    return metrics


def import_adversary(
    task: str, params: Params, source: AtlaSource, victim_dir: str | Path, out_dir: str | Path
) -> dict:
    """Write the adversary of ``source``'s attack file as ``model.zip`` (SB3 PPO over the SA-MDP of
    the victim in ``victim_dir``) + ``manifest.json``, with ``metrics.json`` and ``curve.csv`` as
    :func:`~ssmdp.adversary_training.train_adversary` does.

    Raises:
        CheckpointError: also if ``victim_dir`` does not hold the victim embedded in that file (the
            adversary was trained against that one; run the victim stage with the same source).
    """
    check_task(task)
    torch.set_num_threads(params.torch_threads)
    t0 = time.perf_counter()
    path = Path(source.atla)
    eps = params.epsilon[task]
    embedded, attack = load_atla_attack(path, task, eps)
    victim = Victim.load(victim_dir, task)
    obs = _probe_observations(embedded)
    x = embedded.normalize(obs)
    try:
        _max_diff(victim.normalize(obs), x, "victim's normalizer", path)
        _max_diff(victim.act(x), embedded.act(x), "victim", path)
    except CheckpointError:
        raise CheckpointError(
            f"{victim_dir} does not hold the victim embedded in {path}, which its adversary was "
            "trained against: run the victim stage with the same source"
        ) from None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    model = _sb3_copy(attack.actor, SAMDP(make_vec_env(task, n_envs=1), victim, eps))
    copy = OptimalAttack(SB3Actor(model.policy), eps, victim.obs_dim)
    delta_diff = _max_diff(copy.perturb(x), attack.perturb(x), "adversary", path)
    atomic_save(out_dir / MODEL_FILE, model.save)
    write_adversary_manifest(out_dir, task, victim, eps, model.policy)

    s = params.adversary
    sel_seeds = episode_seeds(params.seeds.adversary_selection, s.selection_episodes)
    sel = rollout(victim, task, sel_seeds, adversary=copy, n_envs=params.rollout_envs).summary()
    wall = time.perf_counter() - t0
    curve = _selection_curve(sel["mean"], sel, wall, run=0)
    atomic_save(out_dir / CURVE_FILE, lambda p: curve.to_csv(p, index=False))
    source_name = f"atla: {path.name}"
    run = {
        "run": 0,
        "source": source_name,
        "best_selection_return": sel["mean"],
        "best_timesteps": 0,
        "timesteps": 0,
        "wall_seconds": wall,
    }
    record = {
        "source": source_name,
        "scan": [run],
        "kept_run": 0,
        "timesteps": 0,
        "wall_seconds": wall,
        "conversion_max_abs_diff": {"delta": delta_diff},
    }
    return evaluate_adversary(task, params, victim, out_dir, record)
