# Two entry points for a fresh machine (README): `make run` and `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup run test test-e2e test-studies test-slow bench bench-readme records records-flight records-survey docs notebooks clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[test]"
	touch $@

# The main job: identify the Table 5 parameters from the bundled theta = 0 record.
run: setup
	$(BIN)/identify fit --theta 0

# The default tier: the library (tests/flexjax) and the application in process
# (tests/identify), slow tests excluded.
test: setup
	$(BIN)/python -m pytest

# The other tier: whole processes (tests/e2e: CLI fits, the Dask survey, the notebook) and
# the slow tests of every folder.
test-e2e: setup
	$(BIN)/python -m pytest -m "e2e or slow"

# The statistical studies over 30 noise seeds (benchmarks/gaps.py, benchmarks/cts_recovery.py),
# tens of minutes each: not in .ci/run; their results are in benchmarks/results/.
test-studies: setup
	$(BIN)/python -m pytest -m study

test-slow: setup
	$(BIN)/python -m pytest -m slow

bench: setup
	$(BIN)/pip install --quiet -e ".[bench]"
	$(BIN)/python benchmarks/simulate.py

# benchmarks/README.md from benchmarks/results/*.json (benchmarks/make_readme.py).
bench-readme:
	$(PY) benchmarks/make_readme.py

records: setup
	PATH=$(abspath $(BIN)):$$PATH bash identify/data/records/make_records.sh

# Flight-like records from the independent NumPy/SciPy model (identify/data/README.md).
records-flight: setup
	PATH=$(abspath $(BIN)):$$PATH bash identify/data/records/make_flight_like.sh

# The survey's full-turn set, from the independent NumPy/SciPy model (identify/data/README.md).
records-survey: setup
	PATH=$(abspath $(BIN)):$$PATH bash identify/data/records/make_survey_set.sh

# The transcripts and quoted results of README.md and docs/ (docs/make_docs.py runs the
# commands; minutes: it runs full fits). `make docs DOCS_ARGS=--cheap` for the quick ones.
docs: setup
	$(BIN)/python docs/make_docs.py $(DOCS_ARGS)

# The notebooks executed and stored with their figures (notebooks/execute.py; minutes).
notebooks: setup
	$(BIN)/python notebooks/execute.py

clean:
	rm -rf $(VENV) runs .pytest_cache
