"""The rates stage's statistics: points, gains over both controls, OFA against the threshold methods."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from ssmdp.rates import episode_table, summarize, verdict


def _runs(method: str, seeds: list[int], returns: np.ndarray, iid: np.ndarray, burst: np.ndarray,
          lengths: np.ndarray, target: float = 0.1) -> list[dict]:  # fmt: skip
    episodes = list(range(900000, 900000 + returns.shape[1]))
    rates = [target] * len(episodes)
    return [
        {"method": method, "target_rate": target, "seed": s, "mean_burst": 2.0, "episode_seeds": episodes,
         "returns": returns[k].tolist(), "lengths": lengths[k].tolist(), "attack_rates": rates,
         "iid_returns": iid[k].tolist(), "iid_attack_rates": rates,
         "burst_returns": burst[k].tolist(), "burst_attack_rates": rates, "gate": None}
        for k, s in enumerate(seeds)
    ]  # fmt: skip


@pytest.fixture
def episodes() -> pd.DataFrame:
    rng = np.random.default_rng(0)
    e = 30
    tfa = 1000 + rng.normal(0, 20, (1, e))
    ofa = np.array([[700.0], [720.0], [690.0]]) + rng.normal(0, 20, (3, e))  # clearly below the TFA
    lengths = np.full((3, e), 1000)
    lengths[0, :6] = 400  # six falls of seed 1, at step 400
    runs = _runs("tentative_frame", [0], tfa, tfa + 2000, tfa + 1500, lengths[:1] * 0 + 1000)
    runs += _runs("optimal_frame", [1, 2, 3], ofa, ofa + 2000, ofa + 10, lengths)
    return episode_table("Hopper-v5", runs)


def test_points_gains_falls_and_the_comparison(episodes):
    points, comparisons = summarize(episodes, reps=500, seed=0)
    ofa = points[points["method"] == "optimal_frame"].iloc[0]
    assert ofa["seeds"] == 3
    assert ofa["fall_rate"] == pytest.approx(6 / 90)
    assert ofa["median_fall_step"] == 400
    assert ofa["iid_gain"] == pytest.approx(-2000) and ofa["iid_verdict"] == "below"
    assert ofa["burst_gain"] == pytest.approx(-10) and ofa["burst_p_more_damage"] == 1.0
    tfa = points[points["method"] == "tentative_frame"].iloc[0]
    assert tfa["fall_rate"] == 0 and np.isnan(tfa["median_fall_step"])
    (row,) = comparisons.to_dict("records")
    assert row["comparison"] == "optimal_frame - tentative_frame"
    assert row["gain"] == pytest.approx(ofa["return_mean"] - tfa["return_mean"])
    assert row["verdict"] == "below" and row["ci_high"] < 0 and row["t_high"] < 0
    assert len(row["per_seed"].split()) == 3


def test_verdict_needs_the_bootstrap_and_the_t_interval_to_agree():
    base = {"seeds": 3, "ci_low": -5.0, "ci_high": -1.0, "t_low": -8.0, "t_high": -0.5}
    assert verdict(base) == "below"
    assert verdict({**base, "t_high": 2.0}) == "includes"  # the t interval reaches 0
    assert verdict({**base, "ci_low": 1.0, "ci_high": 3.0, "t_low": 0.5, "t_high": 4.0}) == "above"
    one_seed = {"seeds": 1, "ci_low": -5.0, "ci_high": -1.0, "t_low": np.nan, "t_high": np.nan}
    assert verdict(one_seed) == "below"  # one seed: the episode bootstrap alone
