PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
DEMO_DIR ?= demo-out
TRACKEVAL := trackeval==1.3.0
TRACKERS := trackers==2.6.1

.PHONY: demo test install install-test bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(BIN)/pip install -q -e .
	$(BIN)/pip install -q --no-deps $(TRACKEVAL)
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed pyproject.toml
	$(BIN)/pip install -q -e '.[test]'
	touch $@

install: $(VENV)/.installed

install-test: $(VENV)/.installed-test

demo: $(VENV)/.installed
	$(BIN)/vegetrack simulate $(DEMO_DIR)/drive --stage rosette --motion back-forth --frames 245 --seed 7 --force
	@echo "demo: the simulated drive is in $(DEMO_DIR)/drive"

test: $(VENV)/.installed-test
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

bench: $(VENV)/.installed-test
	$(BIN)/pip install -q -e '.[bench]'
	$(BIN)/pip install -q --no-deps $(TRACKERS)
	$(BIN)/python -m analysis.bench

clean:
	rm -rf $(VENV) $(DEMO_DIR) build *.egg-info
