"""Making the MuJoCo tasks: single, SB3-vectorized for training, gymnasium-vectorized for rollouts."""

from __future__ import annotations

import sys

import gymnasium as gym
import mujoco
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from ssmdp.config import TASKS

_WARNED: set[str] = set()


def _warn_once(message: str) -> None:
    """MuJoCo's warnings, each printed once per process rather than once per model compiled.

    HalfCheetah-v5's XML uses a deprecated attribute, and every env of every vector env compiles
    it again: MuJoCo's own handler would print the same line hundreds of times into a notebook
    and append it to a MUJOCO_LOG.TXT in the working directory.
    """
    if message not in _WARNED:
        _WARNED.add(message)
        print(f"MuJoCo warning (shown once): {message}", file=sys.stderr)


mujoco.set_mju_user_warning(_warn_once)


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
