"""The adversary notebook, executed by papermill on a budget of seconds, writes the artefact contract."""

from __future__ import annotations

import json

import pytest

from ssmdp.attacks import OptimalAttack

from helpers import run_stage_notebook


@pytest.mark.slow
def test_adversary_notebook_tiny(tmp_path, victim_dir, victim):
    out = tmp_path / "adversary"
    run_stage_notebook("02_adversary", tmp_path, victim_dir=str(victim_dir), out_dir=str(out))
    for name in ("model.zip", "metrics.json", "curve.csv", "curve.png"):
        assert (out / name).is_file(), name
    assert not list(out.glob(".*")), "a temporary file or scan directory was left behind"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["epsilon"] == 0.075 and metrics["kept_run"] in (0, 1) and len(metrics["scan"]) == 2
    for method in ("none", "random_attack", "optimal_attack"):
        assert metrics[method]["episodes"] == 2
    assert metrics["optimal_attack"]["attack_rate"] == 1.0 and metrics["none"]["attack_rate"] == 0.0
    OptimalAttack.load(out, 0.075, victim)
