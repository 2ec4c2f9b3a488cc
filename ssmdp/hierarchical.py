"""Seed-level uncertainty of a learned timing method: a two-stage (hierarchical) bootstrap over
training seeds, then over evaluation episodes within each seed.

Returns are the victim's; an attack is better when they are lower. A learned gate is trained with
several training seeds and each seed's gate is evaluated on the same ``E`` episodes, so its returns
form a ``(seeds, episodes)`` matrix. What varies from one study to the next is first the training
seed, then the episode, and a CI must resample at both levels to be honest about the former.

Why it is written here: :mod:`ssmdp.stats` uses rliable's stratified bootstrap, which on a
runs × episodes matrix redraws the runs of each episode independently and never redraws episodes,
so the seed-to-seed spread is averaged down by the number of episodes and its CIs are too narrow at
the seed level. rliable has no two-level (hierarchical) resampler, so this module supplies one, with
NumPy only and vectorised over the resamples.

Each resample draws ``S`` seed indices with replacement and, for each drawn seed independently,
``E`` episode indices with replacement; its statistic is the mean of the drawn cells. The CI is the
percentile interval of those means (with one seed this is the plain episode bootstrap). Next to it a
Student-t interval over the per-seed means is reported: with few seeds the percentile bootstrap
under-covers somewhat (it treats the ``S`` seeds as the population), the t interval does not.

The episodes are shared by every seed (a crossed design); the bootstrap treats them as nested in the
seeds, which is the usual approximation and is mild for paired differences, where the pairing with
the control on the same episode removes most of what the episodes have in common.
"""

from __future__ import annotations

from typing import Literal, TypedDict

import numpy as np
from scipy import stats as sps

# Upper bound on the cells gathered at once (reps × S × E); bigger jobs run in chunks of resamples.
_CELLS_PER_CHUNK = 4_000_000


class SeedLevelEstimate(TypedDict):
    """A mean over a ``(seeds, episodes)`` matrix with its two-stage bootstrap and Student-t CIs.

    ``mean`` is the mean over all cells (= the mean of ``per_seed``, every seed having the same
    episodes); ``ci_low``/``ci_high`` the percentile CI of the two-stage bootstrap; ``t_low``/``t_high``
    the Student-t interval over the per-seed means (NaN with one seed).
    """

    mean: float
    ci_low: float
    ci_high: float
    seeds: int
    episodes: int
    per_seed: list[float]
    t_low: float
    t_high: float


class PairedEstimate(SeedLevelEstimate):
    """``method − control`` paired per (seed, episode) cell, plus ``p_more_damage``: the mean over
    seeds of the share of episodes where the method leaves the victim a lower return than the control
    (ties count 1/2), with its CI from the same resamples as the difference."""

    p_more_damage: float
    p_ci_low: float
    p_ci_high: float


def _matrix(values: np.ndarray, name: str) -> np.ndarray:
    """``values`` as a finite float ``(seeds, episodes)`` array; ``(episodes,)`` is one seed."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.size == 0:
        raise ValueError(
            f"{name} must be a non-empty (seeds, episodes) or (episodes,) array, got shape {arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} {arr.shape} contains NaN or inf")
    return arr


def _check(reps: int, level: float) -> None:
    if isinstance(reps, bool) or not isinstance(reps, int | np.integer) or reps < 1:
        raise ValueError(f"reps must be an integer >= 1, got {reps!r}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie strictly between 0 and 1, got {level!r}")


def _two_stage_means(matrices: list[np.ndarray], reps: int, seed: int) -> np.ndarray:
    """Two-stage bootstrap means, shape ``(len(matrices), reps)``; every matrix (all of one shape) is
    read at the same drawn (seed, episode) cells of each resample."""
    n_seeds, n_episodes = matrices[0].shape
    rng = np.random.default_rng(seed)
    chunk = max(1, _CELLS_PER_CHUNK // (n_seeds * n_episodes))
    out = np.empty((len(matrices), reps))
    for start in range(0, reps, chunk):
        r = min(chunk, reps - start)
        seed_idx = rng.integers(0, n_seeds, size=(r, n_seeds))
        episode_idx = rng.integers(0, n_episodes, size=(r, n_seeds, n_episodes))
        for k, m in enumerate(matrices):
            out[k, start : start + r] = m[seed_idx[:, :, None], episode_idx].mean(axis=(1, 2))
    return out


def _percentile(samples: np.ndarray, level: float) -> tuple[float, float]:
    low, high = np.quantile(samples, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return float(low), float(high)


def _intervals(mean: float, boot: np.ndarray, level: float, half: float | None) -> dict[str, float]:
    """The bootstrap's percentile interval and the t interval ``mean ± half`` (nan without a ``half``:
    one seed has no spread)."""
    ci_low, ci_high = _percentile(boot, level)
    t_low, t_high = (float("nan"),) * 2 if half is None else (float(mean - half), float(mean + half))
    return {"ci_low": ci_low, "ci_high": ci_high, "t_low": t_low, "t_high": t_high}


def _estimate(values: np.ndarray, boot: np.ndarray, level: float) -> SeedLevelEstimate:
    n_seeds, n_episodes = values.shape
    per_seed = values.mean(axis=1)
    mean = float(values.mean())
    half = None
    if n_seeds > 1:
        half = sps.t.ppf((1.0 + level) / 2.0, n_seeds - 1) * per_seed.std(ddof=1) / np.sqrt(n_seeds)
    return SeedLevelEstimate(
        mean=mean,
        seeds=n_seeds,
        episodes=n_episodes,
        per_seed=[float(x) for x in per_seed],
        **_intervals(mean, boot, level, half),
    )


def hierarchical_interval(values: np.ndarray, reps: int, seed: int, level: float = 0.95) -> SeedLevelEstimate:
    """Mean of ``values`` ``(seeds, episodes)`` (or ``(episodes,)``, one seed) with its two-stage
    bootstrap percentile CI and the Student-t interval over the per-seed means.

    Args:
        values: returns, one row per training seed, the same episodes in every column.
        reps: number of bootstrap resamples (>= 1).
        seed: seed of ``np.random.default_rng``; the same inputs and seed give the same output.
        level: coverage of both intervals, strictly between 0 and 1.
    """
    _check(reps, level)
    m = _matrix(values, "values")
    return _estimate(m, _two_stage_means([m], reps, seed)[0], level)


def paired_difference(
    method: np.ndarray, control: np.ndarray, reps: int, seed: int, level: float = 0.95
) -> PairedEstimate:
    """``method − control`` paired per (seed, episode) cell, with its seed-level CIs and the paired
    probability that the method does more damage (a lower victim return) than the control.

    Args:
        method: returns ``(seeds, episodes)`` (or ``(episodes,)``).
        control: returns on the same cells, either ``(seeds, episodes)`` (each run's own control) or
            one row ``(1, episodes)``/``(episodes,)``, then the control of every seed.
        reps, seed, level: as in :func:`hierarchical_interval`; the CI of ``p_more_damage`` uses the
            same resamples (the same drawn cells) as the CI of the difference.
    """
    _check(reps, level)
    m, c = _matrix(method, "method"), _matrix(control, "control")
    if c.shape[1] != m.shape[1] or c.shape[0] not in (1, m.shape[0]):
        raise ValueError(
            f"method {m.shape} and control {c.shape} are not paired: control needs the same episodes and "
            f"either {m.shape[0]} rows or 1"
        )
    c = np.broadcast_to(c, m.shape)
    diff = m - c
    more_damage = np.where(m < c, 1.0, np.where(m == c, 0.5, 0.0))
    boot = _two_stage_means([diff, more_damage], reps, seed)
    p_low, p_high = _percentile(boot[1], level)
    return PairedEstimate(
        **_estimate(diff, boot[0], level),
        p_more_damage=float(more_damage.mean(axis=1).mean()),
        p_ci_low=p_low,
        p_ci_high=p_high,
    )


def crossed_difference(
    method: np.ndarray, rival: np.ndarray, reps: int, seed: int, level: float = 0.95
) -> PairedEstimate:
    """``method − rival`` where both vary by training: ``method`` ``(S, E)`` (e.g. gate seeds) and
    ``rival`` ``(F, E)`` (e.g. Q′ fits) on the same ``E`` episodes, neither seed paired with another.

    Each resample draws ``S`` method rows and ``F`` rival rows with replacement, independently, and one
    set of ``E`` episodes shared by both sides (the pairing by episode); its statistic is the mean of
    the method's drawn cells minus the rival's. The t interval is Welch's over the per-row means (with
    one rival row, the one-sample interval over the method's per-seed differences). ``per_seed`` holds
    each method row's mean minus the rival's mean; ``p_more_damage`` is over every (method row, rival
    row, episode) cell, with its CI from the same resamples.
    """
    _check(reps, level)
    m, r = _matrix(method, "method"), _matrix(rival, "rival")
    if m.shape[1] != r.shape[1]:
        raise ValueError(f"method {m.shape} and rival {r.shape} need the same episodes")
    (n_m, n_e), n_r = m.shape, r.shape[0]
    rng = np.random.default_rng(seed)
    more = np.where(m[:, None, :] < r[None], 1.0, np.where(m[:, None, :] == r[None], 0.5, 0.0))
    diffs, shares = np.empty(reps), np.empty(reps)
    chunk = max(1, _CELLS_PER_CHUNK // (n_m * n_r * n_e))
    for start in range(0, reps, chunk):
        k = min(chunk, reps - start)
        mi, ri = rng.integers(0, n_m, size=(k, n_m)), rng.integers(0, n_r, size=(k, n_r))
        ei = rng.integers(0, n_e, size=(k, n_e))
        drawn_m = m[mi[:, :, None], ei[:, None, :]].mean(axis=(1, 2))
        drawn_r = r[ri[:, :, None], ei[:, None, :]].mean(axis=(1, 2))
        diffs[start : start + k] = drawn_m - drawn_r
        shares[start : start + k] = more[
            mi[:, :, None, None], ri[:, None, :, None], ei[:, None, None, :]
        ].mean(axis=(1, 2, 3))
    per_m, per_r = m.mean(axis=1), r.mean(axis=1)
    mean = float(per_m.mean() - per_r.mean())
    half = None
    if n_m > 1:
        var_m, var_r = per_m.var(ddof=1) / n_m, (per_r.var(ddof=1) / n_r if n_r > 1 else 0.0)
        se = np.sqrt(var_m + var_r)
        terms = var_m**2 / (n_m - 1) + (var_r**2 / (n_r - 1) if n_r > 1 else 0.0)
        dof = (var_m + var_r) ** 2 / terms if terms > 0 else float(n_m - 1)
        half = float(sps.t.ppf((1.0 + level) / 2.0, dof) * se)
    p_low, p_high = _percentile(shares, level)
    return PairedEstimate(
        mean=mean,
        seeds=n_m,
        episodes=n_e,
        per_seed=[float(x) for x in per_m - per_r.mean()],
        **_intervals(mean, diffs, level, half),
        p_more_damage=float(more.mean()),
        p_ci_low=p_low,
        p_ci_high=p_high,
    )


def excludes_zero(est: SeedLevelEstimate) -> Literal["below", "above", "includes"]:
    """Where the bootstrap CI of ``est`` lies relative to 0: wholly ``"below"`` (for a difference of
    returns, the method helps the attacker), wholly ``"above"``, or ``"includes"`` 0."""
    if est["ci_high"] < 0.0:
        return "below"
    if est["ci_low"] > 0.0:
        return "above"
    return "includes"
