# Two commands do all the set-up on a fresh machine:  make run   (the paper reproduction)
#                                                      make test  (the whole test suite)
# Jupyter (README "Explore in Jupyter"):  make lab        (JupyterLab on notebooks/)
#                                         make notebooks  (re-execute them in place)
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-fast bench lint clean lab notebooks

# uv installs what pip would (the same versions) in about 30 s instead of 80-105 s on a fresh
# 2-core machine; pip is the fallback where uv cannot be installed. --compile-bytecode: where
# PYTHONDONTWRITEBYTECODE is set (as on this project's CI machine) nothing compiled at import is
# kept, and every process of the suite would compile jax, scipy, ... from source again (measured:
# the suite 150 s slower without it).
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet uv && \
	  $(BIN)/uv pip install --quiet --compile-bytecode --python $(BIN)/python -e ".[test]" || \
	  $(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

# The project's Jupyter kernel, registered in .venv (JupyterLab comes with the `test` extra).
KERNEL_STAMP := $(VENV)/.kernel
$(KERNEL_STAMP): $(STAMP)
	$(BIN)/python experiments/notebooks.py kernel
	touch $(KERNEL_STAMP)

run: $(STAMP)
	$(BIN)/python experiments/run.py $(ARGS)

# Every test, on every core (pytest-xdist); a module whose fixtures run whole experiments stays
# on one worker (tests/conftest.py).
# The project's own modules are byte-compiled first, for the same reason as --compile-bytecode:
# the suite starts about a hundred Python processes (workers, runs, kernels), ~0.5 s each.
test: $(STAMP)
	$(BIN)/python -m compileall -q multires_q experiments tests > /dev/null
	$(BIN)/python -m pytest -n auto --dist loadgroup $(ARGS)

test-fast: $(STAMP)
	$(BIN)/python -m compileall -q multires_q experiments tests > /dev/null
	$(BIN)/python -m pytest -n auto --dist loadgroup -m "not slow" $(ARGS)

bench: $(STAMP)
	$(BIN)/python experiments/benchmark.py $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .

# ARGS go to jupyter lab (e.g. ARGS="--no-browser --port=8899"); root (containers) needs --allow-root.
lab: $(KERNEL_STAMP)
	$(BIN)/jupyter lab --notebook-dir=notebooks $(if $(filter 0,$(shell id -u)),--allow-root) $(ARGS)

# Every notebooks/*.ipynb (or NOTEBOOKS="notebooks/01_panel_solver.ipynb ..."), executed in place
# at the documented size; 02 first makes the default run in outputs/notebook_default_run if it
# is missing. A new notebook is executed here once and listed in experiments/notebooks.py.
notebooks: $(KERNEL_STAMP)
	$(BIN)/python experiments/notebooks.py run $(NOTEBOOKS)

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
