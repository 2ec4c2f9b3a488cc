"""Per λ, the mean over seeds of each frontier run's best selection score, at two commits.

python experiments/frontier_selection/compare_runs.py <task> <commit A> <commit B>
"""

import io
import json
import subprocess
import sys

import pandas as pd

from ssmdp.frontier import FrontierRun
from ssmdp.layout import TaskDirs


def show(commit: str, path: str) -> str:
    return subprocess.check_output(["git", "show", f"{commit}:{path}"], text=True)


def best_scores(task: str, commit: str) -> pd.DataFrame:
    frontier = TaskDirs.of(task).frontier
    runs = pd.read_csv(io.StringIO(show(commit, (frontier / "runs.csv").as_posix())))
    rows = []
    for cost, seed in zip(runs.attack_cost, runs.seed, strict=True):
        run_dir = (frontier / "gates" / FrontierRun(cost, seed).name).as_posix()
        curve = pd.read_csv(io.StringIO(show(commit, f"{run_dir}/curve.csv")))
        best = curve.loc[curve.score.idxmin()]
        rows.append(
            {
                "attack_cost": cost,
                "seed": seed,
                "score": best.score,
                "rate": best.attack_rate,
                "step": int(best.timesteps),
                "last_step": int(curve.timesteps.max()),
                "selection_episodes": json.loads(show(commit, f"{run_dir}/metrics.json"))["selection"][
                    "episodes"
                ],
            }
        )
    return pd.DataFrame(rows)


task, a, b = sys.argv[1:4]
pd.set_option("display.width", 200)
scores = {commit: best_scores(task, commit) for commit in (a, b)}
for commit, d in scores.items():
    print(f"== {task} at {commit}: every run's best selection checkpoint")
    print(d.to_string(index=False))
table = pd.DataFrame({c: d.groupby("attack_cost").score.mean() for c, d in scores.items()})
print(f"== {task}: mean best selection score per λ (lower is better for the attacker)")
print(table.round(1).to_string())
