# The README's two commands: `make demo` and `make test`. Both set up .venv first.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo simulate test test-fast lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,cluster]'
	touch $(STAMP)

install: $(STAMP)

# the drill of the paper's case study: simulators and planners as processes (~40 s; speedup 3:
# a 0.67 wall s slot leaves a busy laptop room for its SDP solves)
demo: $(STAMP)
	$(BIN)/groundstation drill missions/paper_case_study.toml --speedup 3 --out runs/demo

# the same game in one process, without and under each worst-case attack
simulate: $(STAMP)
	$(BIN)/groundstation simulate missions/paper_case_study.toml --attack all --out runs/simulate

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --durations=15 tests  # drills share one worker; the slowest 15 listed

# everything but the tests that start drills or simulators as OS processes (marker `drill`)
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 -m "not drill" tests

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python benchmarks/planner_step.py
	$(BIN)/python benchmarks/drill.py
	$(BIN)/python benchmarks/sim_rate.py

clean:
	rm -rf $(VENV) runs
