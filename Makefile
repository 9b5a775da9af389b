# Set-up and the two everyday jobs. `make run` and `make test` work on a fresh machine.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
TORCH := torch==2.13.0
# torch comes from PyTorch's index of CPU wheels, or the default index where that one cannot be reached.
# For a GPU: TORCH_INDEX= (the default index's CUDA build) or TORCH_INDEX=https://download.pytorch.org/whl/cu128.
TORCH_INDEX ?= https://download.pytorch.org/whl/cpu
HASH := $(shell cksum < pyproject.toml | cut -d' ' -f1)
RUN_STAMP := $(VENV)/.installed-run-$(HASH)
TEST_STAMP := $(VENV)/.installed-test-$(HASH)

# $(call install_torch,VENV): torch into a virtual environment, as above
install_torch = $(1)/bin/pip install --quiet $(TORCH) $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX)) || $(1)/bin/pip install --quiet $(TORCH)

.PHONY: setup run simulate test test-long bench clean plain-install

# what the main job needs: torch, then the package
$(RUN_STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(call install_torch,$(VENV))
	$(BIN)/pip install --quiet -e .
	rm -f $(VENV)/.installed-run-*
	touch $@

# and the extras of the tests, baselines, benchmarks and tuning; the fuzzer where it builds
$(TEST_STAMP): $(RUN_STAMP)
	$(BIN)/pip install --quiet -e '.[test,baselines,bench,tune]'
	$(BIN)/pip install --quiet -e '.[fuzz]' || echo "make: atheris did not build here; its fuzzing test will skip" >&2
	rm -f $(VENV)/.installed-test-*
	touch $@

setup: $(TEST_STAMP)

run: $(RUN_STAMP)
	$(BIN)/distpatrol train --config configs/local.yaml

simulate: $(RUN_STAMP)
	$(BIN)/distpatrol simulate --config configs/local.yaml

test: $(TEST_STAMP)
	$(BIN)/lint-imports
	$(BIN)/python -m pytest -q

test-long: $(TEST_STAMP)
	$(BIN)/python -m pytest -q -m long

bench: $(TEST_STAMP)
	$(BIN)/distpatrol bench env --json
	$(BIN)/distpatrol bench replay --json
	$(BIN)/distpatrol bench learner --json
	$(BIN)/distpatrol bench transport --json
	$(BIN)/distpatrol bench e2e --config configs/local.yaml --json --seconds 120

# A user's install: `pip install .` (no extras) in a fresh venv, then every main command from outside the tree.
PLAIN_VENV ?= /tmp/distpatrol-plain-install
plain-install:
	rm -rf $(PLAIN_VENV)
	$(PYTHON) -m venv $(PLAIN_VENV)
	$(call install_torch,$(PLAIN_VENV))
	$(PLAIN_VENV)/bin/pip install --quiet .
	cd $(PLAIN_VENV) && PATH="$(PLAIN_VENV)/bin:$$PATH" bash $(CURDIR)/.ci/plain-install-smoke

clean:
	rm -rf $(VENV) runs .pytest_cache .hypothesis
