"""The victim notebook, executed by papermill on a budget of seconds, writes the artefact contract."""

from __future__ import annotations

import json

import pytest

from ssmdp.victim import Victim

from helpers import TASK, run_stage_notebook


@pytest.mark.slow
def test_victim_notebook_tiny(tmp_path):
    out = tmp_path / "victim"
    run_stage_notebook("01_victim", tmp_path, out_dir=str(out))
    for name in ("model.zip", "normalizer.npz", "manifest.json", "metrics.json", "curve.csv", "curve.png"):
        assert (out / name).is_file(), name
    assert not list(out.glob(".*")), "a temporary file was left behind"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["episodes"] == 2 and metrics["timesteps"] >= 256
    assert {"return_mean", "return_std", "wall_seconds", "env_steps_per_second"} <= metrics.keys()
    Victim.load(out, TASK)
