"""The victim notebook, executed by papermill on a budget of seconds, writes the artefact contract."""

from __future__ import annotations

import json

import nbformat
import papermill as pm
import pytest
import yaml
from conftest import REPO, TASK, tiny_params

from ssmdp.victim import Victim


@pytest.mark.slow
def test_victim_notebook_tiny(tmp_path):
    params_path = tmp_path / "params.yaml"
    params_path.write_text(yaml.safe_dump(tiny_params()))
    out = tmp_path / "victim"
    executed = tmp_path / "01_victim.ipynb"
    pm.execute_notebook(
        REPO / "notebooks" / "01_victim.ipynb",
        executed,
        parameters={"task": TASK, "params_path": str(params_path), "out_dir": str(out)},
        kernel_name="python3",
        progress_bar=False,
    )
    nb = nbformat.read(executed, as_version=4)
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"
    ]
    assert not errors
    for name in ("model.zip", "vecnormalize.pkl", "metrics.json", "curve.csv", "curve.png"):
        assert (out / name).is_file(), name
    assert not list(out.glob(".*")), "a temporary file was left behind"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["episodes"] == 2 and metrics["timesteps"] >= 256
    assert {"return_mean", "return_std", "wall_seconds", "env_steps_per_second"} <= metrics.keys()
    Victim.load(out, TASK)
