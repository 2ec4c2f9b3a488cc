"""Table of confirm.py's results: each method's mean, and the paired per-episode difference of the
frame attacks from the Optimal Attack (mean ± standard error, median). Run from the repo root:

    python experiments/confirmation_episodes/summarize.py OUT   # the tasks confirm.py wrote there
"""

import sys
from pathlib import Path

import pandas as pd

here = Path(__file__).parent / sys.argv[1]
print("| task | clean | OA | TFA (rate) | OFA (rate) | TFA − OA | OFA − OA (median) |")
print("|---|---|---|---|---|---|---|")
for task in ("Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Ant-v5"):
    if not (here / task).is_dir():
        continue
    episodes = pd.read_csv(here / task / "episodes.csv")
    ret = episodes.pivot(index="seed", columns="method", values="return")
    rate = episodes.groupby("method")["attack_rate"].mean()
    n = len(ret)
    tfa, ofa = (ret[m] - ret["optimal_attack"] for m in ("tentative_frame", "optimal_frame"))
    print(
        f"| {task} ({n} ep.) | {ret['none'].mean():,.0f} | {ret['optimal_attack'].mean():,.1f} "
        f"| {ret['tentative_frame'].mean():,.1f} ({rate['tentative_frame']:.3f}) "
        f"| {ret['optimal_frame'].mean():,.1f} ({rate['optimal_frame']:.3f}) "
        f"| {tfa.mean():+.1f} ± {tfa.std() / n**0.5:.1f} "
        f"| {ofa.mean():+.1f} ± {ofa.std() / n**0.5:.1f} ({ofa.median():+.1f}) |"
    )
