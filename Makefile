# Two commands for a newcomer: `make run` and `make test` (see README).
VENV ?= .venv
CORE_VENV ?= .venv-core
PYTHON ?= python3
STAMP := $(VENV)/.installed
CORE_STAMP := $(CORE_VENV)/.installed
LINTED := src launch_scripts tests

# Byte-compile our own sources at install: an editable install leaves them as .py, so every
# process of a graph run (six) would compile ~200 modules on each start where the environment
# sets PYTHONDONTWRITEBYTECODE (0.11 s of CPU each, measured; issue 13). Python still
# recompiles a file that changed since.
BYTECODE = sh -c '"$$1/bin/python" -m compileall -q src launch_scripts > /dev/null' --

# the full install: numeric core, the ROS 2 Jazzy wheels and the test tools
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e ".[ros,test]"
	$(BYTECODE) $(VENV)
	touch $(STAMP)

# the numeric core without ROS: proves the unit tier needs no rclpy
$(CORE_STAMP): pyproject.toml
	$(PYTHON) -m venv $(CORE_VENV)
	$(CORE_VENV)/bin/pip install -q --upgrade pip
	$(CORE_VENV)/bin/pip install -q -e ".[test]"
	$(BYTECODE) $(CORE_VENV)
	touch $(CORE_STAMP)

.PHONY: install run test test-core lint bench
install: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/fish-run $(ARGS)

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q -p no:cacheprovider tests

test-core: $(CORE_STAMP)
	@if $(CORE_VENV)/bin/python -c "import rclpy" 2>/dev/null; then \
		echo "$(CORE_VENV) has rclpy: not a ROS-free environment" >&2; exit 1; fi
	$(CORE_VENV)/bin/python -m pytest -q -p no:cacheprovider -m unit tests/unit

lint: $(STAMP)
	$(VENV)/bin/ruff check $(LINTED)
	$(VENV)/bin/ruff format --check $(LINTED)
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(VENV)/bin/python -m launch_scripts.bench $(ARGS)
