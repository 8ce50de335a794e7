# Two entry points (README): `make run` (the main job) and `make test` (everything CI checks).
# Each creates the virtual environment when missing and installs the project into it.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
OUT ?= out

.PHONY: run test lint venv clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

# The main job: the simulated harvest of the paper's tunnel (wire emulators: CiA 402 drives on a
# virtual CAN bus, gripper firmware on a pty) with the operator console; open the printed address
# and press start. ARGS adds options, e.g. make run ARGS="--arms 1 --speed 40".
run: $(STAMP)
	$(BIN)/harvestbot run --sim $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/lint-imports

# The browser tests drive Chromium through Playwright's sync API, which keeps an event loop
# running in its thread: they get a pytest process of their own.
test: lint
	$(BIN)/pytest -n 2 --ignore=tests/browser
	$(BIN)/pytest tests/browser

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache
