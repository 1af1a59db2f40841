# Two commands for a newcomer: `make run` and `make test` (see README).
VENV ?= .venv
PYTHON ?= python3
STAMP := $(VENV)/.installed

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e ".[test]"
	touch $(STAMP)

.PHONY: install run test lint bench
install: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/fish-run $(ARGS)

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q -p no:cacheprovider tests

lint: $(STAMP)
	$(VENV)/bin/ruff check src launch_scripts tests

bench: $(STAMP)
	$(VENV)/bin/python -m launch_scripts.bench $(ARGS)
