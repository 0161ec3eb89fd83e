# lunarmc: two commands do everything on a fresh machine.
#   make study   create .venv if missing, install, run the default study into results/
#   make test    same setup, then the test suite
# Other targets: make bench, make lock (regenerate .ci/constraints.txt), make dry-run, make clean

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
CONSTRAINTS := .ci/constraints.txt
STAMP := $(VENV)/.lunarmc-installed
CONFIG ?= config/default.yaml
CORES ?= all
PYTEST_ARGS ?=

# One BLAS thread per process: the workflow runs one job per core, and multi-threaded
# OpenBLAS made SciPy's small density estimates (ranking) ~30x slower on 2 cores.
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1

.PHONY: setup study test bench lock dry-run lint clean

# Idempotent: re-runs the install only when pyproject.toml or the lock file changed.
$(STAMP): pyproject.toml $(CONSTRAINTS)
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --upgrade "pip>=24"
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c $(CONSTRAINTS) -e ".[dev]"
	@touch $(STAMP)

setup: $(STAMP)

# The config is validated by the CLI first: a config file Snakemake cannot parse at all (empty,
# binary) would otherwise stop Snakemake with a message that does not name the file.
study: setup
	$(BIN)/lunarmc config validate --config $(CONFIG)
	$(BIN)/snakemake --cores $(CORES) --configfile $(CONFIG)
	@name=$$($(BIN)/lunarmc config show --config $(CONFIG) | $(BIN)/python -c 'import json,sys; print(json.load(sys.stdin)["study"]["name"])'); \
	  $(BIN)/snakemake --cores 1 --configfile $(CONFIG) --report results/$$name/report.html && \
	  echo "report: results/$$name/report.md and results/$$name/report.html"

dry-run: setup
	$(BIN)/lunarmc config validate --config $(CONFIG)
	$(BIN)/snakemake --cores $(CORES) --configfile $(CONFIG) --dry-run

lint: setup
	$(BIN)/snakemake --lint --configfile $(CONFIG)

test: setup
	$(BIN)/python -m pytest $(PYTEST_ARGS)

bench: setup
	@mkdir -p results/bench
	$(BIN)/python bench/run_all.py --out results/bench

# Regenerate the lock file from the ranges in pyproject.toml (in a throw-away venv).
lock:
	rm -rf .lock-venv
	$(PYTHON) -m venv .lock-venv
	.lock-venv/bin/python -m pip install --quiet --upgrade "pip>=24"
	.lock-venv/bin/python -m pip install --quiet -e ".[dev]"
	.lock-venv/bin/python -m pip freeze --exclude-editable --all | grep -v -E '^(pip|setuptools|wheel)==' > $(CONSTRAINTS)
	rm -rf .lock-venv
	@echo "wrote $(CONSTRAINTS)"

clean:
	rm -rf .snakemake results/* && touch results/.gitkeep
