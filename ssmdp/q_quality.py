"""How well a fitted Q′ tracks the victim's measured returns on its own clean transitions.

This is the sarsa stage's on-policy check (``on_policy_quality`` in its metrics): Q′(x, π(x))
against the discounted return-to-go G actually collected, on the states where G is a fair target.
It says nothing about Q′ at perturbed actions; :mod:`ssmdp.timing_signal` measures that.
"""

from __future__ import annotations

import numpy as np

from ssmdp.sarsa import QNetwork, Transitions, q_values

#: comparable_states leaves out the states of a truncated episode whose missing tail (the reward after the
#: time limit) would weigh more than this share of their return-to-go.
TRUNCATION_TAIL = 0.01


def returns_to_go(transitions: Transitions, gamma: float) -> np.ndarray:
    """Discounted return-to-go of each row within its episode (0 after the episode's last step)."""
    out = np.zeros(len(transitions))
    ends = transitions.episode_ends()
    g = 0.0
    for i in range(len(transitions) - 1, -1, -1):
        g = transitions.reward[i] + (0.0 if ends[i] else gamma * g)
        out[i] = g
    return out


def _truncation_horizon(gamma: float, horizon: int | None) -> int:
    if not 0 < gamma < 1:
        raise ValueError(f"gamma must be in (0, 1), got {gamma}")
    if horizon is None:
        return int(np.ceil(np.log(TRUNCATION_TAIL) / np.log(gamma)))
    if horizon < 0:
        raise ValueError(f"horizon must be >= 0, got {horizon}")
    return horizon


def comparable_states(transitions: Transitions, gamma: float, horizon: int | None = None) -> np.ndarray:
    """Mask of the states whose measured discounted return-to-go G is a fair target for Q′.

    The data are the victim's own deterministic transitions, so Q′(x, π(x)) = Q′(x, action). G of a
    truncated episode misses the reward after the time limit, about γ^k of the return k steps before
    it, while Q′ (which bootstraps through truncations) does not; so the last ``horizon`` steps of
    every truncated episode are left out. The default, ⌈ln(TRUNCATION_TAIL) / ln γ⌉ (459 for γ = 0.99),
    keeps that bias under 1 %: dropping only 1/(1 − γ) steps would leave up to e⁻¹ ≈ 37 % at the
    boundary, which on a victim that never falls swamps Q′'s own error. Terminated episodes are kept
    whole; an episode counts as truncated if its last row is not terminal.
    """
    horizon = _truncation_horizon(gamma, horizon)
    keep = np.ones(len(transitions), dtype=bool)
    ends = np.flatnonzero(transitions.episode_ends())
    starts = np.concatenate([[0], ends[:-1] + 1])
    for start, end in zip(starts, ends, strict=True):
        if not transitions.terminal[end]:
            keep[max(start, end + 1 - horizon) : end + 1] = False
    return keep


def q_comparison(
    q: QNetwork, transitions: Transitions, gamma: float, horizon: int | None = None
) -> tuple[np.ndarray, np.ndarray, int]:
    """Q′(x, π(x)) and the measured discounted return-to-go G (both float64) on the
    :func:`comparable_states` of ``transitions``, and the ``horizon`` used."""
    horizon = _truncation_horizon(gamma, horizon)
    keep = comparable_states(transitions, gamma, horizon)
    if keep.sum() < 2:
        raise ValueError(
            f"q_comparison: only {keep.sum()} states left after dropping the last {horizon} steps of "
            "truncated episodes; collect longer or more episodes"
        )
    pred = q_values(q, transitions.x[keep], transitions.action[keep]).astype(np.float64)
    return pred, returns_to_go(transitions, gamma)[keep], horizon


def quality_of(pred: np.ndarray, g: np.ndarray, horizon: int) -> dict:
    """How well Q′(x, π(x)) tracks the measured return-to-go G, from a :func:`q_comparison`:
    ``pearson`` and ``spearman`` correlation, ``mae`` = mean |Q′ − G|, ``bias`` = mean (Q′ − G),
    ``n`` = states compared, and the ``horizon`` used."""
    return {
        "pearson": pearson(pred, g),
        "spearman": pearson(ranks(pred), ranks(g)),
        "mae": float(np.abs(pred - g).mean()),
        "bias": float((pred - g).mean()),
        "n": len(pred),
        "horizon": int(horizon),
    }


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    denom = np.sqrt((a * a).sum() * (b * b).sum())
    return float((a * b).sum() / denom) if denom > 0 else float("nan")


def ranks(v: np.ndarray) -> np.ndarray:
    """Ranks from 0, ties sharing their mean rank (as Spearman's coefficient needs)."""
    _, inverse, counts = np.unique(v, return_inverse=True, return_counts=True)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return (first + (counts - 1) / 2)[inverse]
