# Two commands do all the set-up on a fresh machine with Python 3.11:
#   make repro   — build .venv from environment.lock, install ssmdp, run the DVC pipeline
#   make test    — same .venv, run the test suite
#   make demo    — every stage on tiny settings in a scratch copy (DEST, /tmp/ssmdp-demo), a few
#                  minutes; a second demo at once refuses the copy the first holds: give it another DEST
#   make metrics — every stage's metrics, one narrow table per stage kind
#   make bench   — what the pipeline costs (benchmarks/results.json, .md); ~25 min on an idle machine
#   make equivalent BASE=<rev> — the tiny pipeline at BASE and at the work tree, every out compared;
#                  prints `equivalent` (exit 0) or the first out that differs (exit 1); the report goes
#                  to records/equivalence/ (docs/design.md, "Changing the code")
PYTHON ?= python3
VENV := .venv
DEST ?= /tmp/ssmdp-demo
BASE ?= HEAD
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)

.PHONY: repro test lint demo bench metrics equivalent clean-venv

$(VENV)/.installed: environment.lock pyproject.toml
	$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "ssmdp needs Python >= 3.11"'
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet -r environment.lock
	$(VENV)/bin/pip install --quiet --no-deps -e .
	touch $@

# The params first, in seconds; dvc.yaml's first stage, check_params, refuses them again for a plain
# `dvc repro`.
repro: $(VENV)/.installed
	python -m ssmdp.stage --check-params params.yaml
	dvc repro

test: $(VENV)/.installed
	python -m pytest

demo: $(VENV)/.installed
	python -m ssmdp.demo --dest $(DEST)

metrics: $(VENV)/.installed
	python tools/metrics_table.py

bench: $(VENV)/.installed
	python benchmarks/bench.py

equivalent: $(VENV)/.installed
	python -m ssmdp.equivalence --base $(BASE) --record-dir records/equivalence

lint: $(VENV)/.installed
	ruff check . && ruff format --check .

clean-venv:
	rm -rf $(VENV)
