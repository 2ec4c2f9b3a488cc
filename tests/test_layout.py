"""dvc.yaml and the notebooks spell the artefact paths that ssmdp.layout defines: every per-task
stage writes into its own data/<task>/<stage>/, reads only stage folders the layout knows, and the
files one stage leaves for another are outs of the stage the layout says."""

from __future__ import annotations

import json
import re

import pytest
import yaml

from ssmdp import layout
from ssmdp.burst_diagnostic import FOLDER as BURST_DIAGNOSTIC_DIR
from ssmdp.rates_report import RATES_DIR

from helpers import REPO

STAGES = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
PER_TASK = {name: s["do"] for name, s in STAGES.items() if "foreach" in s}
PREFIX = f"{layout.DATA}/${{item}}/"
#: Every per-task stage's folder: the layout's, the rates stage's (named where the report reads it) and
#: the burst diagnostic's.
FOLDERS = {
    **{name: name for name in layout.STAGES},
    "rates": RATES_DIR,
    "burst_diagnostic": BURST_DIAGNOSTIC_DIR,
}


def _paths(entries) -> list[str]:
    return [next(iter(e)) if isinstance(e, dict) else e for e in entries or []]


def _data_paths(stage: dict, key: str) -> list[str]:
    return [p for p in _paths(stage.get(key)) if p.startswith(f"{layout.DATA}/")]


def test_the_per_task_stages_are_the_layouts():
    assert set(PER_TASK) == set(FOLDERS)


@pytest.mark.parametrize("name", sorted(PER_TASK))
def test_a_stage_writes_its_own_folder_and_reads_known_ones(name):
    stage = PER_TASK[name]
    outs = _data_paths(stage, "outs") + _data_paths(stage, "plots") + _data_paths(stage, "metrics")
    assert outs, name
    own = layout.TaskDirs.of("${item}").root / FOLDERS[name]
    for path in outs:
        assert path.startswith(f"{own}/"), path
    for path in _data_paths(stage, "deps"):
        if path == f"{layout.DATA}/params.valid":  # the params check's out, which every stage reads
            continue
        assert path.startswith(PREFIX) and path[len(PREFIX) :].split("/")[0] in layout.STAGES, path


@pytest.mark.parametrize(
    ("stage", "file"),
    [
        ("tentative", layout.BETA_FILE),
        ("tentative", layout.SWEEP_FILE),
        ("evaluate", layout.SUMMARY_FILE),
        ("evaluate", layout.CURVES_FILE),
        ("frontier", layout.POINTS_FILE),
    ],
)
def test_the_files_stages_share_are_outs_of_their_stage(stage, file):
    do = PER_TASK[stage]
    outs = _data_paths(do, "outs") + _data_paths(do, "plots") + _data_paths(do, "metrics")
    assert f"{getattr(layout.TaskDirs.of('${item}'), stage)}/{file}" in outs


def test_the_notebooks_default_to_the_layouts_data_folder():
    defaults = set()
    for path in sorted((REPO / "notebooks").glob("0[1-7]_*.ipynb")):
        source = "".join("".join(c["source"]) for c in json.loads(path.read_text())["cells"])
        found = re.findall(r'f"([^"{]*)/\{task\}', source)
        assert found, path.name
        defaults |= set(found)
    assert defaults == {str(layout.DATA)}
