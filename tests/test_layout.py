"""dvc.yaml and the notebooks spell the artefact paths that ssmdp.layout defines: every per-task
stage writes into its own data/<task>/<stage>/, reads only stage folders the layout knows, and the
files one stage leaves for another are outs of the stage the layout says."""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest
import yaml

from ssmdp import layout

from helpers import REPO

STAGES = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
PER_TASK = {name: s["do"] for name, s in STAGES.items() if "foreach" in s}
PREFIX = f"{layout.DATA}/${{item}}/"


def _paths(entries) -> list[str]:
    return [next(iter(e)) if isinstance(e, dict) else e for e in entries or []]


def _data_paths(stage: dict, key: str) -> list[str]:
    return [p for p in _paths(stage.get(key)) if p.startswith(f"{layout.DATA}/")]


def test_the_per_task_stages_are_the_layouts():
    assert set(PER_TASK) == set(layout.STAGES)


@pytest.mark.parametrize("name", sorted(PER_TASK))
def test_a_stage_writes_its_own_folder_and_reads_known_ones(name):
    stage = PER_TASK[name]
    outs = _data_paths(stage, "outs") + _data_paths(stage, "plots") + _data_paths(stage, "metrics")
    assert outs, name
    own = getattr(layout.TaskDirs.of("${item}"), name)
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


# --- No other module spells what the layout spells -------------------------------------------------

#: The modules scanned: the package, the benchmarks and the tools (not the tests, not the notebooks).
SCANNED = sorted(
    p
    for folder in ("ssmdp", "benchmarks", "tools")
    for p in (REPO / folder).glob("*.py")
    if p != REPO / "ssmdp" / "layout.py"
)
_CONSTANTS = {k: v for k, v in vars(layout).items() if k.isupper() and isinstance(v, str | Path | tuple)}
#: The layout's file names: spelled nowhere else, whatever the use.
FILE_NAMES = {v for v in _CONSTANTS.values() if isinstance(v, str) and "." in v}
#: The layout's folder names: spelled nowhere else as a path's part (``x / "victim"``, ``Path("data")``);
#: the same words are params.yaml sections, manifest kinds and dict keys elsewhere, which they may stay.
FOLDER_NAMES = {
    *layout.STAGES,
    *(str(v) for v in _CONSTANTS.values() if isinstance(v, Path)),
    *(v for v in _CONSTANTS.values() if isinstance(v, str) and "." not in v),
}
#: Any other literal that looks like an artefact's file (or a path to one) needs the layout too.
ARTEFACT = re.compile(r"(?:[\w.=-]+/)*[\w=-]+\.(?:json|csv|zip|npz|pt|png|md)")
#: Justified exceptions, (module, literal) → why.
ALLOWED = {
    # config.py is the check_params stage's one code dep (tests/test_stage_deps.py): it imports no
    # other ssmdp module, so its load_params default spells the file itself.
    ("ssmdp/config.py", "params.yaml"): "the schema imports nothing of the package",
    # A source file of the repository, which no stage reads: not an artefact of the pipeline.
    ("ssmdp/equivalence.py", "README.md"): "a source file, not an artefact",
    # atla.py finds its own input, references/atla_release.sha256 (Zhang et al.'s release checksums),
    # next to the package; it is being changed on another branch: to move to layout.REFERENCES there.
    ("ssmdp/atla.py", "references"): "pending: atla.py is edited on another branch",
}


def _docstrings(tree: ast.AST) -> set[int]:
    return {
        id(node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
    }


def _is_path_part(parent: ast.AST | None) -> bool:
    if isinstance(parent, ast.BinOp) and isinstance(parent.op, ast.Div):
        return True
    if not isinstance(parent, ast.Call):
        return False
    return getattr(parent.func, "id", getattr(parent.func, "attr", None)) in {"Path", "joinpath"}


def layout_literals(source: str) -> list[tuple[int, str]]:
    """The (line, literal) pairs of ``source`` that spell a file or folder of the layout."""
    tree = ast.parse(source)
    docstrings = _docstrings(tree)
    parents = {id(child): node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    found = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Constant) and isinstance(node.value, str)) or id(node) in docstrings:
            continue
        value = node.value
        if (
            value in FILE_NAMES
            or ARTEFACT.fullmatch(value)
            or (value in FOLDER_NAMES and _is_path_part(parents.get(id(node))))
        ):
            found.append((node.lineno, node.col_offset, value))
    return [(line, value) for line, _, value in sorted(found)]


def test_the_scan_finds_a_literal():
    """The check can fail: each kind of literal it looks for is found."""
    source = (
        'out / "metrics.json"\n'
        'x = "data/Hopper-v5/evaluate/summary.json"\n'
        'root / "victim" / name\n'
        'Path("results")\n'
        'raw["victim"]\n'  # a params section: no path
        '"""A docstring naming curve.csv."""\n'
    )
    assert [v for _, v in layout_literals(source)] == [
        "metrics.json",
        "data/Hopper-v5/evaluate/summary.json",
        "victim",
        "results",
    ]


@pytest.mark.parametrize("path", SCANNED, ids=lambda p: str(p.relative_to(REPO)))
def test_no_module_spells_a_layout_path(path):
    rel = str(path.relative_to(REPO))
    found = [(n, v) for n, v in layout_literals(path.read_text()) if (rel, v) not in ALLOWED]
    where = ", ".join(f"line {n}: {v!r}" for n, v in found)
    assert not found, f"{rel} spells paths of ssmdp.layout: {where}"


def test_every_allowed_exception_is_still_needed():
    for rel, value in ALLOWED:
        assert value in {v for _, v in layout_literals((REPO / rel).read_text())}, (rel, value)


def test_the_names_the_notebooks_import_from_stage_modules_are_the_layouts():
    """Notebooks (whose text this refactor leaves alone) import file names from ssmdp.rates and
    ssmdp.sarsa_fits: those are the layout's own."""
    from ssmdp import rates, sarsa_fits

    assert rates.EPISODES_FILE is layout.EPISODES_FILE
    assert rates.COMPARISONS_FILE is layout.COMPARISONS_FILE
    assert sarsa_fits.EPISODES_FILE is layout.EPISODES_FILE
    assert sarsa_fits.DIAGNOSTIC_FILE is layout.DIAGNOSTIC_FILE
