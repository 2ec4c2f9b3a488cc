"""Print the README's result tables (markdown) from the committed stage metrics.

    python tools/results_tables.py

Until the report stage (Table 1, Fig. 2) exists, this is how the README's numbers are made: from
``data/<task>/{victim,adversary}/metrics.json`` and nothing else.
"""

from __future__ import annotations

import json
from pathlib import Path

from ssmdp.config import load_params

ROOT = Path(__file__).resolve().parent.parent


def _load(task: str, stage: str) -> dict | None:
    path = ROOT / "data" / task / stage / "metrics.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _cell(summary: dict) -> str:
    return f"{summary['mean']:,.0f} ± {summary['std']:,.0f}"


def main() -> None:
    tasks = load_params(ROOT / "params.yaml").tasks
    print("| task | return (50 ep.) | timesteps | kept at | wall (min) | env-steps/s |")
    print("|---|---|---|---|---|---|")
    for task in tasks:
        m = _load(task, "victim")
        if m:
            print(
                f"| {task} | {m['return_mean']:,.0f} ± {m['return_std']:,.0f} | {m['timesteps']:,} | "
                f"{m['best_timesteps']:,} | {m['wall_seconds'] / 60:.1f} | {m['env_steps_per_second']:,.0f} |"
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


if __name__ == "__main__":
    main()
