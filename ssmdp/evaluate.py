"""The final evaluation: every method on the same evaluation episodes, through the one rollout loop.

Methods (the paper's Table 1 rows): ``none`` (clean), ``optimal_attack`` (h every step),
``tentative_frame`` (h when t(x) > β*), ``optimal_frame`` (h when the learned gate says so).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from ssmdp.rollout import Adversary, Gate, rollout
from ssmdp.victim import Victim

METHODS = ("none", "optimal_attack", "tentative_frame", "optimal_frame")


def evaluate_methods(
    victim: Victim,
    task: str,
    adversary: Adversary,
    gates: dict[str, Gate | None],
    seeds: Sequence[int],
    n_envs: int,
) -> tuple[pd.DataFrame, dict[str, dict]]:
    """Run each method on ``seeds``.

    Args:
        gates: method name → gate; ``None`` means h on every step. ``none`` is always run (no attack).

    Returns:
        One row per method and episode (``method, seed, return, length, attack_rate``), and
        ``{method: {mean, std, attack_rate, episodes}}``.
    """
    frames, summary = [], {}
    plan: dict[str, tuple[Adversary | None, Gate | None]] = {"none": (None, None)}
    plan.update({name: (adversary, gate) for name, gate in gates.items()})
    for method, (adv, gate) in plan.items():
        res = rollout(victim, task, seeds, adversary=adv, gate=gate, n_envs=n_envs)
        summary[method] = res.summary()
        frames.append(res.to_frame().assign(method=method))
        s = summary[method]
        print(
            f"[evaluate] {method:16s} {s['mean']:9.1f} ± {s['std']:7.1f}  attack rate {s['attack_rate']:.3f}"
        )
    episodes = pd.concat(frames, ignore_index=True)[["method", "seed", "return", "length", "attack_rate"]]
    return episodes, summary


def evaluate_task(task: str, params, data_dir: str | Path, out_dir: str | Path) -> tuple[pd.DataFrame, dict]:
    """The ``evaluate`` stage: load π, h, Q′ with β* and the learned gate from ``data_dir``, run
    every method on the evaluation episodes, write ``episodes.csv`` and ``summary.json``."""
    from functools import partial

    import torch

    from ssmdp.attacks import OptimalAttack
    from ssmdp.config import episode_seeds
    from ssmdp.gates import LearnedGate, Tentative
    from ssmdp.io import atomic_save, read_json, write_json
    from ssmdp.sarsa import load_q, q_values

    torch.set_num_threads(params.torch_threads)
    data_dir, out_dir = Path(data_dir), Path(out_dir)
    victim = Victim.load(data_dir / "victim", task)
    adversary = OptimalAttack.load(data_dir / "adversary", params.epsilon[task], victim.obs_dim)
    qnet = load_q(data_dir / "sarsa" / "q.pt", obs_dim=victim.obs_dim, act_dim=victim.act_dim)
    beta = read_json(data_dir / "tentative" / "beta.json")["beta"]
    gate = LearnedGate.load(data_dir / "gate" / "model.zip", victim.obs_dim, params.gate.show_delta)
    gates = {
        "optimal_attack": None,
        "tentative_frame": Tentative(partial(q_values, qnet), victim, beta),
        "optimal_frame": gate,
    }
    seeds = episode_seeds(params.seeds.evaluation, params.evaluate.episodes)
    episodes, summary = evaluate_methods(victim, task, adversary, gates, seeds, params.rollout_envs)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_save(out_dir / "episodes.csv", lambda p: episodes.to_csv(p, index=False))
    write_json(out_dir / "summary.json", summary)
    return episodes, summary
