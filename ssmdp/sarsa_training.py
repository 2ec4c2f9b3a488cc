"""The ``sarsa`` stage: fit Robust Sarsa Q′ on the victim's clean transitions and check it."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ssmdp.config import Params, episode_seeds
from ssmdp.io import write_json
from ssmdp.sarsa import (
    collect_transitions,
    fit_robust_sarsa,
    q_comparison,
    quality_of,
    save_q,
)
from ssmdp.victim import Victim

Q_FILE = "q.pt"


@dataclass(frozen=True)
class SarsaResult:
    metrics: dict
    history: list[dict]
    # The held-out states the quality is measured on (sarsa.q_comparison): their measured
    # discounted return-to-go and Q′(x, π(x)) there.
    heldout_returns: np.ndarray
    heldout_q: np.ndarray


def train_sarsa(task: str, params: Params, victim_dir: str | Path, out_dir: str | Path) -> SarsaResult:
    """Fit Q′ on ``sarsa.train_episodes`` episodes of ``seeds.sarsa`` and measure it on the
    ``sarsa.heldout_episodes`` after them; write ``q.pt`` and ``metrics.json`` to ``out_dir``."""
    torch.set_num_threads(params.torch_threads)
    s = params.sarsa
    victim = Victim.load(victim_dir, task)
    seeds = episode_seeds(params.seeds.sarsa, s.train_episodes + s.heldout_episodes)
    t0 = time.perf_counter()
    train = collect_transitions(victim, task, seeds[: s.train_episodes], params.rollout_envs)
    heldout = collect_transitions(victim, task, seeds[s.train_episodes :], params.rollout_envs)
    collect_seconds = time.perf_counter() - t0
    t0 = time.perf_counter()
    q, history = fit_robust_sarsa(train, s, seed=params.seeds.train, progress=True)
    fit_seconds = time.perf_counter() - t0
    heldout_q, heldout_returns, horizon = q_comparison(q, heldout, s.gamma)
    quality = quality_of(heldout_q, heldout_returns, horizon)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    save_q(q, out_dir / Q_FILE)
    metrics = {
        "task": task,
        "train_transitions": len(train),
        "heldout_transitions": len(heldout),
        "quality": quality,
        "final_td_loss": history[-1]["td_loss"],
        "final_robust_loss": history[-1]["robust_loss"],
        "collect_seconds": collect_seconds,
        "fit_seconds": fit_seconds,
    }
    write_json(out_dir / "metrics.json", metrics)
    return SarsaResult(metrics, history, heldout_returns, heldout_q)
