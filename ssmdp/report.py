"""Table 1 and Fig. 2 of the paper, from the evaluation summaries and β sweeps of every task."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import seaborn as sns

ROWS = {
    "none": "None",
    "optimal_attack": "Optimal Attack",
    "tentative_frame": "Tentative Frame Attack",
    "optimal_frame": "Optimal Frame Attack",
}


def read_paper_table(path: str | Path) -> pd.DataFrame:
    """The paper's Table 1 as transcribed in ``references/paper_table1.csv``."""
    return pd.read_csv(path, comment="#")


def _cell(s: dict, attacked: bool) -> str:
    text = f"{s['mean']:,.1f} ± {s['std']:,.1f}"
    return f"{text} (rate {s['attack_rate']:.3f})" if attacked else text


def table1(
    summaries: dict[str, dict[str, dict]], epsilon: dict[str, float], paper: pd.DataFrame
) -> tuple[str, pd.DataFrame]:
    """The paper's Table 1 layout: rows ε and the four methods, a column per task (ours and, where
    the paper has the task, the paper's). Each attack cell carries its attack rate.

    Returns the markdown table and a long CSV-ready frame (task, method, source, mean, std, …).
    """
    tasks = list(summaries)
    header = ["Adversary"]
    for task in tasks:
        header.append(f"{task} (ours)")
        if (paper["task"] == task).any():
            header.append(f"{task} (paper)")
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    eps_row = ["epsilon"]
    for task in tasks:
        eps_row.append(f"{epsilon[task]}")
        p = paper[paper["task"] == task]
        if len(p):
            eps_row.append(f"{p['epsilon'].iloc[0]}")
    lines.append("| " + " | ".join(eps_row) + " |")
    long = []
    for method, label in ROWS.items():
        row = [label]
        for task in tasks:
            s = summaries[task].get(method)
            row.append(_cell(s, method != "none") if s else "—")
            if s:
                long.append({"task": task, "method": method, "source": "ours", "epsilon": epsilon[task], **s})
            p = paper[(paper["task"] == task) & (paper["method"] == method)]
            if (paper["task"] == task).any():
                row.append(f"{p['mean'].iloc[0]:,.2f} ± {p['std'].iloc[0]:,.2f}" if len(p) else "—")
                if len(p):
                    long.append(
                        {
                            "task": task,
                            "method": method,
                            "source": "paper",
                            "epsilon": float(p["epsilon"].iloc[0]),
                            "mean": float(p["mean"].iloc[0]),
                            "std": float(p["std"].iloc[0]),
                        }
                    )
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n", pd.DataFrame(long)


def fig2(sweeps: dict[str, pd.DataFrame], summaries: dict[str, dict[str, dict]]) -> plt.Figure:
    """A panel per task: return vs. fraction of attacked steps — the TFA sweep (search episodes) as a
    curve; OA, TFA at β* and OFA (evaluation episodes) as points; the clean return as a line."""
    sns.set_theme(style="whitegrid", context="paper")
    tasks = list(sweeps)
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.6 * len(tasks), 3.2), squeeze=False)
    markers = {"optimal_attack": ("X", "tab:red"), "tentative_frame": ("o", "tab:blue"),
               "optimal_frame": ("*", "tab:green")}  # fmt: skip
    for ax, task in zip(axes[0], tasks, strict=True):
        sweep = sweeps[task][np.isfinite(sweeps[task]["beta"])].sort_values("attack_rate")
        sns.lineplot(data=sweep, x="attack_rate", y="return_mean", marker=".", ax=ax, color="tab:blue",
                     label="TFA β sweep (search)")  # fmt: skip
        ax.fill_between(sweep["attack_rate"], sweep["return_mean"] - sweep["return_std"],
                        sweep["return_mean"] + sweep["return_std"], alpha=0.15, color="tab:blue")  # fmt: skip
        s = summaries[task]
        ax.axhline(s["none"]["mean"], ls=":", c="k", label="clean")
        for method, (marker, color) in markers.items():
            if method in s:
                ax.scatter(s[method]["attack_rate"], s[method]["mean"], marker=marker, s=90, c=color,
                           zorder=5, label=ROWS[method])  # fmt: skip
        ax.set(title=task, xlabel="fraction of attacked steps", ylabel="return", xlim=(-0.03, 1.03))
        ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    return fig


def metrics(summaries: dict[str, dict[str, dict]]) -> dict:
    """Flat numbers for ``dvc metrics show``."""
    return {
        task: {m: {"mean": s["mean"], "attack_rate": s["attack_rate"]} for m, s in methods.items()}
        for task, methods in summaries.items()
    }


def write_report(params, data_dir: str | Path, results_dir: str | Path, paper_csv: str | Path):
    """The ``report`` stage: Table 1 (markdown, CSV), Fig. 2 (PNG) and ``metrics.json`` in ``results_dir``.

    Returns the markdown table and the figure.
    """
    from ssmdp.io import atomic_save, read_json, write_json

    data_dir, results_dir = Path(data_dir), Path(results_dir)
    tasks = params.frame_attack_tasks
    if not tasks:
        raise ValueError("frame_attack_tasks is empty: there is nothing to report")
    summaries = {t: read_json(data_dir / t / "evaluate" / "summary.json") for t in tasks}
    sweeps = {t: pd.read_csv(data_dir / t / "tentative" / "sweep.csv") for t in tasks}
    markdown, long = table1(summaries, params.epsilon, read_paper_table(paper_csv))
    figure = fig2(sweeps, summaries)
    results_dir.mkdir(parents=True, exist_ok=True)
    atomic_save(results_dir / "table1.md", lambda p: p.write_text(markdown))
    atomic_save(results_dir / "table1.csv", lambda p: long.to_csv(p, index=False))
    atomic_save(results_dir / "fig2.png", lambda p: figure.savefig(p, dpi=params.report.dpi, format="png"))
    write_json(results_dir / "metrics.json", metrics(summaries))
    return markdown, figure
