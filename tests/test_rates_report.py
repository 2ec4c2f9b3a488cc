"""The common-rate report's reading of how close timing comes to attacking every step."""

from __future__ import annotations

import pandas as pd

from ssmdp.config import RateToleranceSettings
from ssmdp.rates_report import every_step_table

TOLERANCE = RateToleranceSettings(absolute=0.02, relative=0.2)
SUMMARIES = {"Hopper-v5": {"methods": {"none": {"mean": 3000.0}, "optimal_attack": {"mean": 1000.0}}}}


def _points(rows: list[tuple[str, float, float, float]]) -> pd.DataFrame:
    return pd.DataFrame(
        [
            {
                "task": "Hopper-v5",
                "method": m,
                "target_rate": t,
                "attack_rate": r,
                "return_mean": ret,
                "ci_low": ret - 10,
                "ci_high": ret + 10,
            }
            for m, t, r, ret in rows
        ]
    )


def test_the_most_damaging_attack_that_meets_the_rate_is_read_against_the_full_rate_attack():
    points = _points(
        [
            ("tentative_frame", 0.1, 0.10, 1500.0),
            ("optimal_frame", 0.1, 0.15, 1100.0),  # more damage, but at a rate outside the tolerance
            ("action_deviation", 0.1, 0.11, 1800.0),
            ("optimal_frame", 0.4, 0.40, 1000.0),  # above the low targets: not read
        ]
    )
    table = every_step_table(points, SUMMARIES, 0.1, TOLERANCE)
    rows = [line for line in table.splitlines() if line.startswith("| Hopper-v5")]
    assert rows == ["| Hopper-v5 | 0.1 | TFA | 0.100 | 1,500 [1,490, 1,510] | 1,000 | 3,000 | 0.75 |"]


def test_a_target_no_method_meets_says_so():
    table = every_step_table(_points([("optimal_frame", 0.05, 0.2, 900.0)]), SUMMARIES, 0.1, TOLERANCE)
    assert "| Hopper-v5 | 0.05 | none meets the rate | — | — | 1,000 | 3,000 | — |" in table
