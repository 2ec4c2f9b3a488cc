"""Making the MuJoCo tasks: single, SB3-vectorized for training, gymnasium-vectorized for rollouts."""

from __future__ import annotations

import gymnasium as gym
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from ssmdp.config import TASKS


def check_task(task: str) -> str:
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; allowed: {', '.join(TASKS)}")
    return task


def make_env(task: str) -> gym.Env:
    """One environment of ``task`` (gymnasium's own v5 MuJoCo task, its default time limit)."""
    return gym.make(check_task(task))


def make_rollout_envs(task: str, n: int) -> SyncVectorEnv:
    """``n`` copies of ``task`` that the caller resets one by one (autoreset off), so every episode
    gets its own seed wherever in the batch it runs."""
    check_task(task)
    return SyncVectorEnv([lambda: make_env(task) for _ in range(n)], autoreset_mode=AutoresetMode.DISABLED)
