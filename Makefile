# bayes_gpdm: two commands set everything up on a fresh machine.
#   make report   creates the environment and runs the main job on the bundled walk clip
#   make test     creates the environment and runs the whole test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= reports/walk
# test processes (pytest-xdist): one per core of the 2-core CI machine; each test file runs
# whole in one process, so a module's fixtures (the tiny report) are built once
TEST_WORKERS ?= 2
# one OpenBLAS thread for JAX CPU LAPACK calls on small matrices (see bayes_gpdm/__init__.py)
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: env test report report-quick lint bench-fk bench-speed bench-uncertainty stance clean

env: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/ruff check bayes_gpdm tests scripts
	$(BIN)/python scripts/check_imports.py
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile --durations=25

report: $(STAMP)
	$(BIN)/bayes-gpdm report walk --out $(OUT)

report-quick: $(STAMP)
	$(BIN)/bayes-gpdm report walk --quick --out $(OUT)

bench-speed: $(STAMP)
	$(BIN)/bayes-gpdm bench speed

bench-uncertainty: $(STAMP)
	$(BIN)/bayes-gpdm bench uncertainty --quick --history benchmarks/uncertainty_history.jsonl

lint: $(STAMP)
	$(BIN)/ruff check bayes_gpdm tests scripts
	$(BIN)/python scripts/check_imports.py

bench-fk: $(STAMP)
	$(BIN)/python scripts/bench_fk.py

stance: $(STAMP)
	$(BIN)/python scripts/stance_table.py

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis .ruff_cache
