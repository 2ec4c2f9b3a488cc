"""Fit Q(x, a) to the H-step returns of paired branches and measure t = Q(x, π(x)) − Q(x, π(x + δ))
against the simulated gap G on other states.

    python fit_paired.py <train.npz> <test.npz> <pair weight> <iterations> <horizon>

The return of a branch is its discounted reward over the first <horizon> steps (branches.py).
"""

import sys

import numpy as np
import torch
from scipy.stats import pearsonr, spearmanr

from ssmdp.sarsa import QNetwork

torch.set_num_threads(1)
train, test = np.load(sys.argv[1]), np.load(sys.argv[2])
w, iterations, horizon = float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
torch.manual_seed(0)
rng = np.random.default_rng(0)


def returns(data, which):
    return data[f"rewards{which}"][:, :horizon] @ (float(data["gamma"]) ** np.arange(horizon))


def t_(a):
    return torch.as_tensor(np.asarray(a, np.float32))


x, a1, a2 = t_(train["x"]), t_(train["a1"]), t_(train["a2"])
scale = float(np.abs(returns(train, 1)).mean())
r1, r2 = t_(returns(train, 1) / scale), t_(returns(train, 2) / scale)
q = QNetwork(x.shape[1], a1.shape[1], [128, 128])
opt = torch.optim.Adam(q.parameters(), lr=1e-3)
for step in range(iterations):
    i = torch.as_tensor(rng.integers(0, len(x), 512))
    q1, q2 = q(x[i], a1[i]), q(x[i], a2[i])
    loss = ((q1 - r1[i]) ** 2).mean() + ((q2 - r2[i]) ** 2).mean() + w * (((q1 - q2) - (r1[i] - r2[i])) ** 2).mean()
    opt.zero_grad()
    loss.backward()
    opt.step()


def gap_of(data):
    with torch.no_grad():
        return scale * (q(t_(data["x"]), t_(data["a1"])) - q(t_(data["x"]), t_(data["a2"]))).numpy()


for name, data in (("train", train), ("test", test)):
    t, g = gap_of(data), returns(data, 1) - returns(data, 2)
    v = scale * q(t_(data["x"]), t_(data["a1"])).detach().numpy()
    print(
        f"H {horizon} w {w} {name}: pearson {pearsonr(t, g).statistic:+.3f} spearman {spearmanr(t, g).statistic:+.3f}"
        f" t std {t.std():.3f} G std {g.std():.3f}  value pearson {pearsonr(v, returns(data, 1)).statistic:.3f}",
        flush=True,
    )
