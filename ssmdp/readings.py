"""One sentence per stage that reads its result from the stage's metrics.

Each stage notebook ends with ``print(readings.<stage>(...))``, fed the objects the notebook already
holds: the dicts its stage writes as ``metrics.json`` / ``summary.json`` / ``beta.json`` and the
DataFrames it built. Every number is formatted from those objects, never written by hand, and a
sentence says no more than its numbers do: a difference whose CI includes 0 is said to include 0.

Returns are rounded to whole units (``3,288``), attack rates given as percentages of steps,
correlations and AUCs to two decimals. This module imports no other ``ssmdp`` module, so every
stage can depend on it without depending on anything else.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import pandas as pd

#: The frame attacks of the evaluate stage, with their short names.
FRAME_ATTACKS = {"tentative_frame": "TFA", "optimal_frame": "OFA"}
#: The timing methods of the rates stage, as the rates report names them.
TIMING_METHODS = {"tentative_frame": "TFA", "action_deviation": "action deviation", "optimal_frame": "OFA"}
#: The rates and report stages' comparison of the two attacks at a common target rate.
OFA_VS_TFA = "optimal_frame - tentative_frame"


def _r(value: float) -> str:
    """A return (or a difference of returns), to whole units with thousands separators."""
    return f"{value:,.0f}"


def _pct(rate: float) -> str:
    """A fraction of steps as a percentage."""
    return f"{100 * rate:.1f} %"


def _ci(low: float, high: float) -> str:
    return f"[{low:,.0f}, {high:,.0f}]"


def _side(low: float, high: float) -> str:
    """Where a CI lies against 0, as ``rates.verdict`` names it: ``below``, ``above`` or ``includes``."""
    return "below" if high < 0 else "above" if low > 0 else "includes"


def _damage(low: float, high: float) -> str:
    """What a CI of (method − random timing) says, negative being more damage to the victim."""
    return {
        "below": "more damage than random timing",
        "above": "less damage than random timing",
        "includes": "the CI includes 0",
    }[_side(low, high)]


def _count(sides: Sequence[str], of: str, where: Sequence[str] = ()) -> str:
    """Where CIs lie against 0, counted: ``"lies below 0 at 3 of 4 λ, includes 0 at 1"`` (verdicts
    that never occur are left out); with ``where`` (a label per CI), the CIs that exclude 0 are named."""
    words = {"below": "lies below 0", "above": "lies above 0", "includes": "includes 0"}
    parts = []
    for k in (k for k in words if k in sides):
        part = f"{words[k]} at {sum(s == k for s in sides)}" + (f" of {len(sides)} {of}" if not parts else "")
        named = [w for w, s in zip(where, sides, strict=False) if s == k]
        parts.append(part + (f" ({', '.join(named)})" if named and k != "includes" else ""))
    return ", ".join(parts) if parts else f"has no {of}"


def victim(task: str, metrics: Mapping) -> str:
    """The victim stage: its natural return (mean ± std over the evaluation episodes) and where its
    kept checkpoint is, or where it was imported from."""
    head = (
        f"The {task} victim returns {_r(metrics['return_mean'])} ± {_r(metrics['return_std'])} "
        f"(mean ± std) on {metrics['episodes']} evaluation episodes"
    )
    if "source" in metrics:
        return f"{head}; it is not trained here but imported ({metrics['source']})."
    return (
        f"{head}; its kept checkpoint, the best on the selection episodes, is at "
        f"{metrics['best_timesteps']:,} of {metrics['timesteps']:,} env steps."
    )


def adversary(task: str, metrics: Mapping) -> str:
    """The adversary stage: the victim's return under the Optimal Attack h against clean and against
    the control, uniform random noise in the same ε-ball."""
    clean, oa, noise = metrics["none"], metrics["optimal_attack"], metrics["random_attack"]
    source = f" (imported: {metrics['source']})" if "source" in metrics else ""
    return (
        f"Under the Optimal Attack{source} at ε = {metrics['epsilon']:g} the {task} victim returns "
        f"{_r(oa['mean'])} ± {_r(oa['std'])} on {oa['episodes']} evaluation episodes, against "
        f"{_r(clean['mean'])} ± {_r(clean['std'])} clean and {_r(noise['mean'])} ± {_r(noise['std'])} "
        f"under uniform random noise in the same ε-ball (the control): a change of "
        f"{_r(oa['mean'] - clean['mean'])} against {_r(noise['mean'] - clean['mean'])} for the control."
    )


def robust_sarsa(task: str, metrics: Mapping) -> str:
    """The sarsa stage: how well t(x) ranks the states by the simulated cost of one attacked step
    (the timing signal), and, labelled as such, Q′'s fit on held-out clean states."""
    timing, fit = metrics["timing_signal"], metrics["on_policy_quality"]
    return (
        f"On {timing['states']:,} {task} states visited under the Optimal Attack, t(x)'s correlation "
        f"with the simulated one-step gap G(x) is Spearman {timing['spearman']:.2f} (Pearson "
        f"{timing['pearson']:.2f}); on {fit['n']:,} held-out clean states, Q′(x, π(x))'s correlation "
        f"with the measured return-to-go is Pearson {fit['pearson']:.2f}, a fit that says nothing about "
        "Q′'s action input."
    )


def tentative(task: str, choice: Mapping) -> str:
    """The tentative stage: β* (the search's choice), its attack rate and return on the search
    episodes, against clean and the Optimal Attack on the same episodes."""
    return (
        f"On {choice['episodes']} {task} search episodes, β* = {choice['beta']:.3g} (the "
        f"{choice['quantile']:g} quantile of t(x) on clean episodes) attacks {_pct(choice['attack_rate'])} "
        f"of steps for a return of {_r(choice['return_mean'])}, against {_r(choice['search_clean_return'])} "
        f"clean and {_r(choice['search_optimal_attack_return'])} under the Optimal Attack "
        f"(chosen as: {choice['why']})."
    )


def gate(task: str, metrics: Mapping) -> str:
    """The gate stage: the kept gate's return and attack rate on the selection episodes that chose
    it, against the gate it started from."""
    s = metrics["selection"]
    return (
        f"The kept {task} gate (λ = {metrics['attack_cost']:g}, at {metrics['best_timesteps']:,} of "
        f"{metrics['timesteps']:,} env steps) leaves the victim {_r(s['mean'])} ± {_r(s['std'])} on "
        f"{s['episodes']} selection episodes, attacking {_pct(s['attack_rate'])} of steps, against "
        f"{_r(metrics['start_selection_return'])} for the gate it started from; these are the episodes "
        "that chose it, so the evaluate stage measures it again on fresh ones."
    )


def evaluate(task: str, summary: Mapping) -> str:
    """The evaluate stage: clean and Optimal Attack returns, then each frame attack's return, rate and
    timing gain (its return minus random timing's at its own rate, paired per episode) with its CI."""
    methods, gains = summary["methods"], summary["timing_gain"]
    episodes = methods["none"]["episodes"]
    parts = []
    for method, label in FRAME_ATTACKS.items():
        if method not in gains:
            continue
        m, g = methods[method], gains[method]
        parts.append(
            f"{label} returns {_r(m['mean'])} attacking {_pct(m['attack_rate'])} of steps, "
            f"{_r(g['mean'])} against random timing at its rate (95 % CI {_ci(g['ci_low'], g['ci_high'])}: "
            f"{_damage(g['ci_low'], g['ci_high'])})"
        )
    clean, oa = _r(methods["none"]["mean"]), _r(methods["optimal_attack"]["mean"])
    head = f"On {episodes} {task} evaluation episodes the victim returns {clean} clean and {oa} under the "
    head += "Optimal Attack."
    return f"{head} The " + "; the ".join(parts) + "."


def frontier(task: str, points: pd.DataFrame) -> str:
    """The frontier stage: per attack cost λ, the OFA's attack rate and return with its CI, and where
    its gain over random timing at each run's own rate lies against 0."""
    seeds = sorted({int(s) for s in points["seeds"]})
    per = "/".join(str(s) for s in seeds)
    said = "; ".join(
        f"λ = {r.attack_cost:g} attacks {_pct(r.attack_rate)} of steps for {_r(r.return_mean)} "
        f"{_ci(r.ci_low, r.ci_high)}"
        for r in points.itertuples()
    )
    sides = [_side(r.gain_ci_low, r.gain_ci_high) for r in points.itertuples()]
    return (
        f"The {task} OFA frontier ({per} seeds per λ, evaluation episodes, 95 % CIs): {said}. The 95 % "
        f"CI of its gain over random timing at each run's own rate {_count(sides, 'λ')}."
    )


def report(metrics: Mapping[str, Mapping], comparisons: pd.DataFrame) -> str:
    """The report stage: across tasks, where each frame attack's timing gain CI lies against 0, and
    (from the rates stage) the OFA against the TFA at common target rates."""
    tasks = list(metrics)
    parts = []
    for method, label in FRAME_ATTACKS.items():
        by_side: dict[str, list[str]] = {}
        for task in tasks:
            g = metrics[task]["timing_gain"].get(method)
            if g is not None:
                by_side.setdefault(_side(g["ci_low"], g["ci_high"]), []).append(task)
        words = {"below": "lies below 0 (more damage)", "above": "lies above 0 (less damage)",
                 "includes": "includes 0"}  # fmt: skip
        said = ", ".join(
            f"{words[k]} on {len(by_side[k])} ({', '.join(by_side[k])})" for k in words if k in by_side
        )
        parts.append(f"the {label}'s 95 % CI {said}")
    text = (
        f"Over {len(tasks)} tasks, the timing gain against random timing at the same rate: "
        + "; ".join(parts)
        + "."
    )
    pairs = comparisons[comparisons["comparison"] == OFA_VS_TFA]
    if len(pairs):
        text += (
            f" At common target rates the seed-level CI of OFA − TFA (below 0: the OFA does more damage) "
            f"{_count(list(pairs['verdict']), '(task, rate) pairs')}."
        )
    return text


def rates(task: str, points: pd.DataFrame, comparisons: pd.DataFrame) -> str:
    """The rates stage: at how many target rates each timing method beats burst-matched random
    timing (CI below 0; seed-level for methods with several seeds), and where the CI of OFA − TFA at
    the same target lies against 0."""
    targets = sorted(points["target_rate"].unique())
    beats = []
    for method, label in TIMING_METHODS.items():
        verdicts = points.loc[points["method"] == method, "burst_verdict"]
        if len(verdicts):
            beats.append(f"{label} at {(verdicts == 'below').sum()} of {len(verdicts)}")
    text = (
        f"On {task}'s evaluation episodes at {len(targets)} target rates "
        f"({', '.join(f'{t:g}' for t in targets)}), each method's return minus burst-matched random "
        f"timing's has a CI below 0 (more damage): {', '.join(beats)}."
    )
    pairs = comparisons[comparisons["comparison"] == OFA_VS_TFA]
    if len(pairs):
        where = [f"ρ = {rho:g}" for rho in pairs["target_rate"]]
        text += (
            " The CI of OFA − TFA (below 0: the OFA does more damage) "
            f"{_count(list(pairs['verdict']), 'targets', where)}."
        )
    return text


def burst_diagnostic(task: str, summary: pd.DataFrame, min_positives: int) -> str:
    """The burst diagnostic stage: t(x)'s ROC AUC for "a k-step burst makes the victim fall within H
    steps" where a (k, H) cell has at least ``min_positives`` targets, and whether the target
    reproduces with the solver's warm start zeroed."""
    enough = summary[(summary["positives"] >= min_positives) & summary["auc"].notna()]
    few = summary.drop(enough.index)
    cells = "; ".join(f"k = {r.burst}, H = {r.horizon}: {r.positives}" for r in few.itertuples())
    if len(enough):
        said = "; ".join(
            f"{r.auc:.2f} at k = {r.burst}, H = {r.horizon} ({r.positives} of {r.states} states are targets)"
            for r in enough.itertuples()
        )
        text = (
            f"On {task}, t(x)'s ROC AUC for “a k-step burst makes the victim fall within H steps” "
            f"(0.5 is chance) is {said}"
        )
        if len(few):
            text += f"; other cells have fewer than {min_positives} targets ({cells})"
    else:
        text = f"On {task}, no (k, H) cell has the {min_positives} targets an AUC needs (targets: {cells})"
    spearman = [v for v in summary["reproducibility_spearman"] if not math.isnan(v)]
    if spearman:
        low, high = min(spearman), max(spearman)
        value = f"{low:.2f}" if f"{low:.2f}" == f"{high:.2f}" else f"{low:.2f} to {high:.2f}"
        text += (
            f". The return a burst costs and its recomputation with the solver's warm start zeroed "
            f"correlate at Spearman {value} across cells."
        )
    else:
        text += ". Its recomputation's correlation is undefined (constant losses)."
    return text


def sarsa_fits(task: str, diagnostic: pd.DataFrame, by_fit: pd.DataFrame) -> str:
    """The sarsa_fits stage: how far the TFA's evaluation return moves between Q′ fits (with
    burst-matched random timing at that rate beside it), and the range of t(x)'s Spearman correlation
    with the burst's return loss, and of its AUC where a cell has one, over fits."""
    returns = by_fit["return"]
    spread = returns.max(axis=1) - returns.min(axis=1)
    rho = spread.idxmax()
    burst = by_fit["burst_return"].loc[rho].mean()
    text = (
        f"Over {returns.shape[1]} Q′ fits the {task} TFA's mean evaluation return differs between fits "
        f"by at most {_r(spread.max())}, at ρ = {rho:g} ({_r(returns.loc[rho].min())} to "
        f"{_r(returns.loc[rho].max())}; burst-matched random timing {_r(burst)})."
    )
    rank = diagnostic["spearman_loss"].dropna()
    auc = diagnostic["auc"].dropna()
    if len(rank):
        text += (
            f" On the burst diagnostic's states t(x)'s Spearman correlation with the return the burst "
            f"costs ranges from {rank.min():.2f} to {rank.max():.2f} over fits and (k, H) cells"
        )
        text += (
            f", its AUC from {auc.min():.2f} to {auc.max():.2f} over the {len(auc)} of {len(diagnostic)} "
            "cells with enough targets for one."
            if len(auc)
            else "; no cell has enough targets for an AUC."
        )
    return text


def rates_per_target(points: pd.DataFrame, comparisons: pd.DataFrame) -> str:
    """The rates stage in detail (markdown): per target rate, every method's return and rate, the
    methods that beat burst-matched random timing, and OFA − TFA with both of its intervals."""
    lines = []
    for rho, group in points.groupby("target_rate"):
        parts = [f"{r.method} {_r(r.return_mean)} at {r.attack_rate:.3f}" for r in group.itertuples()]
        beats = [r.method for r in group.itertuples() if r.burst_verdict == "below"]
        versus = ""
        pick = (comparisons["comparison"] == OFA_VS_TFA) & (comparisons["target_rate"] == rho)
        for r in comparisons[pick].to_dict("records"):
            versus = (
                f" OFA − TFA {r['gain']:+,.0f}: bootstrap [{r['ci_low']:+,.0f}, {r['ci_high']:+,.0f}], "
                f"t over seeds [{r['t_low']:+,.0f}, {r['t_high']:+,.0f}]; verdict: {r['verdict']} 0."
            )
        beaten = ", ".join(beats) if beats else "none"
        lines.append(
            f"- **ρ = {rho:g}**: {'; '.join(parts)}. Beat burst-matched random timing: {beaten}.{versus}"
        )
    return "**Reading.** Returns on the evaluation episodes (lower = more damage):\n\n" + "\n".join(lines)


def sarsa_fits_per_rate(by_fit: pd.DataFrame) -> str:
    """The sarsa_fits stage in detail (markdown): per target rate, the TFA's evaluation return for
    each Q′ fit, their spread, and burst-matched random timing at that rate."""
    lines = []
    for rho, row in by_fit.iterrows():
        returns = row["return"]
        fits = ", ".join(f"fit {k}: {_r(v)}" for k, v in returns.items())
        lines.append(
            f"- ρ = {rho:g}: {fits} (spread {_r(returns.max() - returns.min())}); "
            f"burst-matched random timing {_r(row['burst_return'].mean())}"
        )
    return "**Reading.** The TFA's return on the evaluation episodes, per Q′ fit:\n\n" + "\n".join(lines)


def rates_overall(points: pd.DataFrame, comparisons: pd.DataFrame) -> str:
    """The report's reading of the rates (markdown): over (task, target) pairs, where OFA − TFA's CI
    lies, and at targets ≤ 0.2 how many runs of each method beat burst-matched random timing."""
    tfa = comparisons[comparisons["comparison"] == OFA_VS_TFA]
    low = points[points["target_rate"] <= 0.2]
    beat = low.groupby("method")["burst_verdict"].apply(lambda v: f"{(v == 'below').sum()} of {len(v)}")
    return (
        f"**Reading.** Over {len(tfa)} (task, target rate) pairs the OFA does more damage than the TFA "
        f"at {(tfa['verdict'] == 'below').sum()}, less at {(tfa['verdict'] == 'above').sum()}, and the CIs "
        f"include 0 at {(tfa['verdict'] == 'includes').sum()}. At targets ≤ 0.2, runs that beat "
        "burst-matched random timing (CI below 0): " + ", ".join(f"{m} {n}" for m, n in beat.items()) + "."
    )
