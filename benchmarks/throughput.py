"""Sections 1-4, the throughput figures: raw stepping, the evaluation loop against it, one evaluation
on 2 processes against 1, and the pipeline's PPO against SB3's default."""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import time

import numpy as np
from common import attack, eval_seeds, interleaved, log, median, paper_params, timed_rollout
from settings import ONE_TASK, POOL_TIMEOUT_S, Sizes

# ------------------------------------------------------------------------------------ 1. raw stepping


def raw_vector_env_rate(task: str, n: int, steps: int) -> float:
    """Env steps/s of ``make_rollout_envs(task, n)`` with random actions; done envs are reset as the
    rollout loop resets them (autoreset off: a done env must be reset before its next step)."""
    from ssmdp.envs import make_rollout_envs

    envs = make_rollout_envs(task, n)
    space = envs.single_action_space
    actions = np.random.default_rng(0).uniform(space.low, space.high, size=(steps, n, space.shape[0]))
    actions = actions.astype(np.float32)
    envs.reset(seed=list(range(n)))
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = envs.step(a)
        done = terminated | truncated
        if done.any():
            envs.reset(seed=[0] * n, options={"reset_mask": done})
    dt = time.perf_counter() - t0
    envs.close()
    return steps * n / dt


def mj_step_rate(task: str, steps: int) -> tuple[float, int]:
    """``mujoco.mj_step`` calls/s on the task's model and data, and the task's frame skip."""
    import mujoco

    from ssmdp.envs import make_env

    env = make_env(task)
    env.reset(seed=0)
    model, data = env.unwrapped.model, env.unwrapped.data
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    dt = time.perf_counter() - t0
    frame_skip = int(env.unwrapped.frame_skip)
    env.close()
    return steps / dt, frame_skip


def measure_raw(s: Sizes) -> dict:
    out = {}
    for task in s.tasks:
        rates: dict[str, list[float]] = {"vector_env": [], "mj_step": []}
        frame_skip = 1
        for _, case in interleaved(list(rates), s.repeats):
            if case == "vector_env":
                rates[case].append(raw_vector_env_rate(task, s.episodes, s.raw_steps))
            else:
                rate, frame_skip = mj_step_rate(task, s.mj_steps)
                rates[case].append(rate)
        out[task] = {
            "n_envs": s.episodes,
            "vector_env_steps_per_s": median(rates["vector_env"]),
            "mj_step_per_s": median(rates["mj_step"]),
            "frame_skip": frame_skip,
            "mj_step_as_env_steps_per_s": median(rates["mj_step"]) / frame_skip,
        }
        log(f"raw {task}: {out[task]['vector_env_steps_per_s']:,.0f} env steps/s (vector env)")
    return out


# ---------------------------------------------------------------------------- 2. evaluation vs raw


def measure_eval_vs_raw(s: Sizes) -> dict:
    """Per task: clean and attacked evaluation of ``s.episodes`` episodes (one slot each) against raw
    stepping of the same vector env. A slot whose episode ended is no longer stepped, but the policies
    still run on the whole batch until the longest episode ends: ``slot_use`` = Σ lengths / (slots ×
    longest) is the share of the batched inference that counts."""
    from ssmdp.envs import make_rollout_envs

    out = {}
    seeds = eval_seeds(s.episodes)
    for task in s.tasks:
        attack(task)  # loaded outside the timing
        walls: dict[str, list[float]] = {"clean": [], "attacked": [], "make_envs": []}
        raw_rates, results = [], {}
        for _, case in interleaved(["raw", "clean", "attacked"], s.repeats):
            if case == "raw":
                raw_rates.append(raw_vector_env_rate(task, s.episodes, s.raw_steps))
                t0 = time.perf_counter()
                make_rollout_envs(task, s.episodes).close()
                walls["make_envs"].append(time.perf_counter() - t0)
            else:
                wall, res = timed_rollout(task, seeds, attacked=case == "attacked")
                walls[case].append(wall)
                results[case] = res
        raw = median(raw_rates)
        row = {"n_envs": s.episodes, "episodes": s.episodes, "raw_env_steps_per_s": raw}
        for case in ("clean", "attacked"):
            res, wall = results[case], median(walls[case])
            steps, longest = int(res.lengths.sum()), int(res.lengths.max())
            row[case] = {
                "wall_s": wall,
                "env_steps": steps,
                "mean_length": steps / len(res.lengths),
                "env_steps_per_s": steps / wall,
                "ratio": steps / wall / raw,
                "slot_use": steps / (len(res.lengths) * longest),
            }
        row["make_rollout_envs_s"] = median(walls["make_envs"])
        out[task] = row
        log(f"eval_vs_raw {task}: clean {row['clean']['ratio']:.2f}, attacked {row['attacked']['ratio']:.2f}")
    return out


# ------------------------------------------------------------------------------ 3. two cores vs one


def _worker_init() -> None:
    import torch

    torch.set_num_threads(1)


def _worker_rollout(task: str, seeds: list[int]) -> tuple[list[float], list[int]]:
    _, res = timed_rollout(task, seeds, attacked=True)
    return res.returns.tolist(), res.lengths.tolist()


def split_evaluation(pool, task: str, seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """One evaluation as 2 processes, each running ``rollout`` on half of the seeds."""
    half = len(seeds) // 2
    futures = [pool.submit(_worker_rollout, task, part) for part in (seeds[:half], seeds[half:])]
    parts = [f.result(timeout=POOL_TIMEOUT_S) for f in futures]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def measure_2core(s: Sizes) -> dict:
    """Attacked evaluation of ``s.episodes`` episodes: 1 process (this one) against 2 worker processes
    (forked, torch threads 1). A pool starts its workers at the first submit, so each task's first
    split run is untimed (workers started, artefacts loaded); ``cold_s`` records that first run of
    the first task (forking the workers included). The 2-process returns are also checked against
    the same two halves run in this process (same batch layout: they must be identical)."""
    seeds = eval_seeds(s.episodes)
    half = len(seeds) // 2
    out = {}
    # fork: the workers inherit this process's imports and loaded artefacts, as a stage could.
    ctx = multiprocessing.get_context("fork")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=ctx, initializer=_worker_init) as pool:
        for i, task in enumerate(s.tasks):
            t0 = time.perf_counter()
            split_evaluation(pool, task, seeds)  # warm-up: both workers load the task's artefacts
            if i == 0:
                out["cold_s"] = {"task": task, "wall_2_processes_incl_start_s": time.perf_counter() - t0}
            walls: dict[str, list[float]] = {"1 process": [], "2 processes": []}
            for _, case in interleaved(list(walls), s.repeats):
                t0 = time.perf_counter()
                if case == "1 process":
                    _, one = timed_rollout(task, seeds, attacked=True)
                else:
                    two_returns, two_lengths = split_evaluation(pool, task, seeds)
                walls[case].append(time.perf_counter() - t0)
            halves = np.concatenate(
                [timed_rollout(task, part, attacked=True)[1].returns for part in (seeds[:half], seeds[half:])]
            )
            diff = np.abs(one.returns - two_returns)
            out[task] = {
                "episodes": s.episodes,
                "wall_1_process_s": median(walls["1 process"]),
                "wall_2_processes_s": median(walls["2 processes"]),
                "ratio": median(walls["1 process"]) / median(walls["2 processes"]),
                "identical_to_halves_in_1_process": int((halves == two_returns).sum()),
                "same_lengths": int((one.lengths == two_lengths).sum()),
                "returns_within_1e-6": int(np.isclose(one.returns, two_returns, rtol=1e-6, atol=1e-6).sum()),
                "max_abs_return_diff": float(diff.max()),
                "mean_return_1_process": float(one.returns.mean()),
                "mean_return_2_processes": float(two_returns.mean()),
            }
            log(f"eval_2core_vs_1core {task}: {out[task]['ratio']:.2f}")
    return out


# --------------------------------------------------------------------------- 4. training throughput


def victim_ppo(task: str):
    """The victim PPO settings of ``task`` (``victim.ppo`` with the task's overrides)."""
    from ssmdp.ppo import with_overrides

    v = paper_params().victim
    return with_overrides(v.ppo, v.overrides.get(task, {}))


def ppo_rate(kind: str, task: str, steps: int, seed: int = 0) -> float:
    """Env steps/s of ``model.learn(steps)``: the pipeline's victim PPO (``build_ppo`` on a
    VecNormalize'd ``make_vec_env``, as ``train_victim`` builds it) or SB3's default PPO."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import VecNormalize

    from ssmdp.ppo import build_ppo

    p = paper_params()
    if kind == "pipeline":
        ppo = victim_ppo(task)
        env = VecNormalize(
            make_vec_env(task, n_envs=ppo.n_envs, seed=seed),
            norm_obs=True,
            norm_reward=True,
            clip_obs=p.victim.clip_obs,
            clip_reward=p.victim.clip_obs,
            gamma=ppo.gamma,
        )
        model = build_ppo(ppo, env, seed=seed)
    else:
        env = make_vec_env(task, n_envs=1, seed=seed)
        model = PPO("MlpPolicy", env, device="cpu", seed=seed)
        model.set_logger(Logger(folder=None, output_formats=[]))  # else SB3 makes /tmp/SB3-<time>/
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    rate = model.num_timesteps / (time.perf_counter() - t0)
    env.close()
    return rate


def measure_train(s: Sizes) -> dict:
    rates: dict[str, list[float]] = {"pipeline": [], "sb3_default": []}
    for _, case in interleaved(list(rates), s.repeats):
        rates[case].append(ppo_rate(case, ONE_TASK, s.train_steps))
    ppo = victim_ppo(ONE_TASK)
    out = {
        "task": ONE_TASK,
        "steps": s.train_steps,
        "pipeline": {
            "settings": f"n_envs {ppo.n_envs}, n_steps {ppo.n_steps}, batch {ppo.batch_size}, "
            f"epochs {ppo.n_epochs}, net {ppo.net_arch}",
            "env_steps_per_s": median(rates["pipeline"]),
        },
        "sb3_default": {
            "settings": "n_envs 1, n_steps 2048, batch 64, epochs 10, net [64, 64]",
            "env_steps_per_s": median(rates["sb3_default"]),
        },
        "ratio": median(rates["pipeline"]) / median(rates["sb3_default"]),
        "note": "throughput only: returns are not compared (that needs full training runs)",
    }
    log(f"train_vs_sb3_default: {out['ratio']:.2f}")
    return out
