"""Uncertainty of attack results, from rliable: stratified-bootstrap CIs and probability of improvement.

Returns are the victim's; an attack is better when they are lower. A *timing gain* is a frame
attack's return minus random timing's at the same attack rate on the same episode seeds, paired per
episode, so negative gains mean the timing helps the attacker.

Scores are arrays of shape ``(runs, episodes)``: one row per training seed of the attack (a single
row where there is one), one column per evaluation episode, the same episodes in every row. CIs are
rliable's stratified bootstrap over the runs of each episode, with the mean over all cells as the
aggregate, so they cover both training seeds and episodes.
"""

from __future__ import annotations

from typing import TypedDict

import numpy as np


class Estimate(TypedDict):
    """A mean with its 95 % stratified-bootstrap CI (``n`` = runs × episodes)."""

    mean: float
    ci_low: float
    ci_high: float
    n: int


class Gain(Estimate):
    """A paired difference (method − control): mean, s.e. of the episode mean, CI, and
    ``p_better``: the probability that the method leaves the victim a lower return than the control."""

    se: float
    p_better: float


def _scores(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[None, :]
    if values.ndim != 2 or values.size == 0:
        raise ValueError(f"scores must be (runs, episodes) or (episodes,), got shape {values.shape}")
    if not np.isfinite(values).all():
        raise ValueError("scores contain NaN or inf")
    return values


def interval(values: np.ndarray, reps: int, seed: int) -> Estimate:
    """Mean of ``values`` ``(runs, episodes)`` with rliable's 95 % stratified-bootstrap CI.

    rliable stratifies over its second axis ("tasks") and resamples runs within each; the episodes
    play that role here, so every resample keeps every episode and redraws the training seeds. With
    one run the episodes themselves are resampled instead (the only variation there is). rliable
    draws its resamples from NumPy's global RNG, so that is seeded here (and put back after).
    """
    from rliable import library as rly

    scores = _scores(values)
    if scores.shape[0] == 1:  # one run: bootstrap over episodes
        scores = scores.T
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        point, cis = rly.get_interval_estimates({"x": scores}, lambda s: np.array([s.mean()]), reps=reps)
    finally:
        np.random.set_state(state)
    return Estimate(
        mean=float(point["x"][0]), ci_low=float(cis["x"][0, 0]), ci_high=float(cis["x"][1, 0]), n=scores.size
    )


def paired_gain(method: np.ndarray, control: np.ndarray, reps: int, seed: int) -> Gain:
    """``method − control`` paired per cell (same seeds), with its CI and ``p_better``.

    Args:
        method, control: returns ``(runs, episodes)`` (or ``(episodes,)``) on the same episodes.
            ``control`` may have one row, then it is the control of every run.
    """
    from rliable import metrics

    m, c = _scores(method), _scores(control)
    if c.shape[1] != m.shape[1] or c.shape[0] not in (1, m.shape[0]):
        raise ValueError(f"method {m.shape} and control {c.shape} are not paired")
    diff = m - c
    est = interval(diff, reps, seed)
    per_episode = diff.mean(axis=0)
    se = float(per_episode.std(ddof=1) / np.sqrt(len(per_episode))) if len(per_episode) > 1 else float("nan")
    # rliable's P(X > Y), on damage (−return): how often the method's episode hurts more than the
    # control's, all pairs of cells compared (not only same-seed pairs).
    p_better = float(metrics.probability_of_improvement((-m).reshape(-1, 1), (-c).reshape(-1, 1)))
    return Gain(**est, se=se, p_better=p_better)
