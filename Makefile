# Every target builds its own virtual environment from the project's files, so a fresh clone
# needs nothing installed by hand beyond Python 3.11+.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
DOCS_STAMP := $(VENV)/.docs-stamp

.PHONY: test report bench lint format venv clean xval docs distributed bytecode

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,fast]' || \
		{ echo "fast extra (numba) not installable: the pure-Python engine is used"; \
		  $(BIN)/python -m pip install --quiet -e '.[test]'; }
	touch $(STAMP)

venv: $(STAMP)

# The package's bytecode, written ahead: where PYTHONDONTWRITEBYTECODE is set (as on the machines
# we build on) every process would otherwise compile the package from source as it imports it,
# about 0.4 s of CPU each (the report's main process and its workers' server, every command a
# test starts). Up to date in well under a second; a stale file is simply recompiled in memory.
bytecode: $(STAMP)
	$(BIN)/python -m compileall -q quadanalysis

# The suite runs on every core (pytest-xdist); the tests of one expensive fixture stay on one
# worker (tests/conftest.py). TEST_WORKERS=0 runs it in this process alone. BLAS on one thread
# per process, as the commands run it (quadanalysis.cli): the tests' matrices are tiny and the
# workers already fill the cores.
TEST_WORKERS ?= auto
test: bytecode
	OPENBLAS_NUM_THREADS=$${OPENBLAS_NUM_THREADS:-1} \
		$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder

report: bytecode
	$(BIN)/quadanalysis report --out reports

# The independent cross-check against RotorPy: installs the optional extra `xval` (rotorpy and
# what it pulls in) into the same environment and runs its tests, which `make test` skips
# without it. Once installed, `make report` includes the cross-check appendix.
xval: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,xval]'
	$(BIN)/python -m pytest -q tests/test_xval.py tests/test_xval_conventions.py

# Campaigns on Dask distributed: installs the optional extra `distributed` and runs the executor
# tests, whose Dask case `make test` skips without it.
distributed: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,distributed]'
	$(BIN)/python -m pytest -q tests/test_executors.py

bench: bytecode
	$(BIN)/python -m pip install --quiet -e '.[test,bench]' || echo "bench extra (cvxpy, clarabel) not installable: comparisons against cvxpy are skipped"
	$(BIN)/python bench/run.py

# The docs extra (Sphinx, numpydoc) is installed into the same .venv on first use.
$(DOCS_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	$(BIN)/python -m sphinx -b html -q -W --keep-going docs docs/_build/html
	@echo "docs written to docs/_build/html/index.html"

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

clean:
	rm -rf $(VENV) reports/* build *.egg-info docs/_build docs/_generated
