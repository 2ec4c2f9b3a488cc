"""The adversary notebook, executed by papermill on a budget of seconds, writes the artefact contract."""

from __future__ import annotations

import json

import nbformat
import papermill as pm
import pytest
import yaml
from conftest import REPO, TASK, tiny_params

from ssmdp.attacks import OptimalAttack


@pytest.mark.slow
def test_adversary_notebook_tiny(tmp_path, victim_dir):
    params_path = tmp_path / "params.yaml"
    params_path.write_text(yaml.safe_dump(tiny_params()))
    out = tmp_path / "adversary"
    executed = tmp_path / "02_adversary.ipynb"
    pm.execute_notebook(
        REPO / "notebooks" / "02_adversary.ipynb",
        executed,
        parameters={
            "task": TASK,
            "params_path": str(params_path),
            "victim_dir": str(victim_dir),
            "out_dir": str(out),
        },
        kernel_name="python3",
        progress_bar=False,
    )
    nb = nbformat.read(executed, as_version=4)
    assert not [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    for name in ("model.zip", "metrics.json", "curve.csv", "curve.png"):
        assert (out / name).is_file(), name
    assert not list(out.glob(".*")), "a temporary file or scan directory was left behind"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["epsilon"] == 0.075 and metrics["kept_run"] in (0, 1) and len(metrics["scan"]) == 2
    for method in ("none", "random_attack", "optimal_attack"):
        assert metrics[method]["episodes"] == 2
    assert metrics["optimal_attack"]["attack_rate"] == 1.0 and metrics["none"]["attack_rate"] == 0.0
    OptimalAttack.load(out, 0.075, 11)
