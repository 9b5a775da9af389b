# Set-up and the two everyday jobs. `make run` and `make test` work on a fresh machine.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cksum < pyproject.toml | cut -d' ' -f1)

.PHONY: setup run simulate test test-long bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[test,baselines,bench,tune]'
	rm -f $(VENV)/.installed-*
	touch $@

setup: $(STAMP)

run: $(STAMP)
	$(BIN)/distpatrol train --config configs/local.yaml

simulate: $(STAMP)
	$(BIN)/distpatrol simulate --config configs/local.yaml

test: $(STAMP)
	$(BIN)/lint-imports
	$(BIN)/python -m pytest -q

test-long: $(STAMP)
	$(BIN)/python -m pytest -q -m long

bench: $(STAMP)
	$(BIN)/distpatrol bench env --json
	$(BIN)/distpatrol bench replay --json
	$(BIN)/distpatrol bench learner --json
	$(BIN)/distpatrol bench transport --json
	$(BIN)/distpatrol bench e2e --config configs/local.yaml --json --seconds 120

clean:
	rm -rf $(VENV) runs .pytest_cache .hypothesis
