"""The README and the docs: their result tables are the committed ones, the README stays short, the
prose describes the artefact (no word about how it was built), and every link resolves.

The README's tables sit between marker comments (``<!-- table1 -->`` … ``<!-- /table1 -->``, and
likewise ``timing-gain``; ``paper-victims`` sits in ``docs/paper_victims.md``). Each row there is
checked against the file the report or ``ssmdp.paper_victims`` wrote, so a rerun that changes the
numbers fails here until the text shows the new ones, and pasting the new table makes it pass again.
"""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest

from ssmdp.report import ROWS

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
MAX_README_BYTES = 12_000
#: Words that say how or when the artefact was built rather than what it is.
PROCESS_WORDS = re.compile(r"session|issue ?#|#[0-9]+|this machine|budget", re.IGNORECASE)
#: The rows of the paper's Table 1 that every README Table 1 shows.
TABLE1_METHODS = ("none", "optimal_attack", "tentative_frame", "optimal_frame")


def _readme() -> str:
    return README.read_text(encoding="utf-8")


def _block(text: str, name: str) -> str:
    """The text between ``<!-- name -->`` and ``<!-- /name -->`` (exactly one such block)."""
    blocks = re.findall(rf"<!-- {re.escape(name)} -->\n(.*?)<!-- /{re.escape(name)} -->", text, re.DOTALL)
    assert len(blocks) == 1, f"README.md needs exactly one <!-- {name} --> … <!-- /{name} --> block"
    return blocks[0]


def _tables(text: str) -> list[list[str]]:
    """The markdown tables of ``text``: maximal runs of lines starting with ``|``, as line lists."""
    tables, current = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            current.append(line.rstrip())
        elif current:
            tables.append(current)
            current = []
    return tables


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _body(table: list[str]) -> list[str]:
    """A table's rows without its header and separator line."""
    return [line for line in table[2:] if not set(line) <= set("|-: ")]


# --- Table 1 ---------------------------------------------------------------------------------


def test_readme_table1_rows_are_the_committed_ones():
    shown = _tables(_block(_readme(), "table1"))
    assert len(shown) == 1, "the table1 block holds one table"
    (readme_table,) = shown
    committed = _tables((REPO / "results" / "table1.md").read_text(encoding="utf-8"))[0]
    assert readme_table[0] == committed[0], "Table 1's header differs from results/table1.md"
    stale = [row for row in _body(readme_table) if row not in _body(committed)]
    assert not stale, f"README rows not in results/table1.md: {stale}"
    labels = {_cells(row)[0] for row in _body(readme_table)}
    missing = {"epsilon", *(ROWS[m] for m in TABLE1_METHODS)} - labels
    assert not missing, f"README's Table 1 lacks the rows {sorted(missing)}"


# --- timing gain -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "committed_file"), [("timing-gain", "timing_gain.md"), ("rates", "rates.md")]
)
def test_readme_result_rows_are_the_committed_ones(name, committed_file):
    block = _block(_readme(), name)
    committed_path = REPO / "results" / committed_file
    shown = _tables(block)
    if not committed_path.is_file():
        assert not shown, f"the README shows a {name} table, but results/{committed_file} does not exist"
        assert f"results/{committed_file}" in block
        return
    committed = _tables(committed_path.read_text(encoding="utf-8"))
    assert shown, f"results/{committed_file} exists: the README's {name} block should show its table"
    committed_rows = {row for table in committed for row in _body(table)}
    committed_headers = {table[0] for table in committed}
    for table in shown:
        assert table[0] in committed_headers, f"header not in results/{committed_file}: {table[0]}"
        stale = [row for row in _body(table) if row not in committed_rows]
        assert not stale, f"README rows not in results/{committed_file}: {stale}"


# --- the released victims --------------------------------------------------------------------

_MEAN_STD = re.compile(r"^(-?[\d,]+(?:\.\d+)?) ± ([\d,]+(?:\.\d+)?)(?: \((\d+(?:\.\d+)?)\))?$")


def _decimals(number: str) -> int:
    return len(number.split(".")[1]) if "." in number else 0


def _shows(printed: str, value: float) -> bool:
    """Whether ``printed`` is ``value`` rounded to the decimals ``printed`` has."""
    return abs(float(printed.replace(",", "")) - value) <= 0.5 * 10 ** -_decimals(printed) + 1e-9


def _check_cell(cell: str, mean: float, std: float, rate: float | None, where: str) -> None:
    m = _MEAN_STD.match(cell)
    assert m, f"{where}: cannot read {cell!r} as 'mean ± std (rate)'"
    assert _shows(m[1], mean) and _shows(m[2], std), f"{where}: {cell!r}, committed {mean} ± {std}"
    if m[3] is not None:
        assert rate is not None and _shows(m[3], rate), f"{where}: rate in {cell!r}, committed {rate}"


def test_paper_victims_rows_are_the_committed_ones():
    shown = _tables(_block((REPO / "docs" / "paper_victims.md").read_text(encoding="utf-8"), "paper-victims"))
    assert len(shown) == 1, "the paper-victims block holds one table"
    ours = pd.read_csv(REPO / "results" / "paper_victims.csv").set_index(["task", "method"])
    paper = pd.read_csv(REPO / "references" / "paper_table1.csv", comment="#").set_index(["task", "method"])
    method_of = {label: method for method, label in ROWS.items()}
    seen = []
    for row in _body(shown[0]):
        task, label, here, theirs = _cells(row)[:4]
        assert label in method_of, f"unknown method {label!r} in {row}"
        key = (task, method_of[label])
        assert key in ours.index, f"{key} is not in results/paper_victims.csv"
        assert key not in seen, f"{key} shown twice"
        seen.append(key)
        r = ours.loc[key]
        rate = None if key[1] == "none" else float(r["attack_rate"])
        _check_cell(here, float(r["mean"]), float(r["std"]), rate, f"{key}, released victim")
        if key in paper.index:
            p = paper.loc[key]
            _check_cell(theirs, float(p["mean"]), float(p["std"]), None, f"{key}, paper")
        else:
            assert theirs == "—", f"{key}: the paper has no number, the README shows {theirs!r}"
    assert {t for t, _ in seen} == set(ours.index.get_level_values("task")), "a task of the CSV is missing"


# --- size, voice, links ----------------------------------------------------------------------


def test_readme_is_at_most_12_kb():
    size = len(README.read_bytes())
    assert size <= MAX_README_BYTES, f"README.md is {size} bytes; move detail to docs/"


def _product_texts() -> list[Path]:
    return [
        README,
        *sorted((REPO / "docs").glob("*.md")),
        *sorted((REPO / "experiments").glob("**/README.md")),
    ]


@pytest.mark.parametrize("path", _product_texts(), ids=lambda p: str(p.relative_to(REPO)))
def test_docs_speak_of_the_artefact_not_of_its_making(path):
    hits = [
        f"{n}: {line.strip()}"
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if PROCESS_WORDS.search(line)
    ]
    assert not hits, f"process words in {path.relative_to(REPO)}:\n" + "\n".join(hits)


def test_params_comments_speak_of_the_artefact_not_of_its_making():
    hits = [
        f"{n}: {line.strip()}"
        for n, line in enumerate((REPO / "params.yaml").read_text(encoding="utf-8").splitlines(), 1)
        if "#" in line and PROCESS_WORDS.search(line[line.index("#") + 1 :])
    ]
    assert not hits, "process words in params.yaml comments:\n" + "\n".join(hits)


@pytest.mark.parametrize("path", _product_texts(), ids=lambda p: str(p.relative_to(REPO)))
def test_doc_links_resolve(path):
    text = path.read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    broken = [t for t in targets if "://" not in t and not (path.parent / t).exists()]
    assert not broken, f"links in {path.relative_to(REPO)} that point nowhere: {broken}"
