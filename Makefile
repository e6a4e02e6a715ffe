# bnrl: every target installs what it needs into .venv first (a fresh machine needs only Python 3.11).
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.bnrl-installed
LOCK   := requirements.lock
PORT   ?= 8888
# make test: pytest-xdist workers (auto = one per core) and the torch/BLAS threads each worker uses
JOBS    ?= auto
THREADS ?= 1

.PHONY: install install-latest lock demo test lint bench lab clean notebooks-sync

$(BIN)/python:
	$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "bnrl needs Python >= 3.11, found " + sys.version'
	$(PYTHON) -m venv $(VENV)

# The locked set: exact versions with their hashes (requirements.lock, written by `make lock`), then bnrl
# itself without dependencies. `make install-latest` resolves the newest compatible set instead.
$(STAMP): pyproject.toml $(LOCK) | $(BIN)/python
	$(BIN)/python -m pip install --quiet --require-hashes -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

install: $(STAMP)

## make lock: re-resolve requirements.lock from pyproject.toml (UPGRADE=1 takes the newest compatible releases)
lock: | $(BIN)/python
	$(BIN)/python -m pip install --quiet 'pip-tools>=7.4'
	$(BIN)/pip-compile --quiet --extra notebooks --extra dev --generate-hashes --allow-unsafe --strip-extras \
		--no-emit-index-url --no-emit-find-links $(if $(UPGRADE),--upgrade) -o $(LOCK) pyproject.toml

## make install-latest: the newest releases pyproject.toml admits, not the lock (results may then differ by rounding)
install-latest: | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade -e '.[notebooks,dev]'
	touch $(STAMP)

## make demo: run every tutorial notebook in quick mode and write reports/index.html
demo: install
	$(BIN)/bnrl report --quick --notebooks notebooks --out reports

## make test: lint, then the whole test suite (notebooks included, in quick mode)
## (JOBS=1 runs it in one process; THREADS=2 gives each worker two torch/BLAS threads; ARGS=... goes to pytest)
test: install lint
	@start=$$(date +%s); \
	OMP_NUM_THREADS=$(THREADS) OPENBLAS_NUM_THREADS=$(THREADS) MKL_NUM_THREADS=$(THREADS) \
		$(BIN)/python -m pytest -n $(JOBS) --durations=10 $(ARGS); rc=$$?; \
	echo "make test: $$(( $$(date +%s) - start )) s wall (JOBS=$(JOBS) THREADS=$(THREADS) OPENBLAS_CORETYPE=$${OPENBLAS_CORETYPE:-default})"; \
	exit $$rc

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
