"""The common-rate comparison across tasks: its tables (markdown, CSV) and its figure, from every
task's ``data/<task>/rates/``."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
import seaborn as sns

from ssmdp.config import Params, RateToleranceSettings
from ssmdp.io import atomic_save, read_json
from ssmdp.layout import (
    COMPARISONS_FILE,
    EPISODES_FILE,
    FIG_RATES_FILE,
    POINTS_FILE,
    RATES_COMPARISONS_CSV,
    RATES_CSV,
    RATES_MD,
    SUMMARY_FILE,
    TaskDirs,
)
from ssmdp.rate_gate import within_tolerance
from ssmdp.rates import summarize
from ssmdp.report import VERDICTS

LABELS = {"tentative_frame": "TFA", "action_deviation": "action deviation", "optimal_frame": "OFA"}
COLORS = {"tentative_frame": "tab:blue", "action_deviation": "tab:orange", "optimal_frame": "tab:green"}


def _ci(low: float, high: float) -> str:
    return f"[{low:+,.0f}, {high:+,.0f}]"


def points_table(points: pd.DataFrame) -> str:
    """Every method at every target rate, against both of its controls (markdown)."""
    lines = [
        "| task | target | method | seeds | rate | return [CI] | per seed or fit | i.i.d. random | "
        "− i.i.d. [CI] | burst-matched (mean burst) | − burst-matched [CI] | P(more damage than it) | "
        "falls |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in points.itertuples():
        rate = f"{r.attack_rate:.3f}" if r.seeds == 1 else f"{r.attack_rate_min:.3f}–{r.attack_rate_max:.3f}"
        lines.append(
            f"| {r.task} | {r.target_rate:g} | {LABELS[r.method]} | {r.seeds} | {rate} | "
            f"{r.return_mean:,.0f} [{r.ci_low:,.0f}, {r.ci_high:,.0f}] | {_runs(r.per_seed, r.seeds)} | "
            f"{r.iid_return_mean:,.0f} | "
            f"{r.iid_gain:+,.0f} {_ci(r.iid_gain_low, r.iid_gain_high)} | "
            f"{r.burst_return_mean:,.0f} ({r.mean_burst:.1f}) | "
            f"{r.burst_gain:+,.0f} {_ci(r.burst_gain_low, r.burst_gain_high)} | "
            f"{r.burst_p_more_damage:.2f} | {r.fall_rate:.2f} |"
        )
    return "\n".join(lines) + "\n"


def _runs(per_seed: str, seeds: int) -> str:
    """The per-run returns of a point with several runs (gate seeds, Q′ fits); "—" for one run."""
    return " / ".join(f"{float(v):,.0f}" for v in str(per_seed).split()) if seeds > 1 else "—"


def rival_label(comparison: str) -> str:
    """``optimal_frame - tentative_frame[fit=1]`` → ``TFA fit 1``; over every fit, ``TFA`` alone."""
    rival = comparison.split(" - ")[1]
    method, _, fit = rival.partition("[fit=")
    return LABELS[method] + (f" fit {fit.rstrip(']')}" if fit else "")


def pooled_summary(
    params: Params, task: str, data_dir: str | Path
) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """``task``'s rates-stage episodes, with the TFA runs of the other Q′ fits beside fit 0's where the
    ``sarsa_fits`` stage ran for it, and their points and comparisons (:func:`ssmdp.rates.summarize`).
    Without other fits, the rates stage's own points and comparisons."""
    dirs = TaskDirs.of(task, data_dir)
    episodes = pd.read_csv(dirs.rates / EPISODES_FILE)
    if task not in params.sarsa_fits.tasks:
        return episodes, pd.read_csv(dirs.rates / POINTS_FILE), pd.read_csv(dirs.rates / COMPARISONS_FILE)
    episodes = pd.concat([episodes, pd.read_csv(dirs.sarsa_fits / EPISODES_FILE)], ignore_index=True)
    points, comparisons = summarize(episodes, params.evaluate.bootstrap_reps, params.seeds.timing_control)
    return episodes, points, comparisons


def every_step_table(
    points: pd.DataFrame, summaries: dict[str, dict], up_to_rate: float, tolerance: RateToleranceSettings
) -> str:
    """At each low target (≤ ``up_to_rate``), each task's most damaging timed attack whose mean
    evaluation rate meets the target, beside the Optimal Attack at every step and the clean victim
    (``summaries``: task → the evaluate stage's ``summary.json``, on the same evaluation episodes),
    and the share of the full-rate damage it does: (clean − timed) / (clean − OA)."""
    lines = [
        "| task | target | most damaging timed attack | rate | return [CI] | OA at every step | clean | "
        "share of OA's damage |",
        "|---|---|---|---|---|---|---|---|",
    ]
    low = points[points["target_rate"] <= up_to_rate]
    for (task, target), group in low.groupby(["task", "target_rate"], sort=False):
        methods = summaries[task]["methods"]
        clean, oa = methods["none"]["mean"], methods["optimal_attack"]["mean"]
        met = group[
            [
                within_tolerance(r, target, tolerance.absolute, tolerance.relative)
                for r in group["attack_rate"]
            ]
        ]
        if met.empty:
            lines.append(
                f"| {task} | {target:g} | none meets the rate | — | — | {oa:,.0f} | {clean:,.0f} | — |"
            )
            continue
        best = met.loc[met["return_mean"].idxmin()]
        share = (clean - best.return_mean) / (clean - oa)
        lines.append(
            f"| {task} | {target:g} | {LABELS[best.method]} | {best.attack_rate:.3f} | "
            f"{best.return_mean:,.0f} [{best.ci_low:,.0f}, {best.ci_high:,.0f}] | {oa:,.0f} | {clean:,.0f} | "
            f"{share:.2f} |"
        )
    return "\n".join(lines) + "\n"


def comparisons_table(comparisons: pd.DataFrame) -> str:
    """The OFA against each threshold method at every target rate, paired by episode (markdown)."""
    lines = [
        "| task | target | comparison | difference | bootstrap CI | t over seeds | P(more damage) "
        "| OFA does |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in comparisons.itertuples():
        lines.append(
            f"| {r.task} | {r.target_rate:g} | OFA − {rival_label(r.comparison)} | {r.gain:+,.0f} | "
            f"{_ci(r.ci_low, r.ci_high)} | {_ci(r.t_low, r.t_high)} | {r.p_more_damage:.2f} | "
            f"{VERDICTS[r.verdict]} |"
        )
    return "\n".join(lines) + "\n"


def figure(points: pd.DataFrame, per_seed: pd.DataFrame) -> plt.Figure:
    """A panel per task: return against the realized attack rate, each method's per-seed points
    beside its mean with the seed-level CI, and the runs' two controls."""
    sns.set_theme(style="whitegrid", context="paper")
    tasks = list(dict.fromkeys(points["task"]))
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        p, s = points[points["task"] == task], per_seed[per_seed["task"] == task]
        for method, color in COLORS.items():
            pm, sm = p[p["method"] == method], s[s["method"] == method]
            ax.scatter(sm["attack_rate"], sm["return"], s=9, color=color, alpha=0.45)
            yerr = [pm["return_mean"] - pm["ci_low"], pm["ci_high"] - pm["return_mean"]]
            ax.errorbar(pm["attack_rate"], pm["return_mean"], yerr=yerr, fmt="o-", ms=4, color=color,
                        label=LABELS[method])  # fmt: skip
        controls = s.groupby("target_rate")[["attack_rate", "iid_return", "burst_return"]].mean()
        ax.plot(controls["attack_rate"], controls["iid_return"], "x--", color="gray", label="i.i.d. random")
        ax.plot(controls["attack_rate"], controls["burst_return"], "+:", color="k", label="burst-matched")
        ax.set(title=task, xlabel="attack rate", ylabel="return (evaluation episodes)", xlim=(0, 0.8))
        ax.legend(fontsize=6)
    fig.tight_layout()
    return fig


def write_rates_report(params: Params, data_dir: str | Path, results_dir: str | Path):
    """``results_dir``'s ``rates.md``, ``rates.csv``, ``rates_comparisons.csv`` and ``fig_rates.png``
    from the rates stage of every task of ``rates.tasks``, with the TFA over its Q′ fits where the
    ``sarsa_fits`` stage ran (:func:`pooled_summary`). Returns the markdown and the figure."""
    tasks, dpi = params.rates.tasks, params.report.dpi
    pooled = {t: pooled_summary(params, t, data_dir) for t in tasks}
    points = pd.concat([pooled[t][1].assign(task=t) for t in tasks], ignore_index=True)
    comparisons = pd.concat([pooled[t][2].assign(task=t) for t in tasks], ignore_index=True)
    episodes = pd.concat([pooled[t][0].assign(task=t) for t in tasks])
    per_seed = episodes.groupby(["task", "method", "target_rate", "seed"], as_index=False)[
        ["attack_rate", "return", "iid_return", "burst_return"]
    ].mean()
    summaries = {t: read_json(TaskDirs.of(t, data_dir).evaluate / SUMMARY_FILE) for t in tasks}
    markdown = (
        every_step_table(points, summaries, params.rates.gate.long_runs.up_to_rate, params.rates.tolerance)
        + "\n"
        + points_table(points)
        + "\n"
        + comparisons_table(comparisons)
        + "\nReturns on the evaluation episodes, lower = more damage; the first table takes, at each "
        "low target, the method with the lowest mean return among those whose mean evaluation rate meets "
        "the target (its CI as below), and the OA and clean "
        "returns of the evaluate stage on the same episodes. CIs are seed-level: a two-stage "
        "bootstrap (training seeds, then episodes within a seed); with several seeds, also a t interval "
        "over the per-seed paired differences, and a verdict needs both to exclude 0. Each run's "
        "controls run at its own evaluation rate on the same episodes; the burst-matched one with its "
        "mean burst length measured on selection episodes. Falls: the share of episodes that end "
        "before the time limit. Where the TFA has several Q′ fits (seeds > 1), its CI resamples fits, "
        "then episodes, and OFA − TFA is given over the fits (gate seeds and fits resampled "
        "independently, episodes shared) and against each fit.\n"
    )
    figure_ = figure(points, per_seed)
    results_dir = Path(results_dir)
    atomic_save(results_dir / RATES_MD, lambda p: p.write_text(markdown))
    atomic_save(results_dir / RATES_CSV, lambda p: points.to_csv(p, index=False))
    atomic_save(results_dir / RATES_COMPARISONS_CSV, lambda p: comparisons.to_csv(p, index=False))
    atomic_save(results_dir / FIG_RATES_FILE, lambda p: figure_.savefig(p, dpi=dpi, format="png"))
    return markdown, figure_
