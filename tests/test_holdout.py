"""The hold-out episodes (``seeds.holdout``) are read once, by the confirm stage alone: no other
stage lists the key, and no other module, notebook, tool, benchmark or experiment names it."""

from __future__ import annotations

import re

import yaml

from ssmdp.config import load_params

from helpers import REPO

#: The one stage and the one module allowed to read the hold-out base.
CONFIRM_STAGE = "confirm"
CONFIRM_MODULE = "ssmdp/confirm.py"
#: The schema declares the key; this test names it.
DECLARE = {"ssmdp/config.py", "tests/test_holdout.py"}


def test_holdout_is_registered_apart_from_every_other_base():
    seeds = load_params(REPO / "params.yaml").seeds.model_dump()
    others = [v for k, v in seeds.items() if k not in ("train", "holdout")]
    assert all(abs(seeds["holdout"] - v) >= 100_000 for v in others)


def test_no_stage_but_confirm_lists_the_holdout_seeds():
    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    for name, stage in stages.items():
        params = stage.get("do", stage).get("params", [])
        keys = [next(iter(p)) if isinstance(p, dict) else p for p in params]
        reads = [k for k in keys if k in ("seeds", "seeds.holdout")]
        assert not reads or name == CONFIRM_STAGE, f"stage {name} lists {reads}"


def test_nothing_but_the_confirm_stage_names_the_holdout_seeds():
    pattern = re.compile(r"\bholdout\b")
    files = [
        p
        for folder in ("ssmdp", "notebooks", "tools", "benchmarks", "experiments", "tests")
        for p in (REPO / folder).rglob("*")
        if p.is_file() and p.suffix in (".py", ".ipynb", ".md", ".yaml", ".sh")
    ]
    readers = {
        str(p.relative_to(REPO))
        for p in files
        if pattern.search(p.read_text(encoding="utf-8", errors="ignore"))
    }
    assert readers <= DECLARE | {CONFIRM_MODULE}, sorted(readers - DECLARE - {CONFIRM_MODULE})
