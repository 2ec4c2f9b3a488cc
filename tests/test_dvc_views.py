"""What `dvc plots show` and `make metrics` give a reader of the committed artefacts."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

from helpers import REPO

DVC = [sys.executable, "-m", "dvc"]


def test_each_adversary_scan_run_is_its_own_labelled_series():
    path = "data/Hopper-v5/adversary/curve.csv"
    shown = subprocess.run([*DVC, "plots", "show", "--json", path], cwd=REPO, capture_output=True, text=True)
    assert shown.returncode == 0, shown.stderr
    spec = json.loads(shown.stdout)["data"][path][0]["content"]
    assert spec["encoding"]["color"]["field"] == "series"
    assert "Hopper-v5" in json.dumps(spec["title"]) and spec["encoding"]["x"]["title"] == "env steps"
    (series,) = [t for t in spec["transform"] if t.get("as") == "series"]
    runs = {row["run"] for row in spec["data"]["values"]}
    assert len(runs) >= 2 and "datum.run" in series["calculate"]  # the scan has two runs, each a line


def test_metrics_view_is_a_narrow_table_per_stage_kind():
    spec = importlib.util.spec_from_file_location("metrics_table", REPO / "tools" / "metrics_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    shown = {
        "": {
            "data": {
                "data/Hopper-v5/victim/metrics.json": {"data": {"task": "Hopper-v5", "return_mean": 3287.8}},
                "data/Ant-v5/victim/metrics.json": {"data": {"return_mean": 4333.5, "scan": [1, 2]}},
                "data/Ant-v5/gate/metrics.json": {"data": {"selection": {"attack_rate": 0.89}}},
                "data/Ant-v5/sarsa/metrics.json": {"error": "unreadable"},
            }
        }
    }
    tables = module.tables(shown)
    assert set(tables) == {"workspace victim", "workspace gate"}
    assert list(tables["workspace victim"].columns) == ["Hopper-v5", "Ant-v5"]
    assert list(tables["workspace victim"].index) == ["return_mean"]  # strings and lists left out
    assert tables["workspace gate"].loc["selection.attack_rate", "Ant-v5"] == 0.89
