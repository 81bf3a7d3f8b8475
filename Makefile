# Two commands for a new user: `make demo` (the main job) and `make test` (the suite).
# Both create .venv in the repository root when it is missing and install the project into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench firmware clean-venv

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

# The main job: the paper's 10x10 example on the emulated board; writes logs/*.mcap, logs/*.rrd and a summary.
demo: $(STAMP)
	$(BIN)/rig run scenarios/paper-10x10-four-obstacles.yaml --out logs/paper-10x10-four-obstacles.mcap --rrd logs/paper-10x10-four-obstacles.rrd

test: $(STAMP)
	$(BIN)/python -m pytest -n 2 -q

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python bench/emulator_speed.py
	$(BIN)/python bench/rig_speed.py
	$(BIN)/python bench/log_writer_speed.py

firmware:
	$(MAKE) -C firmware

clean-venv:
	rm -rf $(VENV)
