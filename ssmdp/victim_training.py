"""Training a victim: SB3 PPO with VecNormalize (observations and rewards, clip 10) on a task."""

from __future__ import annotations

import time
from pathlib import Path

import torch
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from ssmdp.config import Params
from ssmdp.envs import check_task
from ssmdp.io import atomic_save, write_json
from ssmdp.layout import CURVE_FILE, MANIFEST_FILE, METRICS_FILE, MODEL_FILE, NORMALIZER_FILE
from ssmdp.ppo import SelectBest, build_ppo, learn, with_overrides
from ssmdp.rollout import rollout
from ssmdp.seeds import episode_seeds
from ssmdp.victim import Victim, save_victim


def train_victim(task: str, params: Params, out_dir: str | Path, progress_bar: bool = False) -> dict:
    """Train the victim of ``task`` and write ``model.zip``, ``normalizer.npz``, ``manifest.json``,
    ``metrics.json`` and ``curve.csv`` to ``out_dir``. Returns the metrics."""
    import pandas as pd

    check_task(task)
    torch.set_num_threads(params.torch_threads)
    s = params.victim
    ppo = with_overrides(s.ppo, s.overrides[task])
    timesteps = s.timesteps[task]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    seed = params.seeds.train

    venv = VecNormalize(
        make_vec_env(task, n_envs=ppo.n_envs, seed=seed),
        norm_obs=True,
        norm_reward=True,
        clip_obs=s.clip_obs,
        clip_reward=s.clip_obs,
        gamma=ppo.gamma,
    )
    model = build_ppo(ppo, venv, seed=seed)
    selection_seeds = episode_seeds(params.seeds.victim_selection, s.selection_episodes)

    def snapshot(m) -> Victim:
        return Victim.from_sb3(m, venv.obs_rms, venv.clip_obs, venv.epsilon)

    def evaluate(m) -> dict:
        res = rollout(snapshot(m), task, selection_seeds, n_envs=params.rollout_envs).summary()
        return {"score": -res["mean"], "return_mean": res["mean"], "return_std": res["std"]}

    def save(m) -> None:
        # The statistics *as they are* for this checkpoint; the manifest, written last, pairs them.
        rms = venv.obs_rms
        save_victim(out_dir, task, m, rms.mean, rms.var, venv.clip_obs, venv.epsilon)

    select = SelectBest(s.eval_every, evaluate, save)
    t0 = time.perf_counter()
    best = [out_dir / name for name in (MODEL_FILE, NORMALIZER_FILE, MANIFEST_FILE)]
    learn(model, timesteps, select, f"victim@{task}", artefacts=best, progress_bar=progress_bar)
    wall = time.perf_counter() - t0
    venv.close()

    curve = pd.DataFrame(select.selection.curve)
    atomic_save(out_dir / CURVE_FILE, lambda p: curve.to_csv(p, index=False))

    victim = Victim.load(out_dir, task)
    final = rollout(
        victim, task, episode_seeds(params.seeds.evaluation, s.final_episodes), n_envs=params.rollout_envs
    )
    metrics = {
        "task": task,
        "return_mean": final.summary()["mean"],
        "return_std": final.summary()["std"],
        "episodes": s.final_episodes,
        "episode_seeds": "seeds.evaluation",
        "best_timesteps": select.selection.best_step,
        "best_selection_return": -select.selection.best_score,
        "timesteps": int(model.num_timesteps),
        "wall_seconds": wall,
        "env_steps_per_second": model.num_timesteps / wall,
    }
    write_json(out_dir / METRICS_FILE, metrics)
    return metrics
