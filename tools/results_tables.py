"""Print the README's result tables (markdown) from committed artefacts and nothing else.

    python tools/results_tables.py

The victim and adversary tables come from ``data/<task>/{victim,adversary}/metrics.json``, the
rate gates' dual ascent from ``data/<task>/rates/gates/*/costs.csv``, the released-victims table
from ``results/paper_victims.csv`` beside the paper's Table 1 (``references/paper_table1.csv``).
Table 1 itself is the report stage's ``results/table1.md``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from ssmdp.config import load_params
from ssmdp.layout import (
    COSTS_FILE,
    DATA,
    GATES_DIR,
    METRICS_FILE,
    PAPER_TABLE1_FILE,
    PAPER_VICTIMS_CSV,
    PARAMS_FILE,
    REFERENCES,
    RESULTS,
    TaskDirs,
    rate_gate_run,
)
from ssmdp.report import ROWS

ROOT = Path(__file__).resolve().parent.parent


def _load(task: str, stage: str) -> dict | None:
    path = getattr(TaskDirs.of(task, ROOT / DATA), stage) / METRICS_FILE
    return json.loads(path.read_text()) if path.is_file() else None


def _cell(summary: dict) -> str:
    return f"{summary['mean']:,.0f} ± {summary['std']:,.0f}"


def main() -> None:
    tasks = load_params(ROOT / PARAMS_FILE).tasks
    print("| task | return (50 ep.) | timesteps | kept at | wall (min) | env-steps/s |")
    print("|---|---|---|---|---|---|")
    for task in tasks:
        m = _load(task, "victim")
        if m:
            speed = (
                f"{m['env_steps_per_second']:,.0f}" if "env_steps_per_second" in m else m.get("source", "")
            )
            print(
                f"| {task} | {m['return_mean']:,.0f} ± {m['return_std']:,.0f} | {m['timesteps']:,} | "
                f"{m['best_timesteps']:,} | {m['wall_seconds'] / 60:.1f} | {speed} |"
            )
    print()
    print("| task | ε | clean | random attack | Optimal Attack | timesteps (all runs) | wall (min) |")
    print("|---|---|---|---|---|---|---|")
    for task in tasks:
        m = _load(task, "adversary")
        if m and "optimal_attack" in m:
            print(
                f"| {task} | {m['epsilon']} | {_cell(m['none'])} | {_cell(m['random_attack'])} | "
                f"{_cell(m['optimal_attack'])} | {m['timesteps']:,} | {m['wall_seconds'] / 60:.1f} |"
            )

    params = load_params(ROOT / PARAMS_FILE)
    print()
    dual_ascent_table(params.rates.tasks, params.rates.targets, params.rates.gate.train_seeds)

    released = ROOT / RESULTS / PAPER_VICTIMS_CSV
    if released.is_file():
        print()
        paper_victims_table(
            pd.read_csv(released), pd.read_csv(ROOT / REFERENCES / PAPER_TABLE1_FILE, comment="#")
        )


def dual_ascent_table(tasks: list[str], targets: list[float], seeds: list[int], last: int = 20) -> None:
    """Per task and target rate, over the rate gates' seeds: the attack rate of their last ``last``
    training rollouts and the attack cost λ the dual ascent ended at (``costs.csv``)."""
    print(f"| task | target | rollout rate, last {last} rollouts (seeds' range) | final λ (seeds' range) |")
    print("|---|---|---|---|")
    for task in tasks:
        gates = TaskDirs.of(task, ROOT / DATA).rates / GATES_DIR
        for rho in targets:
            costs = [pd.read_csv(gates / rate_gate_run(rho, s) / COSTS_FILE) for s in seeds]
            rates = [c["rollout_attack_rate"].tail(last).mean() for c in costs]
            final = [c["attack_cost"].iloc[-1] for c in costs]
            rate_span, cost_span = f"{min(rates):.3f}–{max(rates):.3f}", f"{min(final):.2f}–{max(final):.2f}"
            print(f"| {task} | {rho:g} | {rate_span} | {cost_span} |")


def paper_victims_table(ours: pd.DataFrame, paper: pd.DataFrame) -> None:
    """Zhang et al.'s released victims under every attack, here and in the paper's Table 1."""
    print("| task | method | released victim, here (rate) | paper's Table 1 |")
    print("|---|---|---|---|")
    for row in ours.itertuples():
        p = paper[(paper["task"] == row.task) & (paper["method"] == row.method)]
        theirs = f"{p['mean'].iloc[0]:,.1f} ± {p['std'].iloc[0]:,.1f}" if len(p) else "—"
        rate = f" ({row.attack_rate:.3f})" if row.method != "none" else ""
        print(f"| {row.task} | {ROWS[row.method]} | {row.mean:,.1f} ± {row.std:,.1f}{rate} | {theirs} |")


if __name__ == "__main__":
    main()
