"""The two-stage (seeds, then episodes) bootstrap: known answers on constructed matrices, its width
where seeds differ (against rliable's stratified bootstrap and an episode-only bootstrap), its coverage
under a known two-level model, and the paired probability of more damage."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy import stats as sps

from ssmdp.hierarchical import crossed_difference, excludes_zero, hierarchical_interval, paired_difference


def episode_only(values: np.ndarray, reps: int, seed: int) -> tuple[float, float]:
    """The naive CI: resample episodes (columns), keep every seed."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, values.shape[1], size=(reps, values.shape[1]))
    low, high = np.quantile(values[:, idx].mean(axis=(0, 2)), [0.025, 0.975])
    return float(low), float(high)


def offsets(seed_means, episodes: int = 50, noise: float = 5.0, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.asarray(seed_means, dtype=float)[:, None] + rng.normal(0.0, noise, (len(seed_means), episodes))


def test_constant_matrix_collapses_to_the_constant():
    est = hierarchical_interval(np.full((4, 10), 3.25), reps=200, seed=0)
    assert est["mean"] == est["ci_low"] == est["ci_high"] == pytest.approx(3.25)
    assert est["t_low"] == pytest.approx(3.25) and est["t_high"] == pytest.approx(3.25)
    assert est["seeds"] == 4 and est["episodes"] == 10 and est["per_seed"] == [3.25] * 4


def test_mean_and_per_seed_means_and_t_interval_by_hand():
    values = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [10.0, 10.0, 13.0]])
    est = hierarchical_interval(values, reps=100, seed=0)
    assert est["per_seed"] == pytest.approx([2.0, 5.0, 11.0])
    assert est["mean"] == pytest.approx(6.0)
    half = sps.t.ppf(0.975, 2) * np.std([2.0, 5.0, 11.0], ddof=1) / np.sqrt(3)
    assert (est["t_low"], est["t_high"]) == pytest.approx((6.0 - half, 6.0 + half))
    # a percentile CI of means of drawn cells cannot leave the range of the cells
    assert values.min() <= est["ci_low"] <= est["mean"] <= est["ci_high"] <= values.max()


def test_same_seed_same_output_other_seed_other_output():
    values = offsets([746, 722, 918])
    a = hierarchical_interval(values, reps=500, seed=7)
    assert a == hierarchical_interval(values, reps=500, seed=7)
    assert a != hierarchical_interval(values, reps=500, seed=8)
    control = offsets([800, 800, 800], seed=1)
    assert paired_difference(values, control, 500, 7) == paired_difference(values, control, 500, 7)


def test_seed_spread_widens_the_ci_far_beyond_rliable_and_episode_only():
    from ssmdp.stats import interval

    values = offsets([746, 722, 918])
    est = hierarchical_interval(values, reps=2000, seed=0)
    width = est["ci_high"] - est["ci_low"]
    spread = max(est["per_seed"]) - min(est["per_seed"])  # ≈ 196
    rliable = interval(values, reps=2000, seed=0)
    low, high = episode_only(values, 2000, 0)
    # with 3 seeds, "all three draws the same seed" has probability 1/27 > 2.5 %, so the 95 % CI
    # runs from about the lowest per-seed mean to about the highest
    assert 0.9 * spread <= width <= spread + 10.0
    assert min(est["per_seed"]) - 5.0 <= est["ci_low"] and est["ci_high"] <= max(est["per_seed"]) + 5.0
    assert width > 4 * (rliable["ci_high"] - rliable["ci_low"])
    assert width > 50 * (high - low)
    assert est["t_high"] - est["t_low"] > width  # 2 degrees of freedom: wider still

    # identical seeds: only the episode noise is left, and the CI narrows to its scale (sd 5 / √150)
    same = offsets([795, 795, 795])
    narrow = hierarchical_interval(same, reps=2000, seed=0)
    assert narrow["ci_high"] - narrow["ci_low"] < 4.0 < width / 40
    assert narrow["ci_low"] < 795.0 < narrow["ci_high"]


def test_one_seed_is_the_episode_bootstrap():
    rng = np.random.default_rng(3)
    row = rng.normal(10.0, 2.0, 400)
    est = hierarchical_interval(row, reps=4000, seed=0)  # (episodes,) is one seed
    assert est["seeds"] == 1 and est["episodes"] == 400
    assert np.isnan(est["t_low"]) and np.isnan(est["t_high"])
    expected = 2 * 1.96 * row.std() / np.sqrt(400)
    assert est["ci_high"] - est["ci_low"] == pytest.approx(expected, rel=0.1)
    same = hierarchical_interval(row[None, :], reps=4000, seed=0)
    assert (same["mean"], same["ci_low"], same["ci_high"]) == (est["mean"], est["ci_low"], est["ci_high"])


def test_coverage_under_a_two_level_model():
    """Seed effect sd 10, episode sd 5, S=5, E=20, true mean 0. The percentile bootstrap with 5 seeds
    under-covers (it treats the 5 seeds as the population: its spread is √(4/5) of the seed-mean sd and
    it uses normal rather than t₄ quantiles, ≈ 84.5 % in theory; 84.8 % over 5000 simulated datasets).
    The t interval over per-seed means is exact here (≈ 95 %); an episode-only bootstrap covers ≈ 17 %."""
    rng = np.random.default_rng(2024)
    n, reps = 1000, 400
    hier = t = naive = 0
    for i in range(n):
        values = rng.normal(0.0, 10.0, (5, 1)) + rng.normal(0.0, 5.0, (5, 20))
        est = hierarchical_interval(values, reps=reps, seed=i)
        hier += est["ci_low"] <= 0.0 <= est["ci_high"]
        t += est["t_low"] <= 0.0 <= est["t_high"]
        low, high = episode_only(values, reps, i)
        naive += low <= 0.0 <= high
    # binomial s.e. over 1000 datasets: ≈ 1.1 % at 85 %, 0.7 % at 95 %; bounds are ≥ 4 s.e. away
    assert 0.80 <= hier / n <= 0.90
    assert 0.92 <= t / n <= 0.98
    assert naive / n < 0.30


def test_p_more_damage_known_answers():
    control = offsets([800, 800], episodes=30)
    lower = paired_difference(control - 5.0, control, reps=300, seed=0)
    assert lower["p_more_damage"] == lower["p_ci_low"] == lower["p_ci_high"] == 1.0
    assert lower["mean"] == pytest.approx(-5.0) and lower["ci_high"] == pytest.approx(-5.0)
    higher = paired_difference(control + 5.0, control, reps=300, seed=0)
    assert higher["p_more_damage"] == higher["p_ci_low"] == higher["p_ci_high"] == 0.0
    equal = paired_difference(control, control, reps=300, seed=0)
    assert equal["p_more_damage"] == equal["p_ci_low"] == equal["p_ci_high"] == 0.5
    assert equal["mean"] == equal["ci_low"] == equal["ci_high"] == 0.0

    # one seed always does more damage, the other never: p = 1/2 but, at the seed level, anything from
    # 0 to 1 (both drawn seeds are the same one with probability 1/2)
    split = control + np.array([[-5.0], [5.0]])
    est = paired_difference(split, control, reps=2000, seed=0)
    assert est["p_more_damage"] == 0.5
    assert (est["p_ci_low"], est["p_ci_high"]) == (0.0, 1.0)


def test_p_uses_the_same_resamples_as_the_difference():
    """With diff = +1 where the method is higher and −1 where it is lower, every resample has
    mean diff = 1 − 2 p, so the two CIs are mirror images of each other."""
    rng = np.random.default_rng(5)
    control = rng.normal(0.0, 1.0, (4, 25))
    sign = rng.choice([-1.0, 1.0], size=(4, 25)) * np.array([[1.0], [1.0], [1.0], [-1.0]])
    est = paired_difference(control + sign, control, reps=1000, seed=3)
    assert est["mean"] == pytest.approx(1.0 - 2.0 * est["p_more_damage"])
    assert est["ci_low"] == pytest.approx(1.0 - 2.0 * est["p_ci_high"])
    assert est["ci_high"] == pytest.approx(1.0 - 2.0 * est["p_ci_low"])
    assert est["p_ci_low"] < est["p_more_damage"] < est["p_ci_high"]


def test_control_row_is_every_seeds_control():
    method = offsets([746, 722, 918], episodes=20)
    row = offsets([790], episodes=20, seed=9)
    tiled = paired_difference(method, np.repeat(row, 3, axis=0), reps=500, seed=1)
    assert paired_difference(method, row, reps=500, seed=1) == tiled
    assert paired_difference(method, row[0], reps=500, seed=1) == tiled
    assert tiled["per_seed"] == pytest.approx(list(method.mean(axis=1) - row.mean()))


@pytest.mark.parametrize(
    "control_shape", [(2, 20), (3, 19), (1, 21), (21,)], ids=["rows", "episodes", "row", "flat"]
)
def test_unpaired_shapes_raise(control_shape):
    with pytest.raises(ValueError, match=r"not paired"):
        paired_difference(np.zeros((3, 20)), np.zeros(control_shape), reps=10, seed=0)


@pytest.mark.parametrize(
    ("values", "match"),
    [
        (np.array([[1.0, np.nan], [2.0, 3.0]]), r"NaN or inf"),
        (np.array([1.0, np.inf]), r"NaN or inf"),
        (np.zeros((0, 5)), r"shape \(0, 5\)"),
        (np.zeros(0), r"shape \(1, 0\)"),
        (np.zeros((2, 3, 4)), r"shape \(2, 3, 4\)"),
    ],
    ids=["nan", "inf", "no-seeds", "no-episodes", "3d"],
)
def test_bad_values_raise(values, match):
    with pytest.raises(ValueError, match=match):
        hierarchical_interval(values, reps=10, seed=0)
    with pytest.raises(ValueError, match=match):
        paired_difference(values, np.zeros((1, 2)), reps=10, seed=0)


def test_nan_control_raises():
    with pytest.raises(ValueError, match=r"control .* NaN or inf"):
        paired_difference(np.zeros((2, 3)), np.array([0.0, np.nan, 0.0]), reps=10, seed=0)


@pytest.mark.parametrize("reps", [0, -1, 2.5, True])
def test_bad_reps_raise(reps):
    with pytest.raises(ValueError, match=r"reps"):
        hierarchical_interval(np.zeros((2, 3)), reps=reps, seed=0)


@pytest.mark.parametrize("level", [0.0, 1.0, -0.5, 1.5, float("nan")])
def test_bad_level_raises(level):
    with pytest.raises(ValueError, match=r"level"):
        hierarchical_interval(np.zeros((2, 3)), reps=10, seed=0, level=level)


def test_level_orders_the_intervals():
    values = offsets([746, 722, 918, 800, 760], episodes=30)
    wide = hierarchical_interval(values, reps=2000, seed=0, level=0.95)
    narrow = hierarchical_interval(values, reps=2000, seed=0, level=0.5)
    assert wide["ci_low"] < narrow["ci_low"] < narrow["ci_high"] < wide["ci_high"]
    assert wide["t_low"] < narrow["t_low"] < narrow["t_high"] < wide["t_high"]


def test_excludes_zero():
    control = offsets([800, 810, 790], episodes=30)
    assert excludes_zero(paired_difference(control - 50.0, control, reps=500, seed=0)) == "below"
    assert excludes_zero(paired_difference(control + 50.0, control, reps=500, seed=0)) == "above"
    assert excludes_zero(hierarchical_interval(offsets([-5, 5, 0]), reps=500, seed=0)) == "includes"
    assert excludes_zero({"ci_low": 0.0, "ci_high": 0.0}) == "includes"  # touching 0 is not excluding it
    assert excludes_zero({"ci_low": -2.0, "ci_high": -1e-9}) == "below"


def test_vectorised_fast_enough():
    values = offsets([746, 722, 918, 800, 760])
    hierarchical_interval(values, reps=10, seed=0)  # warm-up
    start = time.perf_counter()
    paired_difference(values, values[:1], reps=2000, seed=0)
    hierarchical_interval(values, reps=2000, seed=0)
    assert time.perf_counter() - start < 1.0


def test_crossed_difference_of_a_shifted_rival_is_the_shift():
    rng = np.random.default_rng(0)
    rival = rng.normal(size=(3, 40))
    method = np.concatenate([rival, rival[:2]]) - 2.5  # five rows, each some rival row minus 2.5
    est = crossed_difference(np.full((5, 40), 1.0), np.full((3, 40), 3.5), reps=200, seed=0)
    assert est["mean"] == est["ci_low"] == est["ci_high"] == pytest.approx(-2.5)
    assert est["p_more_damage"] == 1.0 and est["seeds"] == 5
    est = crossed_difference(method, rival, reps=500, seed=0)
    assert est["mean"] == pytest.approx(method.mean(axis=1).mean() - rival.mean(axis=1).mean())
    assert est["ci_low"] < est["mean"] < est["ci_high"] < 0


def test_crossed_difference_with_one_rival_row_has_the_paired_t_interval():
    rng = np.random.default_rng(1)
    method, rival = rng.normal(size=(5, 30)), rng.normal(size=(1, 30))
    crossed = crossed_difference(method, rival, reps=100, seed=0)
    paired = paired_difference(method, rival, reps=100, seed=0)
    assert crossed["mean"] == pytest.approx(paired["mean"])
    assert (crossed["t_low"], crossed["t_high"]) == pytest.approx((paired["t_low"], paired["t_high"]))
    assert crossed["per_seed"] == pytest.approx(paired["per_seed"])


def test_crossed_difference_widens_with_the_rivals_spread():
    rng = np.random.default_rng(2)
    method = rng.normal(size=(5, 50))
    tight = rng.normal(size=(3, 50)) * 0.1
    spread = tight + np.array([[-3.0], [0.0], [3.0]])  # the same mean, fits far apart
    narrow = crossed_difference(method, tight, reps=1000, seed=0)
    wide = crossed_difference(method, spread, reps=1000, seed=0)
    assert wide["ci_high"] - wide["ci_low"] > 2 * (narrow["ci_high"] - narrow["ci_low"])
    assert wide["t_high"] - wide["t_low"] > 2 * (narrow["t_high"] - narrow["t_low"])
