PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
DEMO_DIR ?= demo-out
TRACKEVAL := trackeval==1.3.0
TRACKERS := trackers==2.6.1
NORFAIR := norfair==2.1.1

.PHONY: demo test test-slow typecheck install install-test bench clean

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
	$(BIN)/vegetrack simulate $(DEMO_DIR)/drive --stage rosette --motion back-forth --frames 245 --seed 7 --sprayer-faults 0.1 --force
	$(BIN)/vegetrack replay $(DEMO_DIR)/drive --out $(DEMO_DIR)/replay --force
	$(BIN)/vegetrack audit $(DEMO_DIR)/replay --gt $(DEMO_DIR)/drive
	$(BIN)/vegetrack report $(DEMO_DIR)/replay --force
	@echo "demo: the simulated drive (with its ground truth gt.txt, gt_plants.parquet) is in $(DEMO_DIR)/drive"
	@echo "demo: plants.parquet/.csv, observations.parquet, spray_log.parquet/.csv, thumbs.parquet, tracks.txt, summary.json,"
	@echo "      audit.json, report.html and pass.rrd are in $(DEMO_DIR)/replay"
	@echo "demo: read the report in a browser: $(DEMO_DIR)/replay/report.html"
	@echo "demo: open the pass with: $(BIN)/rerun $(DEMO_DIR)/replay/pass.rrd   (or: rerun $(DEMO_DIR)/replay/pass.rrd)"

# ruff, the import contract, mypy and the fast suite (under 5 minutes on 2 cores);
# the long end-to-end checks are marked slow and run by test-slow.
test: $(VENV)/.installed-test
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/mypy
	$(BIN)/python -m pytest -m "not slow"

test-slow: $(VENV)/.installed-test
	$(BIN)/python -m pytest -m slow || [ $$? -eq 5 ]  # 5: no test is marked slow

# mypy over tracking, replay and analysis (settings in pyproject.toml [tool.mypy])
typecheck: $(VENV)/.installed-test
	$(BIN)/mypy

bench: $(VENV)/.installed-test
	$(BIN)/pip install -q -e '.[bench]'
	$(BIN)/pip install -q --no-deps $(TRACKERS) $(NORFAIR)
	$(BIN)/python -m analysis.bench

clean:
	rm -rf $(VENV) $(DEMO_DIR) build *.egg-info
