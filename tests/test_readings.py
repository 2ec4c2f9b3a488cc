"""ssmdp.readings: each stage's sentence, fed the committed artefacts of several tasks, states the
task and the stage's key numbers as formatted from its metrics, and says no more than they show."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ssmdp import readings

REPO = Path(__file__).resolve().parent.parent
TASKS = ["Hopper-v5", "Ant-v5", "Walker2d-v5"]
MIN_POSITIVES = 20  # as ssmdp.burst_diagnostic.MIN_POSITIVES, passed in as the notebook does


def _json(task: str, path: str) -> dict:
    file = REPO / "data" / task / path
    if not file.is_file():
        pytest.skip(f"{file.relative_to(REPO)} is not committed")
    return json.loads(file.read_text())


def _csv(path: Path) -> pd.DataFrame:
    if not path.is_file():
        pytest.skip(f"{path.relative_to(REPO)} is not committed")
    return pd.read_csv(path)


def _r(value: float) -> str:
    return f"{value:,.0f}"


@pytest.mark.parametrize("task", TASKS)
def test_victim(task):
    metrics = _json(task, "victim/metrics.json")
    text = readings.victim(task, metrics)
    assert task in text
    assert f"{_r(metrics['return_mean'])} ± {_r(metrics['return_std'])}" in text
    assert f"{metrics['episodes']} evaluation episodes" in text
    assert f"{metrics['best_timesteps']:,}" in text


def test_an_imported_victim_says_where_it_came_from():
    source = "atla: attack-ppo-hopper.model (the victim embedded in it)"
    metrics = {"return_mean": 3569.9, "return_std": 38.4, "episodes": 50, "best_timesteps": 0, "timesteps": 0}
    metrics["source"] = source
    text = readings.victim("Hopper-v5", metrics)
    assert "3,570 ± 38" in text and "attack-ppo-hopper.model" in text and "checkpoint" not in text


@pytest.mark.parametrize("task", TASKS)
def test_adversary_names_the_clean_return_and_the_control(task):
    metrics = _json(task, "adversary/metrics.json")
    text = readings.adversary(task, metrics)
    assert task in text and f"ε = {metrics['epsilon']:g}" in text
    for key in ("optimal_attack", "none", "random_attack"):
        assert f"{_r(metrics[key]['mean'])} ± {_r(metrics[key]['std'])}" in text
    assert _r(metrics["optimal_attack"]["mean"] - metrics["none"]["mean"]) in text


@pytest.mark.parametrize("task", TASKS)
def test_robust_sarsa(task):
    metrics = _json(task, "sarsa/metrics.json")
    text = readings.robust_sarsa(task, metrics)
    assert task in text
    assert f"Spearman {metrics['timing_signal']['spearman']:.2f}" in text
    assert f"Pearson {metrics['on_policy_quality']['pearson']:.2f}" in text


@pytest.mark.parametrize("task", TASKS)
def test_tentative(task):
    choice = _json(task, "tentative/beta.json")
    text = readings.tentative(task, choice)
    assert task in text and f"β* = {choice['beta']:.3g}" in text
    assert f"{100 * choice['attack_rate']:.1f} %" in text
    assert _r(choice["search_clean_return"]) in text and _r(choice["search_optimal_attack_return"]) in text


@pytest.mark.parametrize("task", TASKS)
def test_gate_says_its_episodes_chose_it(task):
    metrics = _json(task, "gate/metrics.json")
    text = readings.gate(task, metrics)
    s = metrics["selection"]
    assert task in text and f"{_r(s['mean'])} ± {_r(s['std'])}" in text
    assert f"{s['episodes']} selection episodes" in text and "chose it" in text
    assert _r(metrics["start_selection_return"]) in text


@pytest.mark.parametrize("task", TASKS)
def test_evaluate(task):
    summary = _json(task, "evaluate/summary.json")
    text = readings.evaluate(task, summary)
    assert task in text and _r(summary["methods"]["none"]["mean"]) in text
    for method, g in summary["timing_gain"].items():
        assert _r(summary["methods"][method]["mean"]) in text
        assert f"[{_r(g['ci_low'])}, {_r(g['ci_high'])}]" in text


def test_a_timing_gain_whose_ci_includes_0_is_not_called_more_damage():
    none = {"mean": 7569.4, "std": 1425.8, "attack_rate": 0.0, "episodes": 50}
    summary = {
        "methods": {
            "none": none,
            "optimal_attack": {**none, "mean": -167.2, "attack_rate": 1.0},
            "tentative_frame": {**none, "mean": 138.7, "attack_rate": 0.92},
        },
        "timing_gain": {"tentative_frame": {"mean": -102.3, "ci_low": -245.9, "ci_high": 44.2}},
    }
    text = readings.evaluate("HalfCheetah-v5", summary)
    assert "the CI includes 0" in text and "more damage" not in text
    summary["timing_gain"]["tentative_frame"].update(ci_low=-245.9, ci_high=-44.2)
    assert "more damage than random timing" in readings.evaluate("HalfCheetah-v5", summary)


@pytest.mark.parametrize("task", TASKS)
def test_frontier(task):
    points = _csv(REPO / "data" / task / "frontier" / "points.csv")
    text = readings.frontier(task, points)
    assert task in text
    for r in points.itertuples():
        assert f"λ = {r.attack_cost:g}" in text and f"[{_r(r.ci_low)}, {_r(r.ci_high)}]" in text
    below = sum(r.gain_ci_high < 0 for r in points.itertuples())
    if below:
        assert f"lies below 0 at {below} of {len(points)} λ" in text


@pytest.mark.parametrize("task", TASKS)
def test_rates_counts_the_verdicts(task):
    d = REPO / "data" / task / "rates"
    points, comparisons = _csv(d / "points.csv"), _csv(d / "comparisons.csv")
    text = readings.rates(task, points, comparisons)
    assert task in text
    tfa = points[points["method"] == "tentative_frame"]
    assert f"TFA at {(tfa['burst_verdict'] == 'below').sum()} of {len(tfa)}" in text
    pairs = comparisons[comparisons["comparison"] == readings.OFA_VS_TFA]
    includes = (pairs["verdict"] == "includes").sum()
    if includes:
        assert f"includes 0 at {includes}" in text


def test_an_ofa_tfa_difference_that_includes_0_is_not_called_more_damage():
    points = pd.DataFrame({"method": ["tentative_frame"], "target_rate": [0.1]})
    points["burst_verdict"] = "includes"
    comparisons = pd.DataFrame(
        {"target_rate": [0.1], "comparison": [readings.OFA_VS_TFA], "verdict": ["includes"]}
    )
    text = readings.rates("Ant-v5", points, comparisons)
    assert "TFA at 0 of 1" in text and "includes 0 at 1 of 1 targets" in text and "lies below" not in text


@pytest.mark.parametrize("task", TASKS)
def test_burst_diagnostic_gives_an_auc_only_with_enough_targets(task):
    summary = _csv(REPO / "data" / task / "burst_diagnostic" / "summary.csv")
    text = readings.burst_diagnostic(task, summary, MIN_POSITIVES)
    assert task in text
    for r in summary.itertuples():
        cell = f"{r.auc:.2f} at k = {r.burst}, H = {r.horizon}"
        assert (cell in text) == (r.positives >= MIN_POSITIVES and not math.isnan(r.auc))
    assert f"{summary['reproducibility_spearman'].min():.2f}" in text


def _by_fit(task: str, shifts: dict[int, float]) -> pd.DataFrame:
    """``by_fit`` as the sarsa_fits notebook builds it: fit 0 from the rates stage, the other fits
    (when data/<task>/sarsa_fits/ is not committed) fit 0's episodes with their return shifted."""
    first = _csv(REPO / "data" / task / "rates" / "episodes.csv")
    fit0 = first[first["method"] == "tentative_frame"]
    fits = REPO / "data" / task / "sarsa_fits" / "episodes.csv"
    others = (
        [pd.read_csv(fits)]
        if fits.is_file()
        else [fit0.assign(seed=k, **{"return": fit0["return"] + d}) for k, d in shifts.items()]
    )
    tfa = pd.concat([fit0, *others])
    columns = ["return", "attack_rate", "burst_return"]
    return tfa.groupby(["target_rate", "seed"])[columns].mean().unstack("seed")


@pytest.mark.parametrize("task", TASKS[:2])
def test_sarsa_fits(task):
    by_fit = _by_fit(task, {1: 30.0, 2: -10.0})
    file = REPO / "data" / task / "sarsa_fits" / "diagnostic.csv"
    if file.is_file():
        diagnostic = pd.read_csv(file)
    else:  # the columns ssmdp.sarsa_fits writes; AUC nan below MIN_POSITIVES positives
        cells = [(k, b, h, p) for k in range(3) for b, h, p in [(5, 50, 3), (20, 200, 36)]]
        diagnostic = pd.DataFrame(cells, columns=["fit", "burst", "horizon", "positives"])
        diagnostic["states"] = 200
        diagnostic["auc"] = np.where(
            diagnostic["positives"] >= MIN_POSITIVES, 0.4 + 0.05 * diagnostic["fit"], np.nan
        )
        diagnostic["spearman_loss"] = 0.1 * diagnostic["fit"] - 0.05
        diagnostic["reproducibility_spearman"] = 0.9
    text = readings.sarsa_fits(task, diagnostic, by_fit)
    returns = by_fit["return"]
    spread = returns.max(axis=1) - returns.min(axis=1)
    assert task in text and f"{returns.shape[1]} Q′ fits" in text
    assert f"at most {_r(spread.max())}, at ρ = {spread.idxmax():g}" in text
    assert f"from {diagnostic['spearman_loss'].min():.2f} to {diagnostic['spearman_loss'].max():.2f}" in text
    auc = diagnostic["auc"].dropna()
    if len(auc):
        assert f"over the {len(auc)} of {len(diagnostic)} cells" in text


def test_report_names_every_task_and_counts_the_comparisons():
    file = REPO / "results" / "metrics.json"
    if not file.is_file():
        pytest.skip("results/metrics.json is not committed")
    metrics = json.loads(file.read_text())
    versus = _csv(REPO / "results" / "rates_comparisons.csv")
    text = readings.report(metrics, versus)
    assert all(task in text for task in metrics)
    pairs = versus[versus["comparison"] == readings.OFA_VS_TFA]
    below = (pairs["verdict"] == "below").sum()
    assert f"lies below 0 at {below} of {len(pairs)} (task, rate) pairs" in text


def test_report_does_not_call_a_gain_whose_ci_includes_0_damage():
    gain = {"mean": -28.9, "ci_low": -65.0, "ci_high": 3.3}
    metrics = {"HalfCheetah-v5": {"timing_gain": {"tentative_frame": gain, "optimal_frame": gain}}}
    empty = pd.DataFrame(columns=["comparison", "verdict"])
    text = readings.report(metrics, empty)
    assert "includes 0 on 1 (HalfCheetah-v5)" in text and "more damage" not in text
