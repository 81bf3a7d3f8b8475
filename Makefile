# Two commands for a new user: `make demo` (the main job) and `make test` (the suite).
# Both create .venv in the repository root when it is missing and install the project into it.
# (--no-compile: pip would byte-compile all 1.3 GB of the dependencies, about 20 s of a fresh install; Python
# compiles the modules a command imports on their first import instead, and keeps them; where
# PYTHONDONTWRITEBYTECODE is set, as in some container images, it compiles them again in every process: a `rig run`
# then takes about 0.8 s more, 1.7 s instead of 0.9 s for the paper's 10x10.)
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench firmware clean-venv aot mutation

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile -e '.[dev]'
	@touch $(STAMP)

# The emulator's compiled entries as C (emulator/cgen.py): built when missing or stale (its sources, the
# translator or the compiler changed; a few seconds), else only said fresh; then the native engine's translation
# of firmware/robot.ihx (emulator/native.py, about 12 s of CPU when missing). Each is compiled once; numba is not
# used. Without a C compiler everything still runs, on numba and the interpreter (numba compiles the run loop on
# first use, about a minute, cached after).
aot: $(STAMP)
	@$(BIN)/python -m emulator aot || echo "note: no compiled C entries; the emulator runs on numba"

# The main job: the paper's 10x10 example on the emulated board; writes logs/*.mcap, logs/*.rrd and a summary.
demo: aot
	$(BIN)/rig run scenarios/paper-10x10-four-obstacles.yaml --out logs/paper-10x10-four-obstacles.mcap --rrd logs/paper-10x10-four-obstacles.rrd

test: aot
	$(BIN)/python -m pytest -n 2 -q

lint: $(STAMP)
	$(BIN)/ruff check .

bench: aot
	$(BIN)/python bench/emulator_speed.py
	$(BIN)/python bench/rig_speed.py
	$(BIN)/python bench/log_writer_speed.py

# Mutation score per module (bench/mutation_score.py, mutmut; docs/testing.md); not part of `make test`.
mutation: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,mutation]'
	$(BIN)/python bench/mutation_score.py --survivors

firmware:
	$(MAKE) -C firmware

clean-venv:
	rm -rf $(VENV)
