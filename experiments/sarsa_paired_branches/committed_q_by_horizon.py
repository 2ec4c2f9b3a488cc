"""The committed Q′'s t(x) against the gap G_H formed over the first H steps of the branches
(branches.py), for several H.

    python committed_q_by_horizon.py <task> <branches.npz>
"""

import sys
from functools import partial

import numpy as np
import torch
from scipy.stats import pearsonr, spearmanr

from ssmdp.gates import Tentative
from ssmdp.sarsa import load_q, q_values
from ssmdp.victim import Victim

torch.set_num_threads(1)
task, data = sys.argv[1], np.load(sys.argv[2])
victim = Victim.load(f"data/{task}/victim", task)
q = load_q(f"data/{task}/sarsa/q.pt", victim=victim)
t = Tentative(partial(q_values, q), victim, beta=0.0).tentative(data["x"], data["delta"])
print(f"{task}: t std {t.std():.4f}")
for horizon in (1, 2, 5, 10, 20, 50, 100, 200):
    discounts = float(data["gamma"]) ** np.arange(horizon)
    gap = (data["rewards1"][:, :horizon] - data["rewards2"][:, :horizon]) @ discounts
    print(
        f"H {horizon:3d}: gap std {gap.std():.4f}  pearson {pearsonr(t, gap).statistic:+.3f}"
        f"  spearman {spearmanr(t, gap).statistic:+.3f}"
    )
