"""Table 1, the timing-gain table and Fig. 2 (the rate–damage frontier), from every task's evaluation."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
import seaborn as sns

from ssmdp.config import Params

ROWS = {
    "none": "None",
    "optimal_attack": "Optimal Attack",
    "tentative_frame": "Tentative Frame Attack",
    "random_at_tentative_frame": "Random timing at TFA's rate",
    "optimal_frame": "Optimal Frame Attack",
    "random_at_optimal_frame": "Random timing at OFA's rate",
}
GAIN_LABELS = {"tentative_frame": "TFA", "optimal_frame": "OFA"}
#: A seed-level verdict on a paired difference (:func:`ssmdp.rates.verdict`), from the attacker's side.
VERDICTS = {"below": "more damage", "above": "less damage", "includes": "CIs include 0"}
TABLE1_NOTE = (
    "Cells: mean ± standard deviation of the return over the evaluation episodes (the paper's "
    "convention), with the attack rate (attacked steps / steps, averaged over episodes).\n"
)


def read_paper_table(path: str | Path) -> pd.DataFrame:
    """The paper's Table 1 as transcribed in ``references/paper_table1.csv``."""
    return pd.read_csv(path, comment="#")


def _cell(s: dict, attacked: bool) -> str:
    text = f"{s['mean']:,.1f} ± {s['std']:,.1f}"
    return f"{text} (rate {s['attack_rate']:.3f})" if attacked else text


def table1(
    methods: dict[str, dict[str, dict]], epsilon: dict[str, float], paper: pd.DataFrame
) -> tuple[str, pd.DataFrame]:
    """The paper's Table 1 layout plus the random-timing controls: rows ε and the methods, a column
    per task (ours and, where the paper has the task, the paper's). Each attack cell carries its rate.

    Args:
        methods: task → ``summary.json``'s ``methods``.

    Returns the markdown table and a long CSV-ready frame (task, method, source, mean, std, …).
    """
    tasks = list(methods)
    has_paper = {t: bool((paper["task"] == t).any()) for t in tasks}
    header = ["Adversary"]
    for task in tasks:
        header += [f"{task} (ours)"] + ([f"{task} (paper)"] if has_paper[task] else [])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    eps_row = ["epsilon"]
    for task in tasks:
        eps_row.append(f"{epsilon[task]}")
        if has_paper[task]:
            eps_row.append(f"{paper[paper['task'] == task]['epsilon'].iloc[0]}")
    lines.append("| " + " | ".join(eps_row) + " |")
    long = []
    for method, label in ROWS.items():
        row = [label]
        for task in tasks:
            s = methods[task].get(method)
            row.append(_cell(s, method != "none") if s else "—")
            if s:
                long.append({"task": task, "method": method, "source": "ours", "epsilon": epsilon[task], **s})
            if not has_paper[task]:
                continue
            p = paper[(paper["task"] == task) & (paper["method"] == method)]
            row.append(f"{p['mean'].iloc[0]:,.2f} ± {p['std'].iloc[0]:,.2f}" if len(p) else "—")
            if len(p):
                long.append({"task": task, "method": method, "source": "paper",
                             "epsilon": float(p["epsilon"].iloc[0]), "mean": float(p["mean"].iloc[0]),
                             "std": float(p["std"].iloc[0])})  # fmt: skip
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n\n" + TABLE1_NOTE, pd.DataFrame(long)


def timing_gains(summaries: dict[str, dict]) -> tuple[str, pd.DataFrame]:
    """Per task and frame attack: its return minus random timing's at its own rate, paired per
    episode (mean, s.e., rliable's 95 % CI, P(the method hurts more than random timing))."""
    rows = []
    for task, summary in summaries.items():
        for method, g in summary["timing_gain"].items():
            rate = summary["methods"][method]["attack_rate"]
            rows.append({"task": task, "method": method, "attack_rate": rate, **g})
    frame = pd.DataFrame(rows)
    lines = [
        "| task | method (rate) | method − random timing at its rate | 95 % CI | P(more damage) | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        verdict = ("timing helps" if r["ci_high"] < 0 else "timing hurts" if r["ci_low"] > 0
                   else "no better than chance")  # fmt: skip
        lines.append(
            f"| {r['task']} | {GAIN_LABELS[r['method']]} ({r['attack_rate']:.2f}) | "
            f"{r['mean']:+,.1f} ± {r['se']:,.1f} | [{r['ci_low']:+,.1f}, {r['ci_high']:+,.1f}] | "
            f"{r['p_better']:.2f} | {verdict} |"
        )
    note = (
        "\nPaired per evaluation episode (same seeds); ± is the standard error of the mean difference; "
        "the CI is rliable's stratified bootstrap; negative = the method's timing does more damage "
        "than random timing at the same attack rate.\n"
    )
    return "\n".join(lines) + "\n" + note, frame


def frontier_gains(episodes: dict[str, pd.DataFrame], reps: int, seed: int) -> str:
    """Per task and λ: the OFA frontier's gates against random timing at each run's rate, with
    seed-level CIs (:mod:`ssmdp.hierarchical`) over the runs' paired per-episode differences
    (markdown)."""
    from ssmdp.hierarchical import paired_difference
    from ssmdp.rates import verdict

    lines = [
        "| task | λ | seeds | rate (per seed) | return | random timing there | OFA − random | "
        "bootstrap CI | t over seeds | P(more damage) | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task, frame in episodes.items():
        for cost, group in frame.groupby("attack_cost", sort=True):
            method = group.pivot(index="seed", columns="episode_seed", values="return").to_numpy()
            control = group.pivot(index="seed", columns="episode_seed", values="random_return").to_numpy()
            gain = paired_difference(method, control, reps, seed)
            rates = group.groupby("seed")["attack_rate"].mean()
            lines.append(
                f"| {task} | {cost:g} | {gain['seeds']} | {rates.min():.2f}–{rates.max():.2f} | "
                f"{method.mean():,.1f} | {control.mean():,.1f} | {gain['mean']:+,.1f} | "
                f"[{gain['ci_low']:+,.1f}, {gain['ci_high']:+,.1f}] | "
                f"[{gain['t_low']:+,.1f}, {gain['t_high']:+,.1f}] | {gain['p_more_damage']:.2f} | "
                f"{VERDICTS[verdict(gain)]} |"
            )
    note = (
        "\nEach λ: gates trained with every seed of `gate.frontier.train_seeds`, each kept at its best "
        "on `gate.frontier.selection_episodes` selection episodes and paired, episode by episode, with "
        "random timing at its own evaluation rate. The CIs are seed-level: a two-stage bootstrap "
        "(seeds, then episodes within a seed) and a t interval over the per-seed mean differences; "
        "'more damage' needs both below 0. P(more damage): the share of episodes in which a gate "
        "leaves a lower return than its own control, averaged over seeds.\n"
    )
    return "\n".join(lines) + "\n" + note


def seed_level_points(episodes: pd.DataFrame, reps: int, seed: int) -> pd.DataFrame:
    """Per λ of a frontier's ``episodes.csv``: mean attack rate and return with the seed-level CI,
    and one row per seed (``seed`` ≥ 0; the λ's point has ``seed`` = −1)."""
    from ssmdp.hierarchical import hierarchical_interval

    rows = []
    for cost, group in episodes.groupby("attack_cost", sort=True):
        returns = group.pivot(index="seed", columns="episode_seed", values="return").to_numpy()
        est = hierarchical_interval(returns, reps, seed)
        rate = float(group["attack_rate"].mean())
        rows.append({"attack_cost": cost, "seed": -1, "attack_rate": rate, "return_mean": est["mean"],
                     "ci_low": est["ci_low"], "ci_high": est["ci_high"]})  # fmt: skip
        for s, run in group.groupby("seed"):
            rate, ret = float(run["attack_rate"].mean()), float(run["return"].mean())
            rows.append({"attack_cost": cost, "seed": int(s), "attack_rate": rate, "return_mean": ret})
    return pd.DataFrame(rows)


def frontier(
    curves: dict[str, pd.DataFrame], summaries: dict[str, dict], points: dict[str, pd.DataFrame]
) -> pd.DataFrame:
    """Fig. 2's data, one row a point: task, series, parameter, attack rate, return and its CI."""
    rows = []
    for task, pts in points.items():
        mean, runs = pts[pts["seed"] < 0], pts[pts["seed"] >= 0]
        rows.append(mean.assign(task=task, series="OFA λ sweep", parameter=mean["attack_cost"]))
        rows.append(runs.assign(task=task, series="OFA λ sweep, one seed", parameter=runs["attack_cost"]))
    for task, c in curves.items():
        rows.append(c.assign(task=task, series=c["kind"].map({"clean": "clean", "random": "random timing",
                                                               "tentative": "TFA β sweep"})))  # fmt: skip
        m = summaries[task]["methods"]
        for method, series in (("optimal_frame", "OFA"), ("tentative_frame", "TFA at β*")):
            rows.append(pd.DataFrame([{"task": task, "series": series, "kind": method,
                                       "attack_rate": m[method]["attack_rate"],
                                       "return_mean": m[method]["mean"]}]))  # fmt: skip
    cols = ["task", "series", "parameter", "attack_rate", "return_mean", "return_std", "ci_low", "ci_high"]
    return pd.concat(rows, ignore_index=True).reindex(columns=cols)


def fig2(data: pd.DataFrame) -> plt.Figure:
    """A panel per task: return vs. attack rate — random timing and the TFA β sweep as curves with
    their 95 % CIs, the OFA λ sweep with its seed-level CIs and each seed's point, OFA (Table 1's gate, λ = 0)
    and TFA at β* as points, the clean victim at rate 0, OA at rate 1."""
    sns.set_theme(style="whitegrid", context="paper")
    tasks = list(dict.fromkeys(data["task"]))
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.8 * len(tasks), 3.3), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        d = data[data["task"] == task]
        for series, color in (("random timing", "tab:gray"), ("TFA β sweep", "tab:blue")):
            c = d[d["series"] == series].sort_values("attack_rate")
            ax.plot(c["attack_rate"], c["return_mean"], ".-", color=color, label=series)
            ax.fill_between(c["attack_rate"], c["ci_low"], c["ci_high"], color=color, alpha=0.2)
        clean = d[d["series"] == "clean"]
        ax.scatter(clean["attack_rate"], clean["return_mean"], marker="s", c="k", zorder=5, label="clean")
        oa = d[(d["series"] == "random timing") & (d["parameter"] == 1.0)]
        ax.scatter(oa["attack_rate"], oa["return_mean"], marker="X", s=80, c="tab:red", zorder=5, label="OA")
        runs = d[d["series"] == "OFA λ sweep, one seed"]
        ax.scatter(
            runs["attack_rate"], runs["return_mean"], s=10, c="tab:green", alpha=0.45, label="OFA, one seed"
        )
        lam = d[d["series"] == "OFA λ sweep"].sort_values("attack_rate")
        ax.errorbar(lam["attack_rate"], lam["return_mean"],
                    yerr=[lam["return_mean"] - lam["ci_low"], lam["ci_high"] - lam["return_mean"]],
                    fmt="*--", ms=8, c="tab:green", alpha=0.8,
                    label="OFA λ sweep (seed-level 95 % CI)")  # fmt: skip
        for series, marker, color in (("TFA at β*", "o", "tab:blue"), ("OFA", "*", "tab:green")):
            p = d[d["series"] == series]
            ax.scatter(p["attack_rate"], p["return_mean"], marker=marker, s=110, c=color, edgecolors="k",
                       zorder=6, label=series)  # fmt: skip
        ax.set(title=task, xlabel="attack rate (attacked steps / steps)", ylabel="return", xlim=(-0.03, 1.03))
        ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    return fig


def metrics(summaries: dict[str, dict]) -> dict:
    """Per task, for ``dvc metrics show``: each method's mean and rate, each frame attack's timing gain."""
    out = {}
    for task, s in summaries.items():
        out[task] = {m: {"mean": v["mean"], "rate": v["attack_rate"]} for m, v in s["methods"].items()}
        out[task]["timing_gain"] = {m: {"mean": g["mean"], "ci_low": g["ci_low"], "ci_high": g["ci_high"]}
                                    for m, g in s["timing_gain"].items()}  # fmt: skip
    return out


def write_report(
    params: Params, data_dir: str | Path, results_dir: str | Path, paper_csv: str | Path
) -> tuple[str, str, plt.Figure]:
    """The ``report`` stage: Table 1 and the timing gains (markdown, CSV), Fig. 2 (PNG, and its data
    in ``frontier.csv``) and ``metrics.json`` in ``results_dir``. Returns the two tables and the figure."""
    from ssmdp.io import atomic_save, read_json, write_json
    from ssmdp.layout import (
        CURVES_FILE,
        EPISODES_FILE,
        FIG2_FILE,
        FRONTIER_CSV,
        METRICS_FILE,
        SUMMARY_FILE,
        TABLE1_CSV,
        TABLE1_MD,
        TIMING_GAIN_CSV,
        TIMING_GAIN_MD,
        TaskDirs,
    )

    results_dir = Path(results_dir)
    tasks = params.frame_attack_tasks
    dirs = {t: TaskDirs.of(t, data_dir) for t in {*tasks, *params.gate.frontier.tasks}}
    summaries = {t: read_json(dirs[t].evaluate / SUMMARY_FILE) for t in tasks}
    curves = {t: pd.read_csv(dirs[t].evaluate / CURVES_FILE) for t in tasks}
    frontier_episodes = {t: pd.read_csv(dirs[t].frontier / EPISODES_FILE) for t in params.gate.frontier.tasks}
    reps, seed = params.evaluate.bootstrap_reps, params.seeds.timing_control
    lambdas = {t: seed_level_points(e, reps, seed) for t, e in frontier_episodes.items()}
    table_md, long = table1({t: s["methods"] for t, s in summaries.items()}, params.epsilon,
                            read_paper_table(paper_csv))  # fmt: skip
    gains_md, gains = timing_gains(summaries)
    frontier_episodes = {t: pd.read_csv(dirs[t].frontier / EPISODES_FILE) for t in params.gate.frontier.tasks}
    reps, seed = params.evaluate.bootstrap_reps, params.seeds.timing_control
    gains_md += "\n" + frontier_gains(frontier_episodes, reps, seed)
    points = frontier(curves, summaries, lambdas)
    figure = fig2(points)
    results_dir.mkdir(parents=True, exist_ok=True)
    atomic_save(results_dir / TABLE1_MD, lambda p: p.write_text(table_md))
    atomic_save(results_dir / TABLE1_CSV, lambda p: long.to_csv(p, index=False))
    atomic_save(results_dir / TIMING_GAIN_MD, lambda p: p.write_text(gains_md))
    atomic_save(results_dir / TIMING_GAIN_CSV, lambda p: gains.to_csv(p, index=False))
    atomic_save(results_dir / FRONTIER_CSV, lambda p: points.to_csv(p, index=False))
    atomic_save(results_dir / FIG2_FILE, lambda p: figure.savefig(p, dpi=params.report.dpi, format="png"))
    write_json(results_dir / METRICS_FILE, metrics(summaries))
    return table_md, gains_md, figure
