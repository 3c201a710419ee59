# bayes_gpdm: two commands set everything up on a fresh machine.
#   make report   creates the environment and runs the main job on the bundled walks (five
#                 trained on, walker/0walk_forward held out)
#   make test     creates the environment and runs the whole test suite
#   make fuzz     the file readers' fuzz tests with 20 times the examples of make test
#   make docs     the documentation site in site/ (open site/index.html; no network needed)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= reports/walks
# the main job's training set: the bundled walks less one held out. The held-out one is the
# straight walker walk: the training set keeps a straight walk (walk, whose first frame starts
# the rollouts as in the one-clip reports) and both turning directions, so the held-out score
# asks whether the models generalise to another take of a gait they were trained on, not to a
# turn whose direction they never saw
TRAIN_WALKS  ?= walk walker/turn_left0 walker/turn_left1 walker/turn_right0 walker/turn_right1
HELDOUT_WALK ?= walker/0walk_forward
# test processes (pytest-xdist): one per core of the 2-core CI machine; each test file runs
# whole in one process, so a module's fixtures (the tiny report) are built once, but for the
# few tests tests/conftest.py splits off; groups go out longest first (tests/conftest.py)
TEST_WORKERS ?= 2
# one OpenBLAS thread for JAX CPU LAPACK calls on small matrices (see bayes_gpdm/__init__.py)
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: env test fuzz docs docs-clean report report-quick study lint bench-fk bench-speed bench-uncertainty stance clean

env: $(STAMP)

# the packages go in with uv (from PyPI, into the venv): the same versions pip resolves, in
# about 30 s against pip's 2.5 minutes on a fresh machine (measured on the 2-core machine, no
# download cache), which is most of CI's set-up; pip stays in the venv for the user
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip uv
	$(BIN)/uv pip install --quiet --python $(BIN)/python --compile-bytecode -e '.[test]'
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/ruff check bayes_gpdm tests scripts
	$(BIN)/python scripts/check_imports.py
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder --durations=25

# the reader fuzzing of tests/test_fuzz_readers.py (make test runs it too, with the same
# derandomized examples each time) with FUZZ_SCALE times the examples, fresh random ones each
# run; a failure is kept in .hypothesis/ and replayed first by the next make fuzz
FUZZ_SCALE ?= 20
fuzz: $(STAMP)
	BAYES_GPDM_FUZZ_SCALE=$(FUZZ_SCALE) BAYES_GPDM_FUZZ_RANDOM=1 \
		$(BIN)/python -m pytest -q -s -p no:cacheprovider --durations=15 tests/test_fuzz_readers.py

# the documentation site (mkdocs.yml): the notebooks executed into DOCS_NOTEBOOKS under
# DOCS_NOTEBOOK_PRESET (ci by default: the four run in 6 to 9 minutes on 2 cores, where the
# researcher's full preset takes from minutes to an hour or more each; each rendered notebook
# prints its preset in its first cell), each one again only when its .ipynb or the preset
# changed (DOCS_FORCE=1 runs them all, e.g. after a library change the outputs should show);
# then the site, built with warnings as errors, to site/
DOCS_NOTEBOOK_PRESET ?= ci
# DOCS_NOTEBOOKS: a folder named notebooks (scripts/mkdocs_hooks.py adds it as the site's)
DOCS_NOTEBOOKS ?= build/docs/notebooks
docs: $(STAMP)
	$(BIN)/python scripts/execute_notebooks.py --preset $(DOCS_NOTEBOOK_PRESET) \
		--out $(DOCS_NOTEBOOKS) $(if $(DOCS_FORCE),--force)
	BAYES_GPDM_DOCS_NOTEBOOKS=$(DOCS_NOTEBOOKS) NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

docs-clean:
	rm -rf site build/docs

report: $(STAMP)
	$(BIN)/bayes-gpdm report $(TRAIN_WALKS) --heldout $(HELDOUT_WALK) --out $(OUT)

report-quick: $(STAMP)
	$(BIN)/bayes-gpdm report $(TRAIN_WALKS) --heldout $(HELDOUT_WALK) --quick --out $(OUT)

# the study of the bundled walks (studies/bundled_walks.toml: each walk alone x 3 seeds, quick
# preset) on a local Dask cluster of one worker process per core; STUDY_WORKERS to change it
STUDY_CONFIG ?= studies/bundled_walks.toml
study: $(STAMP)
	$(BIN)/bayes-gpdm study $(STUDY_CONFIG) $(if $(STUDY_WORKERS),--workers $(STUDY_WORKERS))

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
