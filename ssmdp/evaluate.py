"""The final evaluation: every method on the same evaluation episodes, through the one rollout loop.

Methods (the paper's Table 1 rows): ``none`` (clean), ``optimal_attack`` (h every step),
``tentative_frame`` (h when t(x) > β*), ``optimal_frame`` (h when the learned gate says so), and
the control of each frame attack: ``random_at_tentative_frame`` / ``random_at_optimal_frame``,
h at random steps with the probability that frame attack attacked with (:class:`RandomGate`).

Beside them, the rate–damage curves on the same episodes: random timing over
``evaluate.random_rates`` and the Tentative Frame Attack over the β grid of its search. A *timing
gain* is a frame attack's return minus its control's, paired per episode seed (:mod:`ssmdp.stats`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from ssmdp.config import Params
from ssmdp.rollout import Adversary, Gate, RolloutResult, rollout
from ssmdp.victim import Victim

FRAME_ATTACKS = ("tentative_frame", "optimal_frame")
METHODS = ("none", "optimal_attack", *FRAME_ATTACKS, *(f"random_at_{m}" for m in FRAME_ATTACKS))


def _report(name: str, res: RolloutResult) -> None:
    s = res.summary()
    print(f"[evaluate] {name:26s} {s['mean']:9.1f} ± {s['std']:7.1f}  attack rate {s['attack_rate']:.3f}")


def evaluate_methods(
    victim: Victim,
    task: str,
    adversary: Adversary,
    gates: dict[str, Gate | None],
    seeds: Sequence[int],
    n_envs: int,
) -> dict[str, RolloutResult]:
    """Run ``none`` (no attack) and each of ``gates`` on ``seeds`` (method → gate; ``None``: every step)."""
    plan: dict[str, tuple[Adversary | None, Gate | None]] = {"none": (None, None)}
    plan.update({name: (adversary, gate) for name, gate in gates.items()})
    results = {}
    for method, (adv, gate) in plan.items():
        results[method] = rollout(victim, task, seeds, adversary=adv, gate=gate, n_envs=n_envs)
        _report(method, results[method])
    return results


def random_controls(
    victim: Victim,
    task: str,
    adversary: Adversary,
    results: dict[str, RolloutResult],
    seeds: Sequence[int],
    n_envs: int,
    gate_seed: int,
) -> dict[str, RolloutResult]:
    """For each frame attack in ``results``, h at random timing with its measured attack rate."""
    from ssmdp.gates import RandomGate

    controls = {}
    for i, method in enumerate(m for m in FRAME_ATTACKS if m in results):
        gate = RandomGate(results[method].summary()["attack_rate"], seed=gate_seed + i)
        controls[f"random_at_{method}"] = rollout(
            victim, task, seeds, adversary=adversary, gate=gate, n_envs=n_envs
        )
        _report(f"random_at_{method}", controls[f"random_at_{method}"])
    return controls


def curve_row(kind: str, parameter: float, res: RolloutResult, reps: int, seed: int) -> dict:
    """One point of a rate–damage curve: its parameter, attack rate and return with a 95 % CI."""
    from ssmdp.stats import interval

    est = interval(res.returns, reps, seed)
    s = res.summary()
    return {
        "kind": kind,
        "parameter": parameter,
        "attack_rate": s["attack_rate"],
        "return_mean": s["mean"],
        "return_std": s["std"],
        "ci_low": est["ci_low"],
        "ci_high": est["ci_high"],
        "episodes": s["episodes"],
    }


class Table1(NamedTuple):
    """Table 1's methods on some episodes, and the parts they were run with."""

    results: dict[str, RolloutResult]  # method → its episodes
    victim: Victim
    adversary: Adversary
    q: Callable  # Q′(x, a), batched


def table1_results(task: str, params: Params, data_dir: str | Path, seeds: Sequence[int]) -> Table1:
    """Every method of Table 1 and its random-timing control on ``seeds``, from the stage folders of
    ``data_dir`` (π, h, Q′ with β*, the learned gate)."""
    from functools import partial

    import torch

    from ssmdp.attacks import OptimalAttack
    from ssmdp.gates import LearnedGate, Tentative
    from ssmdp.io import read_json
    from ssmdp.layout import BETA_FILE, Q_FILE, TaskDirs
    from ssmdp.sarsa import load_q, q_values

    torch.set_num_threads(params.torch_threads)
    dirs = TaskDirs(Path(data_dir))
    n_envs = params.rollout_envs
    victim = Victim.load(dirs.victim, task)
    adversary = OptimalAttack.load(dirs.adversary, params.epsilon[task], victim)
    qnet = load_q(dirs.sarsa / Q_FILE, victim=victim)
    q = partial(q_values, qnet)
    beta = read_json(dirs.tentative / BETA_FILE)["beta"]
    gate = LearnedGate.load(dirs.gate, victim, params.gate.show_delta, adversary)
    gates = {"optimal_attack": None, "tentative_frame": Tentative(q, victim, beta), "optimal_frame": gate}
    results = evaluate_methods(victim, task, adversary, gates, seeds, n_envs)
    control_seed = params.seeds.timing_control
    results.update(random_controls(victim, task, adversary, results, seeds, n_envs, control_seed))
    return Table1(results, victim, adversary, q)


def table1_summary(results: dict[str, RolloutResult], reps: int, seed: int) -> dict:
    """``{"methods": {method: {mean, std, attack_rate, episodes}}, "timing_gain": {frame attack:
    Gain}}``: each frame attack paired per episode with its random-timing control."""
    from ssmdp.stats import paired_gain

    gains = {
        m: paired_gain(results[m].returns, results[f"random_at_{m}"].returns, reps, seed)
        for m in FRAME_ATTACKS
    }
    for m, g in gains.items():
        print(
            f"[evaluate] timing gain of {m}: {g['mean']:+.1f} "
            f"(95% CI {g['ci_low']:+.1f} … {g['ci_high']:+.1f}, P(better) {g['p_better']:.2f})"
        )
    return {"methods": {m: r.summary() for m, r in results.items()}, "timing_gain": gains}


def episode_frame(results: dict[str, RolloutResult]) -> pd.DataFrame:
    """One row per (method, episode): seed, return, length and attack rate."""
    episodes = pd.concat([r.to_frame().assign(method=m) for m, r in results.items()], ignore_index=True)
    return episodes[["method", "seed", "return", "length", "attack_rate"]]


def evaluate_task(
    task: str, params: Params, data_dir: str | Path, out_dir: str | Path
) -> tuple[pd.DataFrame, dict]:
    """The ``evaluate`` stage: every method of Table 1 (:func:`table1_results`) and the curves on the
    evaluation episodes; write ``episodes.csv``, ``curves.csv`` and ``summary.json``
    (:func:`table1_summary`)."""
    from functools import partial

    from ssmdp.gates import RandomGate, Tentative
    from ssmdp.io import atomic_save, write_json
    from ssmdp.layout import CURVES_FILE, EPISODES_FILE, SUMMARY_FILE, SWEEP_FILE, TaskDirs
    from ssmdp.seeds import episode_seeds

    out_dir = Path(out_dir)
    ev, n_envs = params.evaluate, params.rollout_envs
    seeds = episode_seeds(params.seeds.evaluation, ev.episodes)
    results, victim, adversary, q = table1_results(task, params, data_dir, seeds)
    control_seed = params.seeds.timing_control

    boot = partial(curve_row, reps=ev.bootstrap_reps, seed=control_seed)
    rows = [boot("clean", 0.0, results["none"]), boot("random", 1.0, results["optimal_attack"])]
    attacked = partial(rollout, victim, task, seeds, adversary=adversary, n_envs=n_envs)
    for i, p in enumerate(ev.random_rates):
        rows.append(boot("random", p, attacked(gate=RandomGate(p, seed=control_seed + 100 + i))))
    betas = pd.read_csv(TaskDirs(Path(data_dir)).tentative / SWEEP_FILE)["beta"]
    for b in betas[np.isfinite(betas)]:
        rows.append(boot("tentative", float(b), attacked(gate=Tentative(q, victim, float(b)))))
    print(f"[evaluate] curves: {len(ev.random_rates)} random rates, {int(np.isfinite(betas).sum())} β")
    curves = pd.DataFrame(rows).sort_values(["kind", "attack_rate"], kind="stable")

    summary = table1_summary(results, ev.bootstrap_reps, control_seed)
    episodes = episode_frame(results)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_save(out_dir / EPISODES_FILE, lambda p: episodes.to_csv(p, index=False))
    atomic_save(out_dir / CURVES_FILE, lambda p: curves.to_csv(p, index=False))
    write_json(out_dir / SUMMARY_FILE, summary)
    return episodes, summary
