"""Each DVC stage lists as deps exactly the ssmdp modules its notebook imports, directly or through
other ssmdp modules (ssmdp/config.py excepted: it has no defaults, every value is a param)."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parent.parent
NOT_DEPS = {"ssmdp/config.py", "ssmdp/__init__.py"}


def _ssmdp_imports(source: str) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "ssmdp":
            if node.module == "ssmdp":
                found |= {f"ssmdp.{alias.name}" for alias in node.names}
            else:
                found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names if alias.name.startswith("ssmdp.")}
    return found


def _module_file(module: str) -> str:
    return module.replace(".", "/") + ".py"


def _closure(modules: set[str]) -> set[str]:
    seen, todo = set(), list(modules)
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        seen.add(module)
        path = REPO / _module_file(module)
        if path.is_file():
            todo += _ssmdp_imports(path.read_text())
    return {_module_file(m) for m in seen if (REPO / _module_file(m)).is_file()} - NOT_DEPS


STAGES = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]


@pytest.mark.parametrize("name", sorted(STAGES))
def test_stage_deps_are_the_modules_its_notebook_uses(name):
    stage = STAGES[name].get("do", STAGES[name])
    deps = stage["deps"]
    (notebook,) = [d for d in deps if d.endswith(".ipynb")]
    cells = json.loads((REPO / notebook).read_text())["cells"]
    code = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
    listed = {d for d in deps if d.startswith("ssmdp/")}
    assert listed == _closure(_ssmdp_imports(code))
