# Two commands do all the set-up on a fresh machine with Python 3.11:
#   make repro   — build .venv from environment.lock, install ssmdp, run the DVC pipeline
#   make test    — same .venv, run the test suite
#   make demo    — every stage on tiny settings in a scratch copy (DEST, /tmp/ssmdp-demo), a few
#                  minutes; a second demo at once refuses the copy the first holds: give it another DEST
#   make metrics — every stage's metrics, one narrow table per stage kind
#   make bench   — what the pipeline costs (benchmarks/results.json, .md); ~25 min on an idle machine
PYTHON ?= python3
VENV := .venv
DEST ?= /tmp/ssmdp-demo
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)

.PHONY: repro test lint demo bench metrics clean-venv

$(VENV)/.installed: environment.lock pyproject.toml
	$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "ssmdp needs Python >= 3.11"'
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet -r environment.lock
	$(VENV)/bin/pip install --quiet --no-deps -e .
	touch $@

# The params first: dvc repro would not read them when nothing has to rerun.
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

lint: $(VENV)/.installed
	ruff check . && ruff format --check .

clean-venv:
	rm -rf $(VENV)
