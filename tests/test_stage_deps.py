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


#: The one stage without a notebook: it validates params.yaml (ssmdp.stage --check-params).
CHECK_PARAMS = "check_params"


@pytest.mark.parametrize("name", sorted(set(STAGES) - {CHECK_PARAMS}))
def test_stage_deps_are_the_modules_its_notebook_uses(name):
    stage = STAGES[name].get("do", STAGES[name])
    deps = stage["deps"]
    (notebook,) = [d for d in deps if d.endswith(".ipynb")]
    cells = json.loads((REPO / notebook).read_text())["cells"]
    code = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
    listed = {d for d in deps if d.startswith("ssmdp/")}
    assert listed == _closure(_ssmdp_imports(code))


def test_config_holds_only_the_schema():
    """ssmdp/config.py is no stage's dep, so it may hold no behaviour: besides pydantic models and
    their validators, only the loaders of params.yaml (episode seeds live in ssmdp/seeds.py, the PPO
    override merge in ssmdp/ppo.py, both deps of the stages that use them)."""
    tree = ast.parse((REPO / "ssmdp" / "config.py").read_text())
    validators = {"model_validator", "field_validator"}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            assert node.name.startswith("_") or node.name in {"load_params", "parse_params"}, node.name
        if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):  # private: the loaders
            for item in node.body:
                if isinstance(item, ast.FunctionDef):
                    names = {
                        getattr(d, "id", getattr(getattr(d, "func", None), "id", None))
                        for d in item.decorator_list
                    }
                    assert names & validators, f"{node.name}.{item.name} is behaviour in config.py"


def test_the_warm_start_is_a_dep_of_the_adversary_stage_only():
    users = {name for name, spec in STAGES.items() if "ssmdp/warm_start.py" in spec.get("do", spec)["deps"]}
    assert users == {"adversary"}


def test_every_stage_runs_after_the_params_check():
    """A plain ``dvc repro`` validates params.yaml first: every stage depends on the check's out."""
    mark = STAGES[CHECK_PARAMS]["outs"][0]
    mark = next(iter(mark)) if isinstance(mark, dict) else mark
    assert STAGES[CHECK_PARAMS]["deps"] == ["params.yaml", "ssmdp/config.py"]
    for name, spec in STAGES.items():
        if name != CHECK_PARAMS:
            assert mark in spec.get("do", spec)["deps"], name
