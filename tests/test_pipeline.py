"""End to end: the real `dvc repro` of every stage on tiny settings, in a scratch copy of the repo."""

from __future__ import annotations

import json

import pandas as pd
import pytest
import yaml

from ssmdp.demo import dvc, scratch_copy, tiny_params
from ssmdp.evaluate import METHODS

from helpers import notebook_errors

TASK = "Hopper-v5"
NOTEBOOKS = [
    "01_victim",
    "02_adversary",
    "03_robust_sarsa",
    "04_tentative",
    "05_gate",
    "06_evaluate",
    "07_frontier",
    "09_rates",
    "10_burst_diagnostic",
    "11_sarsa_fits",
]
#: What one executed cell may print: a record is read, so a stage says what it did in a few lines.
MAX_CELL_OUTPUT = 2_000


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    repo = scratch_copy(tmp_path_factory.mktemp("pipeline") / "repo")
    params = tiny_params(yaml.safe_load((repo / "params.yaml").read_text()), TASK)
    (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    proc = dvc(["repro"], repo)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return repo


@pytest.mark.slow
def test_every_notebook_executed_without_error(pipeline):
    for name in NOTEBOOKS:
        path = pipeline / "executed" / TASK / f"{name}.ipynb"
        assert path.is_file(), name
        assert not notebook_errors(path), name
    assert not notebook_errors(pipeline / "executed" / "08_report.ipynb")


def _printed(output) -> str:
    """What a cell printed: its stdout and stderr (logs, warnings), not the tables it displays."""
    return output.text if output.output_type == "stream" else ""


@pytest.mark.slow
def test_no_executed_cell_prints_more_than_a_few_lines(pipeline):
    import nbformat

    for path in sorted((pipeline / "executed").rglob("*.ipynb")):
        for i, cell in enumerate(nbformat.read(path, as_version=4).cells):
            printed = "".join(_printed(o) for o in cell.get("outputs", []))
            assert len(printed) <= MAX_CELL_OUTPUT, (path.name, i, printed[:500])


@pytest.mark.slow
def test_summary_table_and_figure(pipeline):
    summary = json.loads((pipeline / "data" / TASK / "evaluate" / "summary.json").read_text())
    methods = summary["methods"]
    assert set(methods) == set(METHODS)
    for s in methods.values():
        assert s.keys() >= {"mean", "std", "attack_rate", "episodes"} and s["episodes"] == 3
    assert methods["none"]["attack_rate"] == 0.0 and methods["optimal_attack"]["attack_rate"] == 1.0
    for frame in ("tentative_frame", "optimal_frame"):
        gain = summary["timing_gain"][frame]
        assert gain["ci_low"] <= gain["mean"] <= gain["ci_high"] and 0 <= gain["p_better"] <= 1
    episodes = pd.read_csv(pipeline / "data" / TASK / "evaluate" / "episodes.csv")
    assert list(episodes.columns) == ["method", "seed", "return", "length", "attack_rate"]
    assert len(episodes) == 3 * len(METHODS)
    # the control is paired: the same episode seeds as its frame attack
    by = episodes.groupby("method")["seed"].apply(list)
    assert by["random_at_optimal_frame"] == by["optimal_frame"] == by["none"]
    sweep = pd.read_csv(pipeline / "data" / TASK / "tentative" / "sweep.csv")
    assert {"beta", "attack_rate", "return_mean", "return_std", "episodes"} <= set(sweep.columns)
    frontier = pd.read_csv(pipeline / "results" / "frontier.csv")
    assert {"random timing", "TFA β sweep", "OFA λ sweep", "OFA", "clean"} <= set(frontier["series"])
    table = (pipeline / "results" / "table1.md").read_text()
    assert f"{TASK} (ours)" in table and "Random timing at OFA's rate" in table
    assert "TFA" in (pipeline / "results" / "timing_gain.md").read_text()
    assert (pipeline / "results" / "fig2.png").stat().st_size > 0
    assert not list((pipeline / "data").rglob(".*.tmp*")) and not list((pipeline / "data").rglob(".scan-*"))
    assert not (pipeline / "MUJOCO_LOG.TXT").exists()


@pytest.mark.slow
def test_up_to_date_then_a_tentative_change_reruns_only_downstream(pipeline):
    status = dvc(["status"], pipeline)
    assert "up to date" in status.stdout, status.stdout
    original = yaml.safe_load((pipeline / "params.yaml").read_text())

    def rerun(change) -> set[str]:
        """Change params, really run `dvc repro`, and return the stages that ran (not skipped)."""
        params = yaml.safe_load(yaml.safe_dump(original))
        change(params)
        (pipeline / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
        proc = dvc(["repro"], pipeline)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        return {line.split("'")[1] for line in proc.stdout.splitlines() if line.startswith("Running stage")}

    # (`dvc repro --dry` cannot tell: it lists only stages whose deps have changed already.)
    # check_params reruns at every change of params.yaml and writes the same bytes: nothing follows.
    assert rerun(lambda p: p["report"].update(dpi=p["report"]["dpi"] + 1)) == {"check_params", "report"}
    beta = pipeline / "data" / TASK / "tentative" / "beta.json"
    before = beta.read_bytes()
    ran = rerun(lambda p: p["tentative"].update(episodes=p["tentative"]["episodes"] + 1))
    # sarsa_fits reads β* (its burst diagnostic runs under fit 0's TFA): it reruns if β* moved.
    moved = {f"sarsa_fits@{TASK}"} if beta.read_bytes() != before else set()
    downstream = {f"tentative@{TASK}", f"evaluate@{TASK}", f"burst_diagnostic@{TASK}", "report"}
    assert ran == {"check_params", *downstream, *moved}


@pytest.mark.slow
def test_every_timing_method_at_every_target_rate(pipeline):
    rates = pipeline / "data" / TASK / "rates"
    params = tiny_params(yaml.safe_load((pipeline / "params.yaml").read_text()), TASK)["rates"]
    points = pd.read_csv(rates / "points.csv")
    methods = {"tentative_frame", "action_deviation", "optimal_frame"}
    assert set(zip(points["method"], points["target_rate"], strict=True)) == {
        (m, t) for m in methods for t in params["targets"]
    }
    seeds = points.set_index(["method", "target_rate"])["seeds"]
    assert (seeds.xs("optimal_frame") == len(params["gate"]["train_seeds"])).all()
    episodes = pd.read_csv(rates / "episodes.csv")
    assert len(episodes) == 3 * len(params["targets"]) * (2 + len(params["gate"]["train_seeds"]))
    gates = sorted(p.name for p in (rates / "gates").iterdir())
    assert gates == sorted(
        f"rate={t:g}-seed={s}" for t in params["targets"] for s in params["gate"]["train_seeds"]
    )
    assert (pipeline / "results" / "rates.md").is_file() and (
        pipeline / "results" / "fig_rates.png"
    ).is_file()


@pytest.mark.slow
def test_the_low_targets_train_longer_with_more_looks(pipeline):
    rates = tiny_params(yaml.safe_load((pipeline / "params.yaml").read_text()), TASK)["rates"]
    gate, (low, high) = rates["gate"], rates["targets"]
    assert gate["long_runs"]["up_to_rate"] == low and TASK in gate["long_runs"]["timesteps"]
    gates = pipeline / "data" / TASK / "rates" / "gates"
    curves = {t: pd.read_csv(gates / f"rate={t:g}-seed=1" / "curve.csv") for t in (low, high)}
    assert curves[low]["timesteps"].max() >= gate["long_runs"]["timesteps"][TASK] > gate["timesteps"][TASK]
    assert len(curves[low]) > len(curves[high])


@pytest.mark.slow
def test_the_pilot_trains_each_variant_from_one_start(pipeline, tmp_path):
    from ssmdp.config import load_params
    from ssmdp.rate_gate_pilot import compare_variants

    params = load_params(pipeline / "params.yaml")
    plain = [
        "rates.gate.acting=deterministic",
        "rates.gate.dual_scale=reward",
        "rates.clone.label_smoothing=0.0",
    ]
    variants = {"plain": plain, "sampled": [*plain, "rates.gate.acting=sampled"]}
    table = compare_variants(TASK, 0.1, params, variants, [1, 2], pipeline / "data" / TASK, tmp_path)
    assert list(table["variant"]) == ["plain", "sampled"] and (table["seeds"] == 2).all()
    runs = pd.read_csv(tmp_path / "runs.csv")
    assert len(runs) == 4 and runs["selection_rate"].between(0, 1).all()
    # Rolled out again on the same selection episodes, each kept gate attacks as selection saw it.
    assert runs["selection_episode_rate"].to_numpy() == pytest.approx(runs["selection_rate"].to_numpy())
    # The same clone data and seed: the two variants start from the same gate, and only the
    # sampled one records the start's entropy (a variant of the plain gate).
    by = runs.set_index(["variant", "seed"])
    assert (by.loc["plain", "clone_agreement"].values == by.loc["sampled", "clone_agreement"].values).all()
    assert by.loc["plain", "clone_entropy"].isna().all() and by.loc["sampled", "clone_entropy"].notna().all()
    for name in variants:
        assert (tmp_path / name / "rate=0.1-seed=1" / "model.zip").is_file()
