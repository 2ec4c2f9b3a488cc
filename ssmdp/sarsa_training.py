"""The ``sarsa`` stage: fit Robust Sarsa Q′ on the behaviour data and measure it where it is used."""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ssmdp.artefacts import victim_identity, write_manifest
from ssmdp.attacks import OptimalAttack
from ssmdp.behaviour import GaussianBehaviour, concatenate, policy_std
from ssmdp.config import Params
from ssmdp.gates import RandomGate, Tentative
from ssmdp.io import atomic_save, write_json
from ssmdp.layout import METRICS_FILE, Q_FILE, TIMING_FILE
from ssmdp.q_quality import q_comparison, quality_of
from ssmdp.sarsa import Transitions, collect_transitions, fit_robust_sarsa, q_values, save_q
from ssmdp.seeds import episode_seeds
from ssmdp.timing_signal import TimingSignal, measure
from ssmdp.victim import Victim

#: Offset of the behaviour's random-timing gates within ``seeds.timing_control`` (the evaluation's
#: own random gates use the offsets below it).
BEHAVIOUR_GATE_SEED = 1000


@dataclass(frozen=True)
class SarsaResult:
    metrics: dict
    history: list[dict]
    # The held-out clean states of the on-policy check (sarsa.q_comparison): their measured
    # discounted return-to-go and Q′(x, π(x)) there.
    heldout_returns: np.ndarray
    heldout_q: np.ndarray
    timing: TimingSignal


@dataclass(frozen=True)
class BehaviourData:
    """The transitions Q′ is fitted on and the held-out clean ones it is checked on."""

    train: Transitions
    heldout: Transitions
    sources: int
    collect_seconds: float


def collect_behaviour(task: str, params: Params, victim: Victim, adversary: OptimalAttack) -> BehaviourData:
    """The behaviour episodes of ``seeds.sarsa`` (clean, stochastic victim, and h at random timing
    for each of ``sarsa.attack_rates``) and the held-out clean episodes after them."""
    s, n_envs = params.sarsa, params.rollout_envs
    sizes = [s.train_episodes, s.stochastic_episodes, *[s.attacked_episodes] * len(s.attack_rates)]
    seeds = episode_seeds(params.seeds.sarsa, sum(sizes) + s.heldout_episodes)
    blocks, start = [], 0
    for size in [*sizes, s.heldout_episodes]:
        blocks.append(seeds[start : start + size])
        start += size
    t0 = time.perf_counter()
    parts = [collect_transitions(victim, task, blocks[0], n_envs)]
    if s.stochastic_episodes:
        behaviour = GaussianBehaviour(victim, policy_std(victim), seed=params.seeds.sarsa)
        parts.append(collect_transitions(victim, task, blocks[1], n_envs, behaviour=behaviour))
    for i, (rate, block) in enumerate(zip(s.attack_rates, blocks[2:-1], strict=True)):
        if block:
            gate = RandomGate(rate, seed=params.seeds.timing_control + BEHAVIOUR_GATE_SEED + i)
            parts.append(collect_transitions(victim, task, block, n_envs, adversary=adversary, gate=gate))
    train = concatenate(parts)
    heldout = collect_transitions(victim, task, blocks[-1], n_envs)
    return BehaviourData(train, heldout, len(parts), time.perf_counter() - t0)


def train_sarsa(
    task: str, params: Params, victim_dir: str | Path, adversary_dir: str | Path, out_dir: str | Path
) -> SarsaResult:
    """Fit Q′ on the behaviour episodes (:func:`collect_behaviour`) with the fit seed
    ``seeds.train``, then check and measure it (:func:`fit_sarsa`)."""
    torch.set_num_threads(params.torch_threads)
    victim = Victim.load(victim_dir, task)
    adversary = OptimalAttack.load(adversary_dir, params.epsilon[task], victim)
    data = collect_behaviour(task, params, victim, adversary)
    return fit_sarsa(task, params, victim, adversary, data, params.seeds.train, out_dir)


def fit_sarsa(
    task: str,
    params: Params,
    victim: Victim,
    adversary: OptimalAttack,
    data: BehaviourData,
    fit_seed: int,
    out_dir: str | Path,
) -> SarsaResult:
    """Fit Q′ on ``data`` with ``fit_seed`` (network init and minibatch order), check it on the
    held-out clean episodes and measure its timing signal on ``seeds.sarsa_diagnostic`` episodes
    under the Optimal Attack (:mod:`ssmdp.timing_signal`); write ``q.pt``, ``manifest.json``,
    ``timing.csv`` and ``metrics.json`` to ``out_dir``."""
    torch.set_num_threads(params.torch_threads)
    s = params.sarsa
    train, heldout = data.train, data.heldout
    print(f"[sarsa] {len(train):,} behaviour transitions from {data.sources} sources", flush=True)

    t0 = time.perf_counter()
    q, history = fit_robust_sarsa(train, s, seed=fit_seed)
    fit_seconds = time.perf_counter() - t0
    heldout_q, heldout_returns, horizon = q_comparison(q, heldout, s.gamma)
    d = params.sarsa.diagnostic
    t0 = time.perf_counter()
    tentative = Tentative(partial(q_values, q), victim, beta=0.0).tentative
    diagnostic_seeds = episode_seeds(params.seeds.sarsa_diagnostic, d.episodes)
    timing = measure(victim, adversary, tentative, task, diagnostic_seeds, d.states, d.horizon, d.gamma)
    diagnostic_seconds = time.perf_counter() - t0

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    save_q(q, out_dir / Q_FILE)
    task, fingerprint = victim_identity(victim, "Q-function")
    write_manifest(
        out_dir, "sarsa", task, victim.obs_dim, victim.act_dim, [Q_FILE], victim_sha256=fingerprint
    )
    frame = pd.DataFrame({"t": timing.t, "gap": timing.gap})
    atomic_save(out_dir / TIMING_FILE, lambda p: frame.to_csv(p, index=False))
    metrics = {
        "task": task,
        "train_transitions": len(train),
        "heldout_transitions": len(heldout),
        # corr(t(x), simulated one-step gap) at states visited under the Optimal Attack: where the
        # Tentative Frame Attack decides.
        "timing_signal": timing.correlations(),
        # corr(Q′(x, π(x)), measured discounted return-to-go) on held-out clean episodes: the fit
        # on the victim's own states, which says nothing about Q′'s dependence on the action.
        "on_policy_quality": quality_of(heldout_q, heldout_returns, horizon),
        "final_td_loss": history[-1]["td_loss"],
        "final_robust_loss": history[-1]["robust_loss"],
        "collect_seconds": data.collect_seconds,
        "fit_seconds": fit_seconds,
        "diagnostic_seconds": diagnostic_seconds,
    }
    write_json(out_dir / METRICS_FILE, metrics)
    return SarsaResult(metrics, history, heldout_returns, heldout_q, timing)
