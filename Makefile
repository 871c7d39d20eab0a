# The two contract commands (see README): `make demo` and `make test`.
# Both create the virtual environment on first use; nothing has to be installed by hand.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# A regular (non-editable) install: it is what users get, and it cannot be shadowed by the
# package folders of the source tree. Any source change triggers a reinstall.
SOURCES := $(shell find fsm_* -name '*.py' -o -name '*.yaml' -o -name '*.csv' -o -name 'package.xml' 2>/dev/null)
PKGS   := fsm_msgs_py fsm_runtime fsm_control fsm_plant_sim fsm_vibration fsm_bag fsm_analysis fsm_bringup
DEMO_ARGS ?=
PYTEST_ARGS ?=
# The Foxglove bridge test's client: the official JS libraries, versions pinned by the lock file.
NODE_CLIENT := tests/fsm_bringup/foxglove_client
NODE_STAMP  := $(NODE_CLIENT)/node_modules/.installed

.PHONY: venv demo quick-demo experiment test lint typecheck pytest bench clean system-deps lock

venv: $(STAMP)

$(STAMP): pyproject.toml constraints.txt $(SOURCES)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	rm -rf build  # setuptools reuses build/lib: a module removed from the tree must not linger
	$(BIN)/python -m pip install --quiet -c constraints.txt '.[dev]'
	$(BIN)/python -m fsm_analysis.compiled  # compile the numba code into its cache once
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/fsm-demo $(DEMO_ARGS)

quick-demo: $(STAMP)
	$(BIN)/fsm-demo --quick $(DEMO_ARGS)

experiment: $(STAMP)
	$(BIN)/fsm-experiment paper

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy $(PKGS)

$(NODE_STAMP): $(NODE_CLIENT)/package.json $(NODE_CLIENT)/package-lock.json
	cd $(NODE_CLIENT) && npm ci --no-audit --no-fund --loglevel=error
	touch $(NODE_STAMP)

# nftables (Debian) drops packets on the two-computer test's link; the tests run as root here.
system-deps:
	command -v nft >/dev/null || apt-get install -y -qq --no-install-recommends nftables \
	  || (apt-get update -qq && apt-get install -y -qq --no-install-recommends nftables)

pytest: $(STAMP) $(NODE_STAMP) system-deps
	$(BIN)/python -m pytest $(PYTEST_ARGS)

test: lint typecheck pytest

bench: $(STAMP)
	$(BIN)/python bench/laws.py
	$(BIN)/python bench/engine.py
	$(BIN)/python bench/graph.py
	$(BIN)/python bench/recorder.py

# Re-resolve pyproject.toml's ranges in a scratch environment and record what they gave.
lock:
	rm -rf .venv-lock && $(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install --quiet --upgrade pip
	.venv-lock/bin/python -m pip install --quiet '.[dev]'
	(grep '^#' constraints.txt; .venv-lock/bin/python -m pip freeze --exclude fsm-suite) > constraints.new
	mv constraints.new constraints.txt && rm -rf .venv-lock

clean:
	rm -rf $(VENV) build install log .mypy_cache .ruff_cache .pytest_cache .hypothesis $(NODE_CLIENT)/node_modules
