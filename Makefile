# Quick start: `make demo` (the main job) and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test demo results lint format bench clean

install: $(STAMP)

# Reinstalls only when the project's dependency files change.
$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt torch==2.13.0
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev]'
	touch $(STAMP)

# Two workers, whole files each: the smoke pipeline (the longest file, collected first)
# on one, the rest of the suite on the other (tests/README.md).
test: install
	$(BIN)/python -m pytest -n 2 --dist loadfile

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: install
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# The main job: the whole study through DVC (params.yaml), ending with the report.
demo: install
	PATH="$(CURDIR)/$(BIN):$$PATH" $(BIN)/dvc repro
	@echo "Report: $(CURDIR)/results/report.html"

# The README's results table from the last `make demo` (results/summary.md); with
# CROSSVAL=runs/crossval/crossval.md also the table of scripts/crossval.py.
results: install
	$(BIN)/python scripts/readme_results.py --summary results/summary.md --readme README.md \
		$(if $(CROSSVAL),--crossval $(CROSSVAL))

clean:
	rm -rf $(VENV) .pytest_cache
