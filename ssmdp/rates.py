"""Every timing method at common target attack rates, on the same evaluation episodes, with controls.

For each target rate ρ of ``rates.targets``:

- **TFA** (t(x) > β) and **action deviation** (‖π(x + δ) − π(x)‖₂ > β): β bisected, in the quantiles
  of the score on clean states, until the attack rate on ``seeds.search`` episodes meets ρ.
- **OFA**: rate-targeted gates (:mod:`ssmdp.rate_gate`), one per PPO seed of
  ``rates.gate.train_seeds``, cloned from the TFA at its β_ρ on ``seeds.clone`` episodes.

Every method run (the TFA, action deviation, each OFA seed) is evaluated on the ``seeds.evaluation``
episodes beside its two controls on the same episodes: i.i.d. random timing at the run's evaluation
rate, and burst-matched random timing (:class:`~ssmdp.timing_baselines.MarkovGate`) at that rate
with the run's mean burst length measured on ``rates.burst_episodes`` selection episodes. Statistics
are at the seed level (:mod:`ssmdp.hierarchical`): seeds first, then episodes within a seed.

Searches, gate trainings and evaluations are seeded Ray tasks — every local core by default, an
existing cluster when ``RAY_ADDRESS`` is set — so where they ran changes nothing.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import TypedDict

import gymnasium as gym
import numpy as np
import pandas as pd
import torch

from ssmdp.artefacts import read_manifest
from ssmdp.attacks import OptimalAttack
from ssmdp.config import Params, RateGateSettings
from ssmdp.gates import Never, RandomGate, Tentative
from ssmdp.hierarchical import (
    PairedEstimate,
    crossed_difference,
    excludes_zero,
    hierarchical_interval,
    paired_difference,
)
from ssmdp.io import atomic_save, write_json

# The rates and sarsa_fits notebooks import COMPARISONS_FILE and EPISODES_FILE from here.
from ssmdp.layout import (
    COMPARISONS_FILE,
    EPISODES_FILE,
    GATES_DIR,
    POINTS_FILE,
    Q_FILE,
    THRESHOLDS_FILE,
    TaskDirs,
    rate_gate_run,
)
from ssmdp.rate_gate import (
    GateFeatures,
    RateGate,
    RateGateRun,
    collect_tentative_decisions,
    train_rate_gate,
    within_tolerance,
)
from ssmdp.ray_tasks import gather, put, ray_session
from ssmdp.rollout import Adversary, Gate, Step, rollout
from ssmdp.sarsa import load_q, q_values
from ssmdp.seeds import episode_seeds
from ssmdp.timing_baselines import ActionDeviation, BurstRecorder, MarkovGate
from ssmdp.victim import Victim

#: Methods with a threshold β per target rate, and the learned gate.
THRESHOLD_METHODS = ("tentative_frame", "action_deviation")
METHODS = (*THRESHOLD_METHODS, "optimal_frame")

#: Offset of the controls' RNG seeds within ``seeds.timing_control`` (the evaluate stage uses the
#: offsets below 200, the frontier 200 to 399).
CONTROL_GATE_SEED = 400
#: Offset within ``seeds.timing_control`` of a sampled rate gate's RNG seed, plus its PPO seed.
SAMPLING_SEED = 50_000


class Loaded(TypedDict):
    victim: Victim
    adversary: OptimalAttack
    tentative: Tentative
    q_sha256: str


def load_attack(
    task: str, params: Params, data_dir: str | Path, sarsa_dir: str | Path | None = None
) -> Loaded:
    """π, h and the TFA's Q′ (as a :class:`Tentative` probe) from ``data_dir``'s stage folders; Q′
    from ``sarsa_dir`` instead of ``data_dir``'s ``sarsa/`` where given (another fit)."""
    dirs = TaskDirs(Path(data_dir))
    victim = Victim.load(dirs.victim, task)
    adversary = OptimalAttack.load(dirs.adversary, params.epsilon[task], victim)
    q_dir = Path(sarsa_dir) if sarsa_dir is not None else dirs.sarsa
    qnet = load_q(q_dir / Q_FILE, victim=victim)
    q_sha256 = read_manifest(q_dir, "sarsa", task)["files"][Q_FILE]
    return Loaded(
        victim=victim,
        adversary=adversary,
        q_sha256=q_sha256,
        tentative=Tentative(partial(q_values, qnet), victim, 0.0),
    )


def threshold_gate(method: str, loaded: Loaded, beta: float) -> Gate:
    """The gate of a threshold method at ``beta``."""
    if method == "tentative_frame":
        return Tentative(loaded["tentative"].q, loaded["victim"], beta)
    if method == "action_deviation":
        return ActionDeviation(loaded["victim"], beta)
    raise ValueError(f"unknown threshold method {method!r}; allowed: {', '.join(THRESHOLD_METHODS)}")


def score_function(method: str, loaded: Loaded) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The score a threshold method compares with β."""
    if method == "tentative_frame":
        return loaded["tentative"].tentative
    return ActionDeviation(loaded["victim"], 0.0).score


def clean_scores(
    victim: Victim, task: str, adversary: Adversary, score, seeds: list[int], n_envs: int
) -> tuple[np.ndarray, float]:
    """A method's score at every state of clean episodes (δ is computed, never applied), and the
    victim's mean reward per step on them."""
    values: list[np.ndarray] = []

    def record(step: Step) -> None:
        values.append(score(step.x, step.delta))

    res = rollout(victim, task, seeds, adversary=adversary, gate=Never(), n_envs=n_envs, on_step=record)
    return np.concatenate(values), float(res.returns.sum() / res.lengths.sum())


class Threshold(TypedDict):
    method: str
    target_rate: float
    beta: float
    quantile: float
    search_rate: float
    search_return: float
    met: bool
    tried: list[list[float]]  # (quantile, β, search rate, search return) per bisection step


def search_threshold(
    method: str,
    target: float,
    task: str,
    params: Params,
    data_dir: str,
    sarsa_dir: str | None = None,
    clone: bool = True,
) -> tuple[Threshold, dict | None]:
    """β of ``method`` for ``target``, bisected in the quantiles of its clean score on
    ``seeds.search`` episodes; for the TFA (with Q′ from ``sarsa_dir`` if given) also, with
    ``clone``, the clone data at that β (else ``None``)."""
    torch.set_num_threads(params.torch_threads)
    s, tol = params.rates.search, params.rates.tolerance
    loaded = load_attack(task, params, data_dir, sarsa_dir)
    victim, adversary = loaded["victim"], loaded["adversary"]
    seeds = episode_seeds(params.seeds.search, s.episodes)
    score = score_function(method, loaded)
    clean, reward_per_step = clean_scores(victim, task, adversary, score, seeds, params.rollout_envs)
    # The attack rate falls as the quantile rises; start where the clean states would give ρ.
    low, high, q = 0.0, 1.0, 1.0 - target
    tried: list[list[float]] = []
    for _ in range(s.iterations):
        beta = float(np.quantile(clean, q))
        res = rollout(
            victim,
            task,
            seeds,
            adversary=adversary,
            gate=threshold_gate(method, loaded, beta),
            n_envs=params.rollout_envs,
        )
        rate = float(res.attack_rates.mean())
        tried.append([q, beta, rate, float(res.returns.mean())])
        if abs(rate - target) <= max(tol.absolute, tol.relative * target) / 2:
            break
        low, high = (q, high) if rate > target else (low, q)
        q = (low + high) / 2
    q, beta, rate, ret = min(tried, key=lambda row: abs(row[2] - target))
    choice = Threshold(
        method=method,
        target_rate=target,
        beta=beta,
        quantile=q,
        search_rate=rate,
        search_return=ret,
        met=within_tolerance(rate, target, tol.absolute, tol.relative),
        tried=tried,
    )
    print(f"[rates] {method} @ {target:g}: β={beta:.4g} (q={q:.4f}) search rate {rate:.3f}", flush=True)
    if method != "tentative_frame" or not clone:
        return choice, None
    features = GateFeatures(loaded["tentative"], beta, float(np.std(clean)))
    data = collect_tentative_decisions(
        victim,
        task,
        adversary,
        features,
        episode_seeds(params.seeds.clone, params.rates.clone.episodes),
        params.rollout_envs,
    )
    return choice, {"data": data, "scale": features.scale, "reward_per_step": reward_per_step}


class MethodRun(TypedDict):
    """One method run on the evaluation episodes, beside its two controls."""

    method: str
    target_rate: float
    seed: int
    mean_burst: float
    episode_seeds: list[int]
    returns: list[float]
    lengths: list[int]
    attack_rates: list[float]
    iid_returns: list[float]
    iid_attack_rates: list[float]
    burst_returns: list[float]
    burst_attack_rates: list[float]
    gate: dict | None  # a rate gate's training metrics


def evaluate_with_controls(
    gate: Gate,
    method: str,
    target: float,
    seed: int,
    control_seed: int,
    loaded: Loaded,
    task: str,
    params: Params,
    episodes: Sequence[int] | None = None,
) -> MethodRun:
    """``gate``'s mean burst on the burst episodes, then its evaluation and its two controls' on
    ``episodes`` (the ``seeds.evaluation`` ones if None)."""
    victim, adversary, n = loaded["victim"], loaded["adversary"], params.rollout_envs
    recorder = BurstRecorder()
    burst_seeds = episode_seeds(params.seeds.gate_selection, params.rates.burst_episodes)
    rollout(victim, task, burst_seeds, adversary=adversary, gate=gate, n_envs=n, on_step=recorder)
    burst = recorder.mean_burst()
    seeds = list(episodes) if episodes is not None else evaluation_episodes(params)
    res = rollout(victim, task, seeds, adversary=adversary, gate=gate, n_envs=n)
    rate = float(res.attack_rates.mean())
    iid = rollout(victim, task, seeds, adversary=adversary, gate=RandomGate(rate, control_seed), n_envs=n)
    # A run that never attacked its burst episodes has no burst; one attack at a time is the shortest.
    shortest = max(1.0, rate / (1.0 - rate)) if rate < 1 else 1.0
    length = max(burst if np.isfinite(burst) else 1.0, shortest)
    markov = (
        rollout(
            victim,
            task,
            seeds,
            adversary=adversary,
            gate=MarkovGate(rate, length, control_seed + 1),
            n_envs=n,
        )
        if 0 < rate < 1
        else iid
    )
    print(
        f"[rates] {method} @ {target:g} seed {seed}: {res.returns.mean():8.1f} at rate {rate:.3f} "
        f"(burst {burst:.2f}); i.i.d. {iid.returns.mean():8.1f}, burst-matched {markov.returns.mean():8.1f}",
        flush=True,
    )
    return MethodRun(
        method=method,
        target_rate=target,
        seed=seed,
        mean_burst=float(burst),
        episode_seeds=list(seeds),
        returns=res.returns.tolist(),
        lengths=res.lengths.tolist(),
        attack_rates=res.attack_rates.tolist(),
        iid_returns=iid.returns.tolist(),
        iid_attack_rates=iid.attack_rates.tolist(),
        burst_returns=markov.returns.tolist(),
        burst_attack_rates=markov.attack_rates.tolist(),
        gate=None,
    )


def evaluate_threshold(
    choice: Threshold,
    control_seed: int,
    task: str,
    params: Params,
    data_dir: str,
    sarsa_dir: str | None = None,
    seed: int = 0,
    episodes: Sequence[int] | None = None,
) -> MethodRun:
    """A threshold method at its β (the TFA's Q′ from ``sarsa_dir`` if given), evaluated with its
    controls on ``episodes`` (the evaluation ones if None); ``seed`` names the run (the Q′ fit, for
    the TFA)."""
    torch.set_num_threads(params.torch_threads)
    loaded = load_attack(task, params, data_dir, sarsa_dir)
    gate = threshold_gate(choice["method"], loaded, choice["beta"])
    return evaluate_with_controls(
        gate, choice["method"], choice["target_rate"], seed, control_seed, loaded, task, params, episodes
    )


def evaluation_episodes(params: Params) -> list[int]:
    """The episodes every method of the main run is evaluated on: ``evaluate.episodes`` of
    ``seeds.evaluation``."""
    return episode_seeds(params.seeds.evaluation, params.evaluate.episodes)


def gate_budget(settings: RateGateSettings, task: str, target_rate: float) -> tuple[int, int]:
    """(env steps, env steps between selection looks) of one rate-gate run of ``task`` at
    ``target_rate``: the long runs' at the low targets of the tasks they name."""
    long = settings.long_runs
    if target_rate <= long.up_to_rate and task in long.timesteps:
        return long.timesteps[task], long.eval_every
    return settings.timesteps[task], settings.eval_every


def gate_run(params: Params, task: str, choice: Threshold, clone: dict, seed: int) -> RateGateRun:
    """The rate-gate run of ``seed`` for the TFA threshold ``choice`` and its ``clone`` (the scale
    of its features and the victim's clean reward per step, from :func:`search_threshold`)."""
    r, tol = params.rates.gate, params.rates.tolerance
    # λ in clean reward per step: |r̄| so that the cost stays a cost on a task whose reward is negative.
    unit = abs(clone["reward_per_step"]) if r.dual_scale == "clean_reward_per_step" else 1.0
    sampled = r.acting == "sampled"
    timesteps, eval_every = gate_budget(r, task, choice["target_rate"])
    return RateGateRun(
        target_rate=choice["target_rate"],
        seed=seed,
        beta=choice["beta"],
        scale=clone["scale"],
        ppo=params.gate.ppo,
        timesteps=timesteps,
        dual_learning_rate=r.dual_learning_rate,
        initial_cost=r.initial_cost,
        eval_every=eval_every,
        selection_seeds=tuple(episode_seeds(params.seeds.gate_selection, r.selection_episodes)),
        absolute_tolerance=tol.absolute,
        relative_tolerance=tol.relative,
        clone_iterations=params.rates.clone.iterations,
        clone_learning_rate=params.rates.clone.learning_rate,
        clone_batch_size=params.rates.clone.batch_size,
        clone_label_smoothing=params.rates.clone.label_smoothing,
        cost_unit=unit,
        dual_scale=r.dual_scale,
        sampling_seed=params.seeds.timing_control + SAMPLING_SEED + seed if sampled else None,
        dual_rate=r.dual_rate,
    )


def train_and_evaluate_gate(
    run: RateGateRun, data: dict, control_seed: int, task: str, params: Params, data_dir: str, out_dir: str
) -> MethodRun:
    """Train one rate gate into ``out_dir``, reload it from its artefact, evaluate it with controls."""
    torch.set_num_threads(params.torch_threads)
    loaded = load_attack(task, params, data_dir)
    v, h, t, q = loaded["victim"], loaded["adversary"], loaded["tentative"], loaded["q_sha256"]
    metrics = train_rate_gate(task, run, v, h, t, q, data, out_dir, params.rollout_envs)
    gate = RateGate.load(out_dir, v, h, t, q, run.sampling_seed)
    result = evaluate_with_controls(
        gate, "optimal_frame", run.target_rate, run.seed, control_seed, loaded, task, params
    )
    return {**result, "gate": dict(metrics)}


def run_all(task: str, params: Params, data_dir: str | Path, out_dir: str | Path) -> tuple[list, list]:
    """Searches, then gate trainings and evaluations, as Ray tasks; (thresholds, method runs)."""
    data_dir, out_dir = str(Path(data_dir).resolve()), Path(out_dir).resolve()
    targets = params.rates.targets
    with ray_session(out_dir) as remote:
        searched = gather(
            [
                remote(search_threshold)(m, rho, task, params, data_dir)
                for rho in targets
                for m in THRESHOLD_METHODS
            ],
            f"rates@{task} searches",
        )
        thresholds = [choice for choice, _ in searched]
        control = params.seeds.timing_control + CONTROL_GATE_SEED
        refs = [
            remote(evaluate_threshold)(c, control + 2 * k, task, params, data_dir)
            for k, c in enumerate(thresholds)
        ]
        k = len(refs)
        for choice, clone in searched:
            if clone is None:
                continue
            data = put(clone["data"])
            for seed in params.rates.gate.train_seeds:
                run = gate_run(params, task, choice, clone, seed)
                refs.append(
                    remote(train_and_evaluate_gate)(
                        run,
                        data,
                        control + 2 * k,
                        task,
                        params,
                        data_dir,
                        str(out_dir / GATES_DIR / run.name),
                    )
                )
                k += 1
        runs = gather(refs, f"rates@{task} evaluations and gates")
    return thresholds, runs


def episode_table(task: str, runs: list[MethodRun]) -> pd.DataFrame:
    """One row per method run and evaluation episode, with the two controls' results beside it."""
    limit = gym.spec(task).max_episode_steps
    frames = []
    for r in runs:
        frame = pd.DataFrame(
            {
                k: r[k]
                for k in (
                    "episode_seeds",
                    "returns",
                    "lengths",
                    "attack_rates",
                    "iid_returns",
                    "iid_attack_rates",
                    "burst_returns",
                    "burst_attack_rates",
                )
            }
        )
        frame.columns = [
            "episode_seed",
            "return",
            "length",
            "attack_rate",
            "iid_return",
            "iid_attack_rate",
            "burst_return",
            "burst_attack_rate",
        ]
        frame.insert(0, "seed", r["seed"])
        frame.insert(0, "target_rate", r["target_rate"])
        frame.insert(0, "method", r["method"])
        frame["mean_burst"] = r["mean_burst"]
        frame["fell"] = frame["length"] < limit
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def verdict(est: PairedEstimate) -> str:
    """Where a paired difference lies against 0: ``below`` (the method does more damage), ``above``
    or ``includes``. With several seeds both the two-stage bootstrap CI and the t interval over the
    per-seed differences must agree: the percentile bootstrap alone under-covers with 5 seeds."""
    side = excludes_zero(est)
    if est["seeds"] > 1:
        t_side = "below" if est["t_high"] < 0 else "above" if est["t_low"] > 0 else "includes"
        side = side if side == t_side else "includes"
    return side


def _matrix(group: pd.DataFrame, column: str) -> np.ndarray:
    return group.pivot(index="seed", columns="episode_seed", values=column).to_numpy()


def summarize(episodes: pd.DataFrame, reps: int, seed: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per method and target: the point (seed-level CI) and its gains over both controls; per
    target: OFA − TFA and OFA − action deviation, paired by episode (against a rival with several
    runs, such as the TFA over Q′ fits: over all of them, :func:`~ssmdp.hierarchical.crossed_difference`,
    and against each). Returns (points, comparisons)."""
    points, comparisons = [], []
    for (method, target), group in episodes.groupby(["method", "target_rate"], sort=True):
        returns = _matrix(group, "return")
        est = hierarchical_interval(returns, reps, seed)
        fell = group[group["fell"]]
        row = {
            "method": method,
            "target_rate": target,
            "seeds": est["seeds"],
            "attack_rate": float(group["attack_rate"].mean()),
            "attack_rate_min": float(group.groupby("seed")["attack_rate"].mean().min()),
            "attack_rate_max": float(group.groupby("seed")["attack_rate"].mean().max()),
            "mean_burst": float(group.groupby("seed")["mean_burst"].first().mean()),
            "return_mean": est["mean"],
            "ci_low": est["ci_low"],
            "ci_high": est["ci_high"],
            "per_seed": " ".join(f"{v:.1f}" for v in est["per_seed"]),
            "fall_rate": float(group["fell"].mean()),
            "median_fall_step": float(fell["length"].median()) if len(fell) else float("nan"),
        }
        for control in ("iid", "burst"):
            gain = paired_difference(returns, _matrix(group, f"{control}_return"), reps, seed)
            row |= {
                f"{control}_return_mean": float(group[f"{control}_return"].mean()),
                f"{control}_gain": gain["mean"],
                f"{control}_gain_low": gain["ci_low"],
                f"{control}_gain_high": gain["ci_high"],
                f"{control}_t_low": gain["t_low"],
                f"{control}_t_high": gain["t_high"],
                f"{control}_p_more_damage": gain["p_more_damage"],
                f"{control}_verdict": verdict(gain),
            }
        points.append(row)
    for target, group in episodes.groupby("target_rate", sort=True):
        ofa = group[group["method"] == "optimal_frame"]
        for rival in THRESHOLD_METHODS:
            other = group[group["method"] == rival]
            if ofa.empty or other.empty:
                continue
            gates, rivals = _matrix(ofa, "return"), _matrix(other, "return")
            if len(rivals) == 1:
                diffs = {rival: paired_difference(gates, rivals, reps, seed)}
            else:  # a rival with several runs (the TFA's Q′ fits): over all of them, then against each
                diffs = {rival: crossed_difference(gates, rivals, reps, seed)}
                for fit, row in zip(sorted(other["seed"].unique()), rivals, strict=True):
                    diffs[f"{rival}[fit={fit}]"] = paired_difference(gates, row, reps, seed)
            for name, diff in diffs.items():
                comparisons.append(
                    {
                        "target_rate": target,
                        "comparison": f"optimal_frame - {name}",
                        "gain": diff["mean"],
                        "ci_low": diff["ci_low"],
                        "ci_high": diff["ci_high"],
                        "t_low": diff["t_low"],
                        "t_high": diff["t_high"],
                        "p_more_damage": diff["p_more_damage"],
                        "verdict": verdict(diff),
                        "per_seed": " ".join(f"{v:+.1f}" for v in diff["per_seed"]),
                    }
                )
    return pd.DataFrame(points), pd.DataFrame(comparisons)


def rates_task(task: str, params: Params, data_dir: str | Path, out_dir: str | Path) -> pd.DataFrame:
    """The ``rates`` stage: search, train, evaluate, summarize; writes ``thresholds.json``,
    ``episodes.csv``, ``points.csv``, ``comparisons.csv`` and ``gates/<run>/`` to ``out_dir``."""
    out_dir = Path(out_dir)
    thresholds, runs = run_all(task, params, data_dir, out_dir)
    episodes = episode_table(task, runs)
    points, comparisons = summarize(episodes, params.evaluate.bootstrap_reps, params.seeds.timing_control)
    out_dir.mkdir(parents=True, exist_ok=True)
    gates = [{"target_rate": r["target_rate"], "seed": r["seed"], **r["gate"]} for r in runs if r["gate"]]
    write_json(out_dir / THRESHOLDS_FILE, {"task": task, "thresholds": thresholds, "gates": gates})
    atomic_save(out_dir / EPISODES_FILE, lambda p: episodes.to_csv(p, index=False))
    atomic_save(out_dir / POINTS_FILE, lambda p: points.to_csv(p, index=False))
    atomic_save(out_dir / COMPARISONS_FILE, lambda p: comparisons.to_csv(p, index=False))
    # Gates of an earlier grid (other targets or seeds) are no part of this one.
    current = {rate_gate_run(t, s) for t in params.rates.targets for s in params.rates.gate.train_seeds}
    for stale in (out_dir / GATES_DIR).iterdir():
        if stale.is_dir() and stale.name not in current:
            shutil.rmtree(stale)
    return points
