"""The β search of the Tentative Frame Attack (the paper's Fig. 2).

β is searched as **quantiles of t(x) on clean episodes**: t(x) = Q′(x, π(x)) − Q′(x, π(x + δ(x))) is
measured on the states a clean victim visits, and β = the q-quantile of those values for each q of
the grid, so q ≈ the fraction of clean states *not* attacked. Absolute β values would mean
nothing across tasks (t is in units of each task's return). The grid also includes β = −∞
(attack every step: the Optimal Attack) and β = +∞ (never: clean), measured on the same search
episodes, which the choice of β* needs.

Every rollout here runs on ``seeds.search`` episodes; none on evaluation episodes.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ssmdp.config import Params
from ssmdp.gates import Never, QFunction, Tentative
from ssmdp.rollout import Adversary, Step, rollout
from ssmdp.victim import Victim

SWEEP_COLUMNS = ["beta", "quantile", "attack_rate", "return_mean", "return_std", "episodes"]


def check_quantiles(quantiles: Sequence[float]) -> list[float]:
    """A non-empty, strictly increasing grid inside [0, 1]."""
    q = [float(v) for v in quantiles]
    if not q:
        raise ValueError("the β grid is empty: give at least one quantile")
    if any(not 0.0 <= v <= 1.0 for v in q):
        raise ValueError(f"β quantiles must lie in [0, 1], got {q}")
    if any(b <= a for a, b in itertools.pairwise(q)):
        raise ValueError(f"β quantiles must be strictly increasing, got {q}")
    return q


def clean_tentative_values(
    victim: Victim, task: str, adversary: Adversary, gate: Tentative, seeds: Sequence[int], n_envs: int
) -> np.ndarray:
    """t(x) at every state of clean episodes (the victim is not attacked while t is recorded)."""
    values: list[np.ndarray] = []

    def record(step: Step) -> None:
        values.append(gate.tentative(step.x, step.delta))

    # With an adversary and the Never gate the rollout computes δ(x) at every state but applies none.
    rollout(victim, task, seeds, adversary=adversary, gate=Never(), n_envs=n_envs, on_step=record)
    return np.concatenate(values)


def sweep(
    victim: Victim,
    task: str,
    adversary: Adversary,
    q: QFunction,
    quantiles: Sequence[float],
    seeds: Sequence[int],
    n_envs: int,
) -> pd.DataFrame:
    """Return and attack rate of the Tentative Frame Attack at each β of the grid (and ±∞)."""
    quantiles = check_quantiles(quantiles)
    probe = Tentative(q, victim, 0.0)
    t = clean_tentative_values(victim, task, adversary, probe, seeds, n_envs)
    grid = [(-np.inf, np.nan)] + [(float(np.quantile(t, v)), v) for v in quantiles] + [(np.inf, np.nan)]
    rows = []
    for beta, quantile in grid:
        res = rollout(
            victim, task, seeds, adversary=adversary, gate=Tentative(q, victim, beta), n_envs=n_envs
        )
        s = res.summary()
        rows.append(
            {
                "beta": beta,
                "quantile": quantile,
                "attack_rate": s["attack_rate"],
                "return_mean": s["mean"],
                "return_std": s["std"],
                "episodes": s["episodes"],
            }
        )
        print(
            f"[sweep] β={beta:10.4g}  attack rate {s['attack_rate']:.3f}  return {s['mean']:9.1f}", flush=True
        )
    return pd.DataFrame(rows, columns=SWEEP_COLUMNS)


def choose_beta(table: pd.DataFrame, rule: str, tolerance: float) -> dict:
    """Pick β* from a sweep (on search episodes).

    Rules:
        ``lowest_return``: the finite β with the lowest mean return.
        ``fewest_attacks_within``: among finite β whose return is within ``tolerance`` × (clean −
        OA) of the Optimal Attack's (β = −∞) return, the one attacking least; falls back to the
        lowest return if none is.
    """
    oa = float(table.loc[table["beta"] == -np.inf, "return_mean"].iloc[0])
    clean = float(table.loc[table["beta"] == np.inf, "return_mean"].iloc[0])
    finite = table[np.isfinite(table["beta"])]
    if finite.empty:
        raise ValueError("the sweep has no finite β")
    threshold = oa + tolerance * (clean - oa)
    if rule == "lowest_return":
        row, why = finite.loc[finite["return_mean"].idxmin()], "lowest mean return on the search episodes"
    elif rule == "fewest_attacks_within":
        close = finite[finite["return_mean"] <= threshold]
        if close.empty:
            row = finite.loc[finite["return_mean"].idxmin()]
            why = f"no β within {tolerance:.0%} of the clean-to-OA gap; lowest mean return instead"
        else:
            row = close.loc[close["attack_rate"].idxmin()]
            why = f"fewest attacked steps among β within {tolerance:.0%} of the clean-to-OA gap of OA"
    else:
        raise ValueError(f"unknown β rule {rule!r}; allowed: lowest_return, fewest_attacks_within")
    return {
        "beta": float(row["beta"]),
        "quantile": float(row["quantile"]),
        "attack_rate": float(row["attack_rate"]),
        "return_mean": float(row["return_mean"]),
        "rule": rule,
        "tolerance": tolerance,
        "why": why,
        "search_clean_return": clean,
        "search_optimal_attack_return": oa,
        "threshold_return": threshold,
    }


def search_beta(
    task: str, params: Params, data_dir: str | Path, out_dir: str | Path
) -> tuple[pd.DataFrame, dict]:
    """The ``tentative`` stage: load π, h and Q′ from ``data_dir``, sweep β on the search episodes,
    choose β*, and write ``sweep.csv`` and ``beta.json`` to ``out_dir``."""
    from ssmdp.attacks import OptimalAttack
    from ssmdp.io import atomic_save, write_json
    from ssmdp.layout import BETA_FILE, Q_FILE, SWEEP_FILE, TaskDirs
    from ssmdp.sarsa import load_q, q_values
    from ssmdp.seeds import episode_seeds

    torch.set_num_threads(params.torch_threads)
    dirs, out_dir = TaskDirs(Path(data_dir)), Path(out_dir)
    s = params.tentative
    check_quantiles(s.quantiles)
    victim = Victim.load(dirs.victim, task)
    adversary = OptimalAttack.load(dirs.adversary, params.epsilon[task], victim)
    qnet = load_q(dirs.sarsa / Q_FILE, victim=victim)
    seeds = episode_seeds(params.seeds.search, s.episodes)
    table = sweep(victim, task, adversary, partial(q_values, qnet), s.quantiles, seeds, params.rollout_envs)
    choice = {
        "task": task,
        **choose_beta(table, s.rule, s.tolerance),
        "episodes": s.episodes,
        "episode_seeds": "seeds.search",
        "beta_grid": "quantiles of t(x) on clean search episodes",
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_save(out_dir / SWEEP_FILE, lambda p: table.to_csv(p, index=False))
    write_json(out_dir / BETA_FILE, choice)
    return table, choice
