"""The README's result tables are the committed ones: Table 1 as the report stage wrote it, and
the victim / adversary / released-victim tables as ``tools/results_tables.py`` prints them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _tables(text: str) -> list[str]:
    """The markdown tables of ``text``: maximal runs of lines starting with ``|``."""
    tables, current = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            current.append(line)
        elif current:
            tables.append("\n".join(current))
            current = []
    return tables


def test_readme_shows_the_committed_table1():
    readme = (REPO / "README.md").read_text()
    (table1,) = _tables((REPO / "results" / "table1.md").read_text())
    assert table1 in _tables(readme)


def test_readme_shows_the_committed_victim_and_adversary_tables():
    printed = subprocess.run(
        [sys.executable, "tools/results_tables.py"], cwd=REPO, check=True, capture_output=True, text=True
    ).stdout
    readme_tables = _tables((REPO / "README.md").read_text())
    for table in _tables(printed):
        assert table in readme_tables, table.splitlines()[0]
