"""experiments/ holds records of side runs, not copies of the product.

A side experiment is a ``dvc exp run -S key=value`` on today's params.yaml, or a small script with
command-line flags that imports ssmdp as it is. So under experiments/: no params file (a copy of
an old schema that no longer loads), no script that ``exec``s another file or assigns to an
attribute of an ssmdp module (a monkeypatch that changes the product under the script), every
script answers ``--help``, and every folder has a README.md that says what was run and found.

Each check is a function of a directory, tested on experiments/ and on a small tree that breaks it,
so that a check which could never fail fails here.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
EXPERIMENTS = REPO / "experiments"
#: Running another file's source: exec(...), execfile(...), runpy.run_path/run_module(...).
EXEC_CALL = re.compile(r"\bexec(?:file)?\s*\(|\brunpy\.run_(?:path|module)\s*\(")
HELP_TIMEOUT_SECONDS = 120


def yaml_files(root: Path) -> list[Path]:
    """Every YAML file under ``root`` (params.yaml copies above all)."""
    return sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in {".yaml", ".yml"})


def scripts(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)


def _ssmdp_names(tree: ast.Module) -> set[str]:
    """Names bound by ``import ssmdp...`` or ``from ssmdp... import ...`` anywhere in the file."""
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "ssmdp" or alias.name.startswith("ssmdp."):
                    names.add(alias.asname or alias.name.split(".")[0])
        elif (
            isinstance(node, ast.ImportFrom)
            and node.level == 0
            and node.module
            and (node.module == "ssmdp" or node.module.startswith("ssmdp."))
        ):
            names.update(alias.asname or alias.name for alias in node.names if alias.name != "*")
    return names


def _root_name(node: ast.expr) -> str | None:
    while isinstance(node, ast.Attribute | ast.Subscript):
        node = node.value
    return node.id if isinstance(node, ast.Name) else None


def patches(source: str) -> list[str]:
    """The lines of ``source`` that exec another file or assign to an attribute of something
    imported from ssmdp (``S.QNetwork = ...``, ``setattr(S, ...)``, ``del S.x``)."""
    found = [
        f"{n}: {line.strip()}" for n, line in enumerate(source.splitlines(), 1) if EXEC_CALL.search(line)
    ]
    try:
        tree = ast.parse(source)
    except SyntaxError as error:
        return [*found, f"does not parse: {error}"]
    bound = _ssmdp_names(tree)
    lines = source.splitlines()
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign | ast.AugAssign | ast.AnnAssign | ast.Delete):
            targets = node.targets if isinstance(node, ast.Assign | ast.Delete) else [node.target]
            stack = list(targets)
            while stack:
                target = stack.pop()
                if isinstance(target, ast.Tuple | ast.List):
                    stack.extend(target.elts)
                elif isinstance(target, ast.Starred):
                    stack.append(target.value)
                elif isinstance(target, ast.Attribute) and _root_name(target) in bound:
                    found.append(f"{node.lineno}: {lines[node.lineno - 1].strip()}")
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id in {"setattr", "delattr"}
            and node.args
            and _root_name(node.args[0]) in bound
        ):
            found.append(f"{node.lineno}: {lines[node.lineno - 1].strip()}")
    return found


def patching_scripts(root: Path) -> dict[str, list[str]]:
    out = {}
    for path in scripts(root):
        hits = patches(path.read_text(encoding="utf-8"))
        if hits:
            out[str(path.relative_to(root))] = hits
    return out


def help_failures(root: Path, cwd: Path = REPO) -> dict[str, str]:
    """Each script under ``root`` whose ``--help`` does not exit 0, with the end of its output."""
    failures = {}
    for path in scripts(root):
        try:
            done = subprocess.run(
                [sys.executable, str(path), "--help"],
                cwd=cwd,
                capture_output=True,
                text=True,
                timeout=HELP_TIMEOUT_SECONDS,
            )
        except subprocess.TimeoutExpired:
            failures[str(path.relative_to(root))] = f"no answer within {HELP_TIMEOUT_SECONDS} s"
            continue
        if done.returncode != 0:
            failures[str(path.relative_to(root))] = (done.stdout + done.stderr)[-600:]
    return failures


def folders_without_readme(root: Path) -> list[str]:
    return sorted(
        p.name
        for p in root.iterdir()
        if p.is_dir() and p.name != "__pycache__" and not (p / "README.md").is_file()
    )


# --- experiments/ --------------------------------------------------------------------------------


def test_experiments_hold_folders():
    assert (EXPERIMENTS / "README.md").is_file()
    assert [p for p in EXPERIMENTS.iterdir() if p.is_dir()], "experiments/ has no folders"


def test_no_params_copies_under_experiments():
    found = [str(p.relative_to(REPO)) for p in yaml_files(EXPERIMENTS)]
    assert not found, f"YAML files under experiments/ (state the keys changed in the README instead): {found}"


def test_no_script_under_experiments_execs_or_monkeypatches_ssmdp():
    found = patching_scripts(EXPERIMENTS)
    assert not found, f"scripts that exec other files or patch ssmdp: {found}"


def test_every_script_under_experiments_answers_help():
    failures = help_failures(EXPERIMENTS)
    assert not failures, f"scripts whose --help fails: {failures}"


def test_every_experiment_folder_has_a_readme():
    missing = folders_without_readme(EXPERIMENTS)
    assert not missing, f"folders under experiments/ without README.md: {missing}"


# --- the checks themselves fail on what they exist to catch ---------------------------------------


def test_a_params_copy_is_found_however_deep(tmp_path):
    (tmp_path / "run" / "sub").mkdir(parents=True)
    (tmp_path / "run" / "README.md").write_text("# run\n")
    (tmp_path / "run" / "metrics.json").write_text("{}\n")
    assert yaml_files(tmp_path) == []
    (tmp_path / "run" / "sub" / "params.yaml").write_text("tasks: [Hopper-v5]\n")
    (tmp_path / "run" / "other.yml").write_text("a: 1\n")
    assert [p.name for p in yaml_files(tmp_path)] == ["other.yml", "params.yaml"]


@pytest.mark.parametrize(
    "source",
    [
        "import ssmdp.sarsa as S\nS.QNetwork = object\n",
        "import ssmdp.sarsa\nssmdp.sarsa.QNetwork = object\n",
        "from ssmdp import sarsa\nsarsa.QNetwork = object\n",
        "from ssmdp.sarsa import QNetwork\nQNetwork.forward = None\n",
        "from ssmdp import sarsa as s\ns.settings.iterations += 1\n",
        "import ssmdp.sarsa as S\nS.a, x = 1, 2\n",
        "import ssmdp.sarsa as S\nsetattr(S, 'QNetwork', object)\n",
        "def f():\n    import ssmdp.mdp as m\n    m.SAMDP = None\n",
        "exec(open('other.py').read())\n",
        "import runpy\nrunpy.run_path('other.py')\n",
    ],
)
def test_patches_are_found(source):
    assert patches(source), source


@pytest.mark.parametrize(
    "source",
    [
        "import argparse\nimport ssmdp.sarsa as S\nnet = S.QNetwork(3, 1, [8])\nnet.hidden = [8]\n",
        "from ssmdp.config import load_params\nparams = load_params('params.yaml')\n",
        "import numpy as np\nnp.random.seed = None\n",  # not ssmdp: not this test's concern
        "import ssmdp.sarsa as S\nx = S.QNetwork\n",
    ],
)
def test_plain_use_of_ssmdp_is_not_a_patch(source):
    assert patches(source) == [], source


def test_help_is_run_for_every_script(tmp_path):
    (tmp_path / "ok").mkdir()
    (tmp_path / "ok" / "tool.py").write_text(
        "import argparse\n"
        "parser = argparse.ArgumentParser(description='a side run')\n"
        "parser.add_argument('--task', default='Hopper-v5')\n"
        "parser.parse_args()\n"
    )
    assert help_failures(tmp_path, cwd=tmp_path) == {}
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "positional.py").write_text(
        "import sys\ntask, steps = sys.argv[1], int(sys.argv[2])\n"
    )
    assert list(help_failures(tmp_path, cwd=tmp_path)) == [str(Path("bad") / "positional.py")]


def test_a_folder_without_readme_is_found(tmp_path):
    (tmp_path / "with").mkdir()
    (tmp_path / "with" / "README.md").write_text("# with\n")
    (tmp_path / "without").mkdir()
    (tmp_path / "without" / "run.log").write_text("score 1\n")
    assert folders_without_readme(tmp_path) == ["without"]
