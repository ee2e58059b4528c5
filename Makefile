# `make demo` and `make test` each work on a fresh clone: they create .venv when missing.
# `make demo` installs what the package needs to run; `make test` adds the test extra, the
# shadow extra (the Shadow hand's model) and the ray extra (the batch's cluster engine), which
# their tests use.
# Afterwards `source .venv/bin/activate` puts `sgi-drake` on your shell's PATH.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
RUNTIME := $(VENV)/.installed-runtime
STAMP := $(VENV)/.installed

.PHONY: demo test docs dist kernels lint bench bench-update clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(RUNTIME): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $(RUNTIME)

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test,shadow,ray]'
	touch $(STAMP) $(RUNTIME)

demo: $(RUNTIME)
	$(BIN)/sgi-drake demo

# The suite on both cores (pytest-xdist), a test file per worker at a time: the tests of one
# file share its fixtures and folders. The longest files go first (tests/conftest.py's
# LONGEST_FIRST; --no-loadscope-reorder keeps that order), so both workers end together.
TEST_WORKERS ?= 2

test: $(STAMP)
	$(BIN)/ruff check sgi_drake tests benchmarks models tools
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder

# The API reference and the docs/ pages as HTML: build/docs/index.html (warnings are errors;
# tests/test_docs.py builds it too).
docs: $(STAMP)
	$(BIN)/python -m sphinx -E -W --keep-going -q -b html docs build/docs

# The sdist and the wheel (built from the sdist) into dist/; tests/test_packaging.py installs them.
dist: $(STAMP)
	$(BIN)/python -m build --outdir dist .

# The compiled kernels' shipped cache (sgi_drake/kernels/): after changing a kernel or numba.
kernels: $(STAMP)
	$(BIN)/python tools/build_kernel_cache.py

# Writes results/bench/; `make bench-update` rewrites the committed benchmarks/results.md.
bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

bench-update: $(STAMP)
	$(BIN)/python benchmarks/run.py --update

clean:
	rm -rf $(VENV) results .pytest_cache build dist
