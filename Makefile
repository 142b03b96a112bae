# Two commands do all the set-up on a fresh machine:
#   make run    -> creates .venv, installs fraglab (what serving needs), starts the service with workers
#   make test   -> adds the test tools and the Dask extra to .venv, installs the Debian tools, runs pytest
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
DATA   ?= ./fraglab-data
PORT   ?= 8000
WORKERS ?= 2
PIP    := $(BIN)/pip --disable-pip-version-check --quiet

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	@echo "installing fraglab and what it needs into $(VENV) (a few minutes on a fresh machine)"
	$(PIP) install -e .
	touch $@

$(BIN)/.installed-test: pyproject.toml $(BIN)/.installed
	@echo "installing the test tools and the Dask extra into $(VENV)"
	$(PIP) install -e '.[test,dask]'
	touch $@

.PHONY: venv venv-test sysdeps run test bench lint typecheck
venv: $(BIN)/.installed
venv-test: $(BIN)/.installed-test

sysdeps:
	bash scripts/install-system-deps.sh

run: venv
	$(BIN)/fraglab serve --host 127.0.0.1 --port $(PORT) --workers $(WORKERS) --data $(DATA)

test: venv-test sysdeps lint typecheck
	$(BIN)/python -m pytest -q

lint: venv-test
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python scripts/check_module_size.py

# mypy sees the import names (fraglab.engine, ...) through a tree of links to the folders
typecheck: venv-test
	mkdir -p $(VENV)/mypy-src/fraglab
	for d in engine service cli; do ln -sfn "$(CURDIR)/$$d" "$(VENV)/mypy-src/fraglab/$$d"; done
	MYPYPATH=$(VENV)/mypy-src $(BIN)/mypy -p fraglab.engine -p fraglab.service -p fraglab.cli

# the table of issue 34: fraglab against LAMMPS (its PyPI wheel, installed on first use),
# whole realisations at H = 3, 7, 11, 15 and the study's core-hours (about 20 minutes)
bench: venv
	$(BIN)/python bench/compare_peers.py
