# Two commands do all set-up: `make demo` and `make test`. Both (re)build .venv from the pinned
# requirements.lock when it is missing or older than the lock/pyproject.
PYTHON ?= python3
VENV   := .venv
STAMP  := $(VENV)/.videodex-stamp
PY     := $(VENV)/bin/python
export MUJOCO_GL ?= egl
export PYTHONHASHSEED := 0

.PHONY: demo test lint bench clean-venv

$(STAMP): requirements.lock pyproject.toml
	@echo ">> bootstrapping $(VENV) from requirements.lock"
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --quiet --disable-pip-version-check --no-deps -r requirements.lock
	$(PY) -m pip install --quiet --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	$(PY) -c "import videodex, torch, numpy; print('videodex', videodex.__version__, 'torch', torch.__version__, 'numpy', numpy.__version__)"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/videodex demo

test: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks
	$(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check --fix src tests benchmarks
	$(VENV)/bin/ruff format src tests benchmarks

bench: $(STAMP)
	@for b in benchmarks/*.py; do echo ">> $$b"; $(PY) $$b || exit 1; done

clean-venv:
	rm -rf $(VENV)
