"""``dvc metrics show``, one narrow table per stage kind: a row per number, a column per task.

    python tools/metrics_table.py [dvc metrics show options, e.g. -a or --all-commits]

DVC's own view puts every key of every metrics file in one row-per-file table thousands of
characters wide; this reads the same data (``dvc metrics show --json``) and prints, per kind of
file (victim, adversary, sarsa, gate, evaluate, the report), the scalar numbers side by side.
Nested records (the adversary's scan runs, the evaluation's per-method numbers) are flattened
with dotted keys; lists are left out.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
KIND = re.compile(r"data/(?P<task>[^/]+)/(?P<kind>[^/]+)/[^/]+$")


def _flatten(record: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in record.items():
        if isinstance(value, dict):
            out |= _flatten(value, f"{prefix}{key}.")
        elif isinstance(value, int | float) and not isinstance(value, bool):
            out[f"{prefix}{key}"] = value
    return out


def _number(v: float) -> str:
    return f"{v:,.0f}" if float(v).is_integer() else f"{v:,.4g}"


def tables(metrics: dict) -> dict[str, pd.DataFrame]:
    """``dvc metrics show --json`` output → {"<revision> <kind>": key × task table}."""
    rows: dict[str, list[dict]] = {}
    for rev, content in metrics.items():
        for path, entry in content.get("data", {}).items():
            if "data" not in entry:
                continue
            m = KIND.match(path)
            kind, name = (m["kind"], m["task"]) if m else (Path(path).stem, path)
            rows.setdefault(f"{rev or 'workspace'} {kind}", []).append({"": name, **_flatten(entry["data"])})
    return {k: pd.DataFrame(r).set_index("").T for k, r in rows.items()}


def main(argv: list[str]) -> int:
    shown = subprocess.run(
        ["dvc", "metrics", "show", "--json", *argv], cwd=ROOT, capture_output=True, text=True, check=True
    )
    with pd.option_context("display.max_columns", None, "display.max_rows", None):
        for title, table in tables(json.loads(shown.stdout)).items():
            print(f"\n== {title}")
            print(table.to_string(float_format=_number))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
