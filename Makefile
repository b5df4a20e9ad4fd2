# mbmf: one command to set up and reproduce the paper, one to set up and run the tests.
#   make reproduce   # set up (system libs, .venv from environment.lock), then every figure and table
#   make test        # set up, then the test suite (the command CI runs)
# Other targets: make reproduce-fast (every figure and table of the shown set at its fast preset,
# stored), make lab (JupyterLab on the notebooks), make setup,
# make lint, make bench, make lock.

PYTHON ?= python3.11
JOBS   ?= 2
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup system-deps test reproduce reproduce-fast lab lint lock bench clean

setup: system-deps $(STAMP)

# Off-screen rendering needs EGL (default) or OSMesa (fallback). Installed from Debian when
# missing and apt-get is usable; skipped otherwise (rendering then needs them installed by hand).
system-deps:
	@bash scripts/system-deps.sh

$(STAMP): environment.lock pyproject.toml mbmf/_native.c
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check --require-hashes -r environment.lock
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $(STAMP)

test: setup
	$(PY) -m pytest tests notebooks examples --nbval

reproduce: setup
	$(PY) -m mbmf.reproduce
	$(PY) -m mbmf.bench --from-json docs/bench.json
	$(PY) -m mbmf reproduce --jobs $(JOBS)

reproduce-fast: setup
	$(PY) -m mbmf reproduce --preset fast --jobs $(JOBS)

# As root (a container's default user) Jupyter refuses to start without --allow-root.
lab: setup
	$(VENV)/bin/jupyter lab notebooks/ $$([ "$$(id -u)" = 0 ] && echo --allow-root)

lint: setup
	$(VENV)/bin/ruff check mbmf tests scripts
	$(VENV)/bin/ruff format --check mbmf tests scripts

bench: setup
	$(PY) -m mbmf.bench

# Regenerate the lock from pyproject.toml (needs `uv`, e.g. `pip install uv`).
# The current pins (the lock without its header) seed the output file, which uv keeps as its
# preferences: adding a dependency changes no other pin (`rm environment.lock` to re-resolve).
lock:
	tail -n +4 environment.lock > environment.lock.tmp 2>/dev/null || true
	uv pip compile pyproject.toml --extra dev --extra dask --extra build --python-version 3.11 \
	  --generate-hashes --no-header -o environment.lock.tmp
	( echo "# Generated from pyproject.toml by:"; \
	  echo "#    uv pip compile pyproject.toml --extra dev --extra dask --extra build --python-version 3.11 --generate-hashes --no-header -o environment.lock"; \
	  echo "# (see 'make lock'). Install with: pip install --require-hashes -r environment.lock"; \
	  cat environment.lock.tmp ) > environment.lock && rm environment.lock.tmp

clean:
	rm -rf $(VENV) .pytest_cache
