"""How reproducible is the gap itself? Two computations of the same states' gaps (branches.py with
two batch sizes, so a different MuJoCo solver warm start), correlated at each horizon.

    python noise_floor.py <a.npz> <b.npz>
"""

import sys

import numpy as np
from scipy.stats import pearsonr, spearmanr

a, b = np.load(sys.argv[1]), np.load(sys.argv[2])
assert np.array_equal(a["x"], b["x"])
for horizon in (1, 2, 5, 10, 20, 50, 100, 200):
    discounts = float(a["gamma"]) ** np.arange(horizon)
    ga = (a["rewards1"][:, :horizon] - a["rewards2"][:, :horizon]) @ discounts
    gb = (b["rewards1"][:, :horizon] - b["rewards2"][:, :horizon]) @ discounts
    print(
        f"H {horizon:3d}: gap std {ga.std():.4f}  pearson {pearsonr(ga, gb).statistic:+.3f}"
        f"  spearman {spearmanr(ga, gb).statistic:+.3f}  median |gap| {np.median(np.abs(ga)):.4f}"
    )
