"""Training the Optimal Attack h: SB3 PPO in the SA-MDP against a frozen victim, with a small scan.

A task's scan runs may start from a distilled greedy attack (``adversary.warm_start``,
:mod:`ssmdp.warm_start`) instead of from scratch; that start is then scored as a candidate too.

Each scan run keeps its best checkpoint on the ``seeds.adversary_selection`` episodes (the victim's
mean return under the attack, lower is better); the run whose best is lowest is kept. The reported
numbers are then measured on ``seeds.evaluation`` episodes, which took no part in any choice.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import pandas as pd
import torch
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from ssmdp.artefacts import policy_spec
from ssmdp.attacks import OptimalAttack, evaluate_adversary, write_adversary_manifest
from ssmdp.config import Params
from ssmdp.envs import check_task
from ssmdp.io import atomic_save
from ssmdp.layout import CURVE_FILE, MODEL_FILE
from ssmdp.mdp import SAMDP, TerminationPenalty
from ssmdp.ppo import SelectBest, build_ppo, learn, with_overrides
from ssmdp.rollout import rollout
from ssmdp.seeds import episode_seeds
from ssmdp.victim import SB3Actor, Victim
from ssmdp.warm_start import EffortPGD, distill


def attacker_env(task: str, params: Params, n_envs: int, victim: Victim) -> VecEnv:
    """The SA-MDP h trains in: the task made with ``adversary.env_kwargs``, and, if
    ``adversary.termination_penalty`` is set, the penalty on terminations."""
    s = params.adversary
    try:
        raw = make_vec_env(task, n_envs=n_envs, seed=params.seeds.train, env_kwargs=dict(s.env_kwargs[task]))
    except TypeError as err:  # gymnasium's own message for a keyword the task does not take
        raise ValueError(f"adversary.env_kwargs.{task}: {err}") from None
    env: VecEnv = SAMDP(raw, victim, params.epsilon[task])
    if s.termination_penalty[task] > 0:
        env = TerminationPenalty(env, s.termination_penalty[task])
    return env


def train_adversary(task: str, params: Params, victim_dir: str | Path, out_dir: str | Path) -> dict:
    """Train h for the victim in ``victim_dir``; write ``model.zip``, ``manifest.json``,
    ``metrics.json`` and ``curve.csv`` (every scan run's selection curve) to ``out_dir``. Returns the
    metrics."""
    check_task(task)
    torch.set_num_threads(params.torch_threads)
    s = params.adversary
    eps = params.epsilon[task]
    victim = Victim.load(victim_dir, task)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    selection_seeds = episode_seeds(params.seeds.adversary_selection, s.selection_episodes)

    def attack_of(model) -> OptimalAttack:
        return OptimalAttack(SB3Actor(model.policy), eps, victim.obs_dim)

    def evaluate(model) -> dict:
        res = rollout(victim, task, selection_seeds, adversary=attack_of(model), n_envs=params.rollout_envs)
        summary = res.summary()
        return {"score": summary["mean"], "return_mean": summary["mean"], "return_std": summary["std"]}

    runs, curves, specs = [], [], []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=out_dir, prefix=".scan-") as scratch:
        for i, (override, ppo) in enumerate(
            zip(s.scan[task], [with_overrides(s.ppo, o) for o in s.scan[task]], strict=True)
        ):
            print(f"[scan] run {i}: {override}", flush=True)
            # Rewards (−r) are normalized for PPO's sake; the observation x is already normalized.
            venv = VecNormalize(
                attacker_env(task, params, ppo.n_envs, victim),
                norm_obs=False,
                norm_reward=True,
                gamma=ppo.gamma,
            )
            model = build_ppo(ppo, venv, seed=params.seeds.train)
            run_t0 = time.perf_counter()
            warm = s.warm_start[task]
            if warm:
                teacher = EffortPGD(victim, eps, s.distill.pgd_steps, seed=params.seeds.train)
                distilled = distill(
                    model, victim, task, teacher, s.distill, params.seeds.distill, params.rollout_envs
                )
            run_path = Path(scratch) / f"run{i}.zip"
            # A distilled start is a candidate too: PPO's first updates can make it worse.
            select = SelectBest(s.eval_every, evaluate, lambda m, p=run_path: m.save(p), include_start=warm)
            learn(model, s.timesteps[task], select, f"adversary@{task} run {i}", artefacts=[run_path])
            venv.close()
            specs.append(policy_spec(model.policy))  # a scan run may override the architecture
            runs.append(
                {
                    "run": i,
                    **override,
                    "best_selection_return": select.selection.best_score,
                    "best_timesteps": select.selection.best_step,
                    "timesteps": int(model.num_timesteps),
                    "wall_seconds": time.perf_counter() - run_t0,
                    **({"distill": distilled} if warm else {}),
                }
            )
            curves.append(pd.DataFrame(select.selection.curve).assign(run=i))
        kept = min(runs, key=lambda r: r["best_selection_return"])["run"]
        atomic_save(out_dir / MODEL_FILE, lambda p: shutil.copyfile(Path(scratch) / f"run{kept}.zip", p))
        write_adversary_manifest(out_dir, task, victim, eps, specs[kept])
    wall = time.perf_counter() - t0
    curve = pd.concat(curves, ignore_index=True)
    atomic_save(out_dir / CURVE_FILE, lambda p: curve.to_csv(p, index=False))

    record = {
        "scan": runs,
        "kept_run": kept,
        "timesteps": sum(r["timesteps"] for r in runs),
        "wall_seconds": wall,
    }
    return evaluate_adversary(task, params, victim, out_dir, record)
