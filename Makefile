# bnrl: every target installs what it needs into .venv first (a fresh machine needs only Python 3.11).
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.bnrl-installed
PORT   ?= 8888

.PHONY: install demo test lint bench lab clean notebooks-sync

$(BIN)/python:
	$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "bnrl needs Python >= 3.11, found " + sys.version'
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --upgrade --quiet pip
	$(BIN)/python -m pip install --quiet -e '.[notebooks,dev]'
	touch $(STAMP)

install: $(STAMP)

## make demo: run every tutorial notebook in quick mode and write reports/index.html
demo: install
	$(BIN)/bnrl report --quick --notebooks notebooks --out reports

## make test: lint, then the whole test suite (notebooks included, in quick mode)
test: install lint
	$(BIN)/python -m pytest

lint: install
	$(BIN)/ruff check bnrl tests benchmarks notebooks/*.py

## make bench: the benchmarks under benchmarks/, results in benchmarks/results/ (ONLY=name runs one)
bench: install
	$(BIN)/python -m pip install --quiet -e '.[bench]'
	$(BIN)/python benchmarks/run_all.py $(if $(ONLY),--only $(ONLY))

## make lab: JupyterLab on 127.0.0.1 with a fresh token, opening notebooks/
lab: install
	$(BIN)/jupyter lab --ip=127.0.0.1 --port=$(PORT) --no-browser --notebook-dir=notebooks \
		--IdentityProvider.token=$$($(BIN)/python -c 'import secrets; print(secrets.token_hex(16))') \
		$$([ "$$(id -u)" = 0 ] && echo --allow-root)

## make notebooks-sync: regenerate each .ipynb (no outputs) from its reviewed .py:percent source
notebooks-sync: install
	$(BIN)/jupytext --to ipynb notebooks/[0-9][0-9]_*.py

clean:
	rm -rf reports .pytest_cache
