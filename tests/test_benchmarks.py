"""The benchmark's modules still make its entry point and its report: ``python benchmarks/bench.py
--help`` runs, and the committed results.json renders to the committed results.md, byte for byte,
with the targets table results.json records. Nothing here measures anything."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys

import pytest

from helpers import REPO

BENCHMARKS = REPO / "benchmarks"
#: The benchmark's modules: imported by plain name, as ``python benchmarks/bench.py`` imports them.
MODULES = ("settings", "common", "throughput", "grid", "growth", "stages", "results_md", "bench")


@pytest.fixture
def benchmarks(monkeypatch):
    """benchmarks/ first on sys.path while a test imports from it; its modules gone again after."""
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    yield
    for name in MODULES:
        sys.modules.pop(name, None)


def test_help_runs():
    run = subprocess.run(
        [sys.executable, "benchmarks/bench.py", "--help"], cwd=REPO, capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    assert "--quick" in run.stdout and "--one-pass" in run.stdout


def test_committed_results_render_to_committed_markdown(benchmarks):
    from results_md import headline, markdown

    results = json.loads((BENCHMARKS / "results.json").read_text())
    assert markdown(results) == (BENCHMARKS / "results.md").read_text()
    rows = [{"figure": f, "measured": v, "target": t, "verdict": d} for f, v, t, d in headline(results)]
    assert rows == results["targets"]


def test_stage_children_run_the_entry_point(benchmarks):
    """A peak-RSS child is bench.py itself; the 2-core workers' function pickles by module name."""
    import settings
    import throughput

    assert settings.BENCH.is_absolute() and settings.BENCH.samefile(BENCHMARKS / "bench.py")
    assert pickle.loads(pickle.dumps(throughput._worker_rollout)) is throughput._worker_rollout
