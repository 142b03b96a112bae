# Two commands do all the set-up on a fresh machine:
#   make run    -> creates .venv, installs fraglab, starts the service with workers
#   make test   -> creates .venv, installs fraglab with test tools and the Dask extra, runs pytest
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
DATA   ?= ./fraglab-data
PORT   ?= 8000
WORKERS ?= 2

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install -e '.[test,dask]'
	touch $@

.PHONY: venv sysdeps run test bench lint typecheck
venv: $(BIN)/.installed

sysdeps:
	bash scripts/install-system-deps.sh

run: venv
	$(BIN)/fraglab serve --host 127.0.0.1 --port $(PORT) --workers $(WORKERS) --data $(DATA)

test: venv sysdeps lint
	$(BIN)/python -m pytest -q

lint: venv
	$(BIN)/ruff check .

# mypy sees the import names (fraglab.engine, ...) through a tree of links to the folders
typecheck: venv
	mkdir -p $(VENV)/mypy-src/fraglab
	for d in engine service cli; do ln -sfn "$(CURDIR)/$$d" "$(VENV)/mypy-src/fraglab/$$d"; done
	MYPYPATH=$(VENV)/mypy-src $(BIN)/mypy -p fraglab.engine -p fraglab.service -p fraglab.cli

bench: venv
	$(BIN)/python bench/engine_throughput.py
