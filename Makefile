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

# The main job. Until the simulated harvest lands: generate a type-D cluster and a tunnel row and
# draw them (front and top views) to $(OUT)/.
run: $(STAMP)
	mkdir -p $(OUT)
	$(BIN)/harvestbot scene new --type D --seed 1 --out $(OUT)/type_D.yaml
	$(BIN)/harvestbot scene draw $(OUT)/type_D.yaml --png $(OUT)/type_D.png
	$(BIN)/harvestbot scene new --row 6000 --seed 1 --out $(OUT)/row.yaml
	$(BIN)/harvestbot scene draw $(OUT)/row.yaml --png $(OUT)/row.png --scale 0.25

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/lint-imports

test: lint
	$(BIN)/pytest -n 2

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache
