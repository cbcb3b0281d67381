# Chitrakar: `make demo` and `make test` do all set-up on a fresh machine (Python 3.11 + pip).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SRC := chitrakar tests benchmarks

FULL_VENV ?= .venv-full
FULL_BIN := $(FULL_VENV)/bin
FULL_STAMP := $(FULL_VENV)/.installed

.PHONY: install demo lint format test test-fast test-full bench serve docs clean

install: $(STAMP)

# Python 3.11 or newer, said before anything is made; a venv left by an older one (a first try
# with another PYTHON) is made again, since `venv` keeps an existing one's interpreter
NEW_ENOUGH := -c 'import sys; sys.exit(sys.version_info < (3, 11))'
define check_python
	@$(1) $(NEW_ENOUGH) 2>/dev/null || { echo "make: $(1) is not Python 3.11 or newer ($$($(1) -V 2>&1 | head -n 1)): run make again with PYTHON=python3.11" >&2; exit 1; }
	@if [ -e $(2)/bin/python ] && ! $(2)/bin/python $(NEW_ENOUGH) 2>/dev/null; then echo "$(2) has an older Python: making it again"; rm -rf $(2); fi
endef

# the numba kernels are compiled here, once (~30 s with --all), not in the first portrait
$(STAMP): pyproject.toml
	$(call check_python,$(PYTHON),$(VENV))
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	$(BIN)/chitrakar warm --all
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/chitrakar warm
	$(BIN)/chitrakar portrait sample:grace_hopper -o out/demo --seed 2026
	@echo "demo written to out/demo/: curve.json (the curve), curve.svg, curve.png (pictures), tone.png, stages.png (every stage)"
	@echo "next: .venv/bin/chitrakar plan out/demo/curve.json -o out/demo/draw.script   (or: make serve)"

lint: $(STAMP)
	$(BIN)/ruff check $(SRC)
	$(BIN)/ruff format --check $(SRC)
	$(BIN)/mypy
	$(BIN)/lint-imports --no-logo

format: $(STAMP)
	$(BIN)/ruff check --fix $(SRC)
	$(BIN)/ruff format $(SRC)

# warm first: a pull that changed a kernel's source leaves the cache cold, and the tests that pin
# a command's exact output would see the "compiling kernels once" line (a no-op when warm)
# on every core (pytest-xdist): one file per worker at a time, so the browser file runs beside
# the rest instead of after it; PYTEST_WORKERS=0 runs it in one process
PYTEST_WORKERS ?= auto
test: lint
	$(BIN)/chitrakar warm --all --quiet
	$(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) --dist loadfile

# the edit loop (at most a minute): no browser, no chitrakar processes, nothing slow; no lint
test-fast: $(STAMP)
	$(BIN)/chitrakar warm --all --quiet
	$(BIN)/python -m pytest -q -m "not browser and not subprocess and not slow"

$(FULL_STAMP): pyproject.toml
	$(call check_python,$(PYTHON),$(FULL_VENV))
	$(PYTHON) -m venv $(FULL_VENV)
	$(FULL_BIN)/python -m pip install --quiet --upgrade pip
	$(FULL_BIN)/python -m pip install --quiet -e '.[dev,maskrcnn]'
	touch $(FULL_STAMP)

# lint + every test, the PyTorch ones too (Mask R-CNN wiring; a 6 GB venv, ~2 min to create)
test-full: lint $(FULL_STAMP)
	$(FULL_BIN)/chitrakar warm --all --quiet
	$(FULL_BIN)/python -m pytest -q

serve: $(STAMP)
	$(BIN)/chitrakar serve

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/python benchmarks/pipeline.py
	$(BIN)/python benchmarks/tour.py
	$(BIN)/python benchmarks/drawing.py
	$(BIN)/python benchmarks/memory.py --baseline main
	$(BIN)/python benchmarks/photos.py --baseline main
	$(BIN)/python benchmarks/scratch.py

# docs/cli.md from every command's --help (tests/test_docs.py fails when it is stale)
docs: $(STAMP)
	$(BIN)/python docs/make_cli.py

clean:
	rm -rf $(VENV) $(FULL_VENV) out .pytest_cache .mypy_cache .ruff_cache .import_linter_cache
