"""The committed notebooks are exactly what tools/make_notebooks.py writes (their one source)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import nbformat

REPO = Path(__file__).resolve().parent.parent


def _generator():
    spec = importlib.util.spec_from_file_location("make_notebooks", REPO / "tools" / "make_notebooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_committed_notebooks_equal_the_generators_output():
    gen = _generator()
    committed = sorted(p.name for p in (REPO / "notebooks").glob("*.ipynb"))
    assert committed == sorted(gen.NOTEBOOKS), "a notebook without a source in make_notebooks, or vice versa"
    for name, cells in gen.NOTEBOOKS.items():
        committed_nb = nbformat.read(REPO / "notebooks" / name, as_version=4)
        assert committed_nb == gen.build(cells), f"notebooks/{name} differs: rerun tools/make_notebooks.py"


def test_every_stage_notebook_has_a_parameters_cell():
    for path in (REPO / "notebooks").glob("*.ipynb"):
        nb = nbformat.read(path, as_version=4)
        tagged = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
        assert len(tagged) == 1, path.name
