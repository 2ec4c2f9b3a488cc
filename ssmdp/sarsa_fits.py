"""More Robust-Sarsa fits beside the pipeline's, and each fit's TFA at every target rate: how much of
the TFA's damage belongs to the method and how much to one fit.

Fit 0 is the ``sarsa`` stage's Q′, which every later stage uses. Fit k of ``sarsa_fits.fits`` is the
same fit with one thing changed, its fit seed ``seeds.train + k`` (network init and minibatch order):
the same settings and the same behaviour episodes, collected once here. For each fit k and each
target ρ of ``rates.targets``, as the rates stage does for fit 0: β bisected to ρ on ``seeds.search``
episodes, then the TFA on the ``seeds.evaluation`` episodes beside its i.i.d. and burst-matched
controls. The rates stage's TFA runs are fit 0's; with these, the TFA's rows carry an interval over
fits, then episodes (:func:`ssmdp.rates.summarize`, a fit standing where a gate's seed does).

Each fit also scores the burst diagnostic's states (:mod:`ssmdp.burst_diagnostic`, drawn and
branched here as its stage does, where fit 0's TFA decides): the states, their branches and so the
targets are fit 0's, only t(x) changes, so the fits are ranked on one question. The AUC is given
where a (burst, horizon) cell has at least :data:`~ssmdp.burst_diagnostic.MIN_POSITIVES` positives;
the Spearman correlation of t(x) with the burst's return loss, which exists where falls are rare,
everywhere.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ssmdp.attacks import OptimalAttack
from ssmdp.burst_diagnostic import MIN_POSITIVES, auc, diagnostic_states, measure
from ssmdp.config import Params
from ssmdp.gates import Tentative
from ssmdp.io import atomic_save, read_json, write_json

# The sarsa_fits and report notebooks import EPISODES_FILE and DIAGNOSTIC_FILE from here.
from ssmdp.layout import (
    BETA_FILE,
    DIAGNOSTIC_FILE,
    EPISODES_FILE,
    METRICS_FILE,
    Q_FILE,
    THRESHOLDS_FILE,
    TaskDirs,
)
from ssmdp.rates import MethodRun, episode_table, evaluate_threshold, search_threshold
from ssmdp.ray_tasks import gather, ray_session
from ssmdp.sarsa import load_q, q_values
from ssmdp.sarsa_training import BehaviourData, collect_behaviour, fit_sarsa
from ssmdp.seeds import episode_seeds
from ssmdp.victim import Victim

#: Offset of the controls' RNG seeds within ``seeds.timing_control`` (evaluate below 200, the
#: frontier 200 to 399, the rates stage 400 to 599).
CONTROL_GATE_SEED = 600


def fit_seed(params: Params, fit: int) -> int:
    """The seed of Q′ fit ``fit`` (fit 0 is the ``sarsa`` stage's, ``seeds.train``)."""
    return params.seeds.train + fit


def _fit(task: str, params: Params, data_dir: str, data: BehaviourData, fit: int, out_dir: str) -> dict:
    torch.set_num_threads(params.torch_threads)
    dirs = TaskDirs(Path(data_dir))
    victim = Victim.load(dirs.victim, task)
    adversary = OptimalAttack.load(dirs.adversary, params.epsilon[task], victim)
    result = fit_sarsa(task, params, victim, adversary, data, fit_seed(params, fit), out_dir)
    return result.metrics


def _tfa_run(task: str, params: Params, data_dir: str, fit: int, target: float, control_seed: int):
    sarsa_dir = str(TaskDirs(Path(data_dir)).sarsa_fit(fit))
    choice, _ = search_threshold("tentative_frame", target, task, params, data_dir, sarsa_dir, clone=False)
    run = evaluate_threshold(choice, control_seed, task, params, data_dir, sarsa_dir, seed=fit)
    return {**choice, "fit": fit}, run


def diagnostic_states_and_branches(
    task: str, params: Params, data_dir: str | Path
) -> tuple[np.ndarray, np.ndarray, pd.DataFrame]:
    """The burst diagnostic's states and branches under fit 0's TFA at β*, as its stage draws and
    measures them (:mod:`ssmdp.burst_diagnostic`): ``x`` and ``δ(x)`` at each state, and one row per
    state, burst and horizon with its target and return loss."""
    torch.set_num_threads(params.torch_threads)
    dirs = TaskDirs(Path(data_dir))
    victim = Victim.load(dirs.victim, task)
    adversary = OptimalAttack.load(dirs.adversary, params.epsilon[task], victim)
    beta = float(read_json(dirs.tentative / BETA_FILE)["beta"])
    gate = Tentative(partial(q_values, load_q(dirs.sarsa / Q_FILE, victim=victim)), victim, beta)
    s = params.burst_diagnostic
    seeds = episode_seeds(params.seeds.sarsa_diagnostic, s.episodes)
    chosen = diagnostic_states(victim, adversary, gate, task, seeds, s.states)
    _, per_state = measure(victim, adversary, gate, task, chosen, s.bursts, s.horizons)
    return np.stack([c.x for c in chosen]), np.stack([c.delta for c in chosen]), per_state


def diagnostic_by_fit(
    task: str,
    params: Params,
    data_dir: str | Path,
    fits: list[int],
    states: tuple[np.ndarray, np.ndarray, pd.DataFrame],
) -> pd.DataFrame:
    """Per fit (0 and ``fits``), burst and horizon: the diagnostic's ``states``
    (:func:`diagnostic_states_and_branches`) scored by that fit's t(x): its AUC (``nan`` under
    ``MIN_POSITIVES`` positives) and its Spearman correlation with the return the burst costs."""
    from scipy.stats import spearmanr

    torch.set_num_threads(params.torch_threads)
    dirs = TaskDirs(Path(data_dir))
    victim = Victim.load(dirs.victim, task)
    x, delta, per_state = states
    rows = []
    for fit in [0, *fits]:
        q = load_q(dirs.sarsa_fit(fit) / Q_FILE, victim=victim)
        t = Tentative(partial(q_values, q), victim, 0.0).tentative(x, delta)
        for (k, h), d in per_state.groupby(["burst", "horizon"], sort=True):
            scores, target = t[d["state"].to_numpy()], d["target"].to_numpy(dtype=bool)
            positives = int(target.sum())
            rows.append(
                {
                    "fit": fit,
                    "burst": k,
                    "horizon": h,
                    "states": len(d),
                    "positives": positives,
                    "auc": auc(scores, target) if positives >= MIN_POSITIVES else float("nan"),
                    "spearman_loss": float(spearmanr(scores, d["loss"]).statistic),
                    "reproducibility_spearman": float(spearmanr(d["loss"], d["loss_rerun"]).statistic),
                }
            )
    return pd.DataFrame(rows)


def sarsa_fits_task(task: str, params: Params, data_dir: str | Path, out_dir: str | Path) -> pd.DataFrame:
    """The ``sarsa_fits`` stage: the behaviour data once, the fits of ``sarsa_fits.fits``, then each
    fit's TFA at every target with its controls, as Ray tasks; the burst diagnostic by fit. Writes
    ``fits/fit=<k>/`` (as the sarsa stage's folder), ``thresholds.json``, ``episodes.csv``,
    ``diagnostic.csv`` and ``metrics.json`` to ``out_dir``; returns the diagnostic."""
    torch.set_num_threads(params.torch_threads)
    data_dir, out_dir = str(Path(data_dir).resolve()), Path(out_dir).resolve()
    dirs = TaskDirs(Path(data_dir))
    fits = list(params.sarsa_fits.fits)
    victim = Victim.load(dirs.victim, task)
    adversary = OptimalAttack.load(dirs.adversary, params.epsilon[task], victim)
    data = collect_behaviour(task, params, victim, adversary)
    control = params.seeds.timing_control + CONTROL_GATE_SEED
    with ray_session(out_dir) as remote:
        # The diagnostic's branches (fit 0's TFA) run beside the fits: they do not depend on them.
        states_ref = remote(diagnostic_states_and_branches)(task, params, data_dir)
        metrics = [
            remote(_fit)(task, params, data_dir, data, k, str(dirs.sarsa_fit(k).resolve())) for k in fits
        ]
        metrics = dict(zip(fits, gather(metrics, f"sarsa_fits@{task} fits"), strict=True))
        jobs = [(k, rho) for k in fits for rho in params.rates.targets]
        done = gather(
            [
                remote(_tfa_run)(task, params, data_dir, k, rho, control + 2 * j)
                for j, (k, rho) in enumerate(jobs)
            ],
            f"sarsa_fits@{task} TFA runs",
        )
        states = gather([states_ref], f"sarsa_fits@{task} diagnostic branches")[0]
    thresholds = [choice for choice, _ in done]
    runs: list[MethodRun] = [run for _, run in done]
    diagnostic = diagnostic_by_fit(task, params, data_dir, fits, states)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / THRESHOLDS_FILE, {"task": task, "thresholds": thresholds})
    episodes = episode_table(task, runs)
    atomic_save(out_dir / EPISODES_FILE, lambda p: episodes.to_csv(p, index=False))
    atomic_save(out_dir / DIAGNOSTIC_FILE, lambda p: diagnostic.to_csv(p, index=False))
    write_json(out_dir / METRICS_FILE, {"task": task, "fits": {str(k): m for k, m in metrics.items()}})
    return diagnostic


def tfa_returns_by_fit(dirs: TaskDirs, out_dir: str | Path) -> pd.DataFrame:
    """Per target rate (rows) and Q′ fit (columns, fit 0 the rates stage's): the TFA's mean return,
    attack rate and burst-matched control's return on the evaluation episodes."""
    first = pd.read_csv(dirs.rates / EPISODES_FILE)
    tfa = pd.concat([first[first["method"] == "tentative_frame"], pd.read_csv(Path(out_dir) / EPISODES_FILE)])
    columns = ["return", "attack_rate", "burst_return"]
    return tfa.groupby(["target_rate", "seed"])[columns].mean().unstack("seed")
