"""The burst diagnostic's report: per task, t(x)'s AUC for the states where a burst makes the victim
fall and whether that target reproduces, and each Q′ fit scored on the same states."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ssmdp.burst_diagnostic import MIN_POSITIVES
from ssmdp.config import Params
from ssmdp.io import atomic_save
from ssmdp.layout import BURST_DIAGNOSTIC_MD, DIAGNOSTIC_FILE, DIAGNOSTIC_SUMMARY_FILE, TaskDirs


def write_burst_diagnostic_report(params: Params, data_dir: str | Path, results_dir: str | Path) -> str:
    """``results_dir``'s burst-diagnostic table from every task of ``burst_diagnostic.tasks`` and the
    Q′ fits of every task of ``sarsa_fits.tasks`` (markdown, also returned)."""
    summaries = {
        t: pd.read_csv(TaskDirs.of(t, data_dir).burst_diagnostic / DIAGNOSTIC_SUMMARY_FILE)
        for t in params.burst_diagnostic.tasks
    }
    fits = {
        t: pd.read_csv(TaskDirs.of(t, data_dir).sarsa_fits / DIAGNOSTIC_FILE) for t in params.sarsa_fits.tasks
    }
    text = burst_diagnostic_table(summaries, fits)
    atomic_save(Path(results_dir) / BURST_DIAGNOSTIC_MD, lambda p: p.write_text(text))
    return text


def burst_diagnostic_table(
    summaries: dict[str, pd.DataFrame], fits: dict[str, pd.DataFrame] | None = None
) -> str:
    """Per task, burst length k and horizon H: t(x)'s ROC AUC for "a k-step burst here makes the
    victim fall within H steps and no burst does not", and whether that target reproduces; with
    ``fits`` (the ``sarsa_fits`` stage's ``diagnostic.csv`` per task), each Q′ fit's AUC and Spearman
    correlation on the same states (markdown)."""
    lines = [
        "| task | k | H | states | targets | AUC of t(x) | return lost: t's top 5 % | rest | "
        "reproduces (Spearman) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task, d in summaries.items():
        for r in d.itertuples():
            auc = _auc_cell(r.auc, r.positives)
            lines.append(
                f"| {task} | {r.burst} | {r.horizon} | {r.states} | {r.positives} | {auc} | "
                f"{r.loss_top5:+,.1f} | {r.loss_rest:+,.1f} | {r.reproducibility_spearman:.3f} |"
            )
    note = (
        "\nStates of `seeds.sarsa_diagnostic` episodes, half under the TFA at β*, half clean; from each, "
        "h for k steps or not, then both branches go on as the TFA. Return lost: the no-burst branch's "
        "return over H steps minus the burst branch's. Reproduces: the Spearman correlation of the "
        "return lost with its recomputation with the solver's warm start zeroed. An AUC is given where "
        f"at least {MIN_POSITIVES} states are targets.\n"
    )
    return "\n".join(lines) + "\n" + note + (_fits_table(fits) if fits else "")


def _auc_cell(value: float, positives: int) -> str:
    if positives < MIN_POSITIVES or pd.isna(value):
        return f"— ({positives} < {MIN_POSITIVES} targets)"
    return f"{value:.2f}"


def _fits_table(fits: dict[str, pd.DataFrame]) -> str:
    """Per task, Q′ fit, k and H: t(x)'s AUC on the diagnostic's states and its Spearman correlation
    with the return the burst costs (markdown)."""
    lines = [
        "\n| task | Q′ fit | k | H | targets | AUC of t(x) | Spearman of t(x) with the return lost |",
        "|---|---|---|---|---|---|---|",
    ]
    for task, d in fits.items():
        for r in d.itertuples():
            lines.append(
                f"| {task} | {r.fit} | {r.burst} | {r.horizon} | {r.positives} | "
                f"{_auc_cell(r.auc, r.positives)} | {r.spearman_loss:+.3f} |"
            )
    note = (
        "\nEvery Q′ fit scored on the same states and branches (those of fit 0's TFA): only t(x) "
        "changes. The Spearman correlation exists where falls are rare.\n"
    )
    return "\n".join(lines) + "\n" + note
