# Two commands on a fresh machine: `make demo` and `make test`.
# Both create .venv when it is missing and install humi with its dev extras.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.humi-installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first, from the wheel on disk, so mjlab's dependency resolves to it.
	$(BIN)/python -m pip install -q "torch==2.14.1"
	$(BIN)/python -m pip install -q -e ".[dev]"
	@touch $(STAMP)

# humi demo processes the bundled sample session into demo_out/dataset, prints the summary,
# writes the report and serves the preview (Ctrl-C ends it). `make demo DEMO_ARGS=--no-serve`
# stops after the report.
DEMO_ARGS ?=
demo: $(STAMP)
	$(BIN)/humi demo $(DEMO_ARGS)

test: $(STAMP)
	$(BIN)/ruff check src tests bench
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check src tests bench
	$(BIN)/ruff format --check src tests bench

bench: $(STAMP)
	$(BIN)/python bench/ik.py
	$(BIN)/python bench/sync.py
	$(BIN)/python bench/preview_latency.py
	$(BIN)/python bench/gripper.py --frames 480
	$(BIN)/python bench/process.py
	$(BIN)/python bench/highlevel_latency.py
	$(BIN)/python bench/lowlevel_env.py
	$(BIN)/python bench/deploy_latency.py

clean:
	rm -rf demo_out .pytest_cache
