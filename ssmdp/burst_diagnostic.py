"""Does t(x) pick the steps where an attack makes the victim fall? Measured where the TFA decides.

At states the Tentative Frame Attack meets — those of its own episodes (at β*) and of clean ones —
two branches start from the MuJoCo state: **attack** h for ``k`` steps, or **do not**, and then both
go on as the TFA itself (attacking when t(x) > β*) up to ``H`` steps after the state. The target
of a state is "the burst branch falls within H steps and the other does not"; the diagnostic is the
ROC AUC of t(x) for that target, beside the mean return the burst costs (over the H steps) in t's
top 5 % of states against the rest.

The target is only worth ranking if it reproduces: every branch is computed twice, once with the
solver's warm start as recorded and once with it zeroed (MuJoCo's ``qacc_warmstart``), and the
Spearman correlation of the two computations' return losses says how much of the target is
chaotic divergence rather than the attack's effect. Branches ignore the episode's time limit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ssmdp.config import Params
from ssmdp.envs import make_env
from ssmdp.gates import Tentative
from ssmdp.rollout import Adversary
from ssmdp.victim import Victim

#: Fewest target states a (burst, horizon) cell needs before its AUC is reported.
MIN_POSITIVES = 20


@dataclass(frozen=True)
class SimState:
    """A MuJoCo state the TFA decided at, with what it saw there."""

    qpos: np.ndarray
    qvel: np.ndarray
    warm_start: np.ndarray
    t: float
    x: np.ndarray  # (obs_dim,) the normalized observation, and δ(x) there: for scoring it with another Q′
    delta: np.ndarray


def visited_states(
    victim: Victim, adversary: Adversary, gate: Tentative, task: str, seeds: Sequence[int], attacked: bool
) -> list[SimState]:
    """Every state of the ``seeds`` episodes, run under the TFA (``attacked``) or clean."""
    env = make_env(task)
    found: list[SimState] = []
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=int(seed))
            done = False
            while not done:
                data = env.unwrapped.data
                x = victim.normalize(obs[None])
                delta = adversary.perturb(x)
                t = float(gate.tentative(x, delta)[0])
                found.append(
                    SimState(
                        data.qpos.copy(), data.qvel.copy(), data.qacc_warmstart.copy(), t, x[0], delta[0]
                    )
                )
                g = float(t > gate.beta) if attacked else 0.0
                obs, _, terminated, truncated, _ = env.step(victim.act(x + g * delta)[0])
                done = terminated or truncated
    finally:
        env.close()
    return found


def branch(
    env, victim: Victim, adversary: Adversary, gate: Tentative, state: SimState, burst: int, horizon: int,
    zero_warm_start: bool,
) -> tuple[np.ndarray, int]:  # fmt: skip
    """The rewards of ``horizon`` steps from ``state`` — h on every one of the first ``burst`` steps
    (none if 0), then the TFA — and the step of a fall (``horizon`` if none); rewards after a fall
    are 0."""
    base = env.unwrapped
    base.set_state(state.qpos, state.qvel)
    base.data.qacc_warmstart[:] = 0.0 if zero_warm_start else state.warm_start
    obs = base._get_obs()
    rewards = np.zeros(horizon)
    for step in range(horizon):
        x = victim.normalize(obs[None])
        delta = adversary.perturb(x)
        g = 1.0 if step < burst else float(gate.decide(x, delta)[0])
        obs, reward, terminated, _, _ = base.step(victim.act(x + g * delta)[0])
        rewards[step] = reward
        if terminated:
            return rewards, step + 1
    return rewards, horizon


def auc(scores: np.ndarray, positive: np.ndarray) -> float:
    """ROC AUC of ``scores`` for the boolean ``positive`` (ties count 1/2); nan without both classes."""
    from scipy.stats import rankdata

    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if not n_pos or not n_neg:
        return float("nan")
    ranks = rankdata(scores)
    return float((ranks[positive].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def measure(
    victim: Victim,
    adversary: Adversary,
    gate: Tentative,
    task: str,
    states: list[SimState],
    bursts: Sequence[int],
    horizons: Sequence[int],
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Both branches, twice each, at every state for every burst length, up to the longest horizon.

    Returns (one row per burst and horizon: the AUC, the positives, the top-5 % and rest losses and
    the target's reproducibility; one row per state, burst and horizon: t, falls and losses)."""
    from scipy.stats import spearmanr

    longest = max(horizons)
    env = make_env(task)
    rows = []
    try:
        for i, s in enumerate(states):
            for k in bursts:
                runs = {
                    (attack, zero): branch(env, victim, adversary, gate, s, k * attack, longest, zero)
                    for attack in (True, False)
                    for zero in (False, True)
                }
                for h in horizons:
                    row = {"state": i, "t": s.t, "burst": k, "horizon": h}
                    for zero, tag in ((False, ""), (True, "_rerun")):
                        (r_a, fall_a), (r_b, fall_b) = runs[True, zero], runs[False, zero]
                        row[f"target{tag}"] = bool(fall_a < h and fall_b >= h)
                        row[f"loss{tag}"] = float(r_b[:h].sum() - r_a[:h].sum())
                    rows.append(row)
    finally:
        env.close()
    per_state = pd.DataFrame(rows)
    summary = []
    for (k, h), d in per_state.groupby(["burst", "horizon"], sort=True):
        top = d["t"] >= d["t"].quantile(0.95)
        summary.append({
            "burst": k, "horizon": h, "states": len(d), "positives": int(d["target"].sum()),
            "auc": auc(d["t"].to_numpy(), d["target"].to_numpy()),
            "loss_top5": float(d.loc[top, "loss"].mean()), "loss_rest": float(d.loc[~top, "loss"].mean()),
            "reproducibility_spearman": float(spearmanr(d["loss"], d["loss_rerun"]).statistic),
            "target_agreement": float((d["target"] == d["target_rerun"]).mean()),
        })  # fmt: skip
    return pd.DataFrame(summary), per_state


def diagnostic_states(
    victim: Victim, adversary: Adversary, gate: Tentative, task: str, seeds: Sequence[int], states: int
) -> list[SimState]:
    """``states`` states drawn uniformly from the ``seeds`` episodes, the first half run under the TFA
    ``gate``, the rest clean."""
    half = len(seeds) // 2
    found = visited_states(victim, adversary, gate, task, seeds[:half], attacked=True)
    found += visited_states(victim, adversary, gate, task, seeds[half:], attacked=False)
    rng = np.random.default_rng(seeds[0])
    return [found[i] for i in sorted(rng.choice(len(found), size=min(states, len(found)), replace=False))]


def burst_diagnostic_task(
    task: str, params: Params, data_dir: str | Path, out_dir: str | Path
) -> pd.DataFrame:
    """The ``burst_diagnostic`` stage: states of ``episodes`` `seeds.sarsa_diagnostic` episodes (the
    first half under the TFA at β*, the rest clean), ``states`` of them drawn uniformly, measured;
    writes ``summary.csv`` and ``states.csv`` to ``out_dir``."""
    from functools import partial

    import torch

    from ssmdp.attacks import OptimalAttack
    from ssmdp.io import atomic_save, read_json
    from ssmdp.layout import BETA_FILE, DIAGNOSTIC_SUMMARY_FILE, Q_FILE, STATES_FILE, TaskDirs
    from ssmdp.sarsa import load_q, q_values
    from ssmdp.seeds import episode_seeds

    torch.set_num_threads(params.torch_threads)
    s = params.burst_diagnostic
    dirs, out_dir = TaskDirs(Path(data_dir)), Path(out_dir)
    victim = Victim.load(dirs.victim, task)
    adversary = OptimalAttack.load(dirs.adversary, params.epsilon[task], victim)
    beta = float(read_json(dirs.tentative / BETA_FILE)["beta"])
    gate = Tentative(partial(q_values, load_q(dirs.sarsa / Q_FILE, victim=victim)), victim, beta)
    chosen = diagnostic_states(
        victim, adversary, gate, task, episode_seeds(params.seeds.sarsa_diagnostic, s.episodes), s.states
    )
    summary, per_state = measure(victim, adversary, gate, task, chosen, s.bursts, s.horizons)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_save(out_dir / DIAGNOSTIC_SUMMARY_FILE, lambda p: summary.to_csv(p, index=False))
    atomic_save(out_dir / STATES_FILE, lambda p: per_state.to_csv(p, index=False))
    return summary
