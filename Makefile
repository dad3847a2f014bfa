# Two commands on a fresh machine: `make demo` and `make test`.
# Both create .venv when it is missing and install humi with its dev extras.
# Python 3.12: python3.12 on the PATH, else pyenv's 3.12 (its shim answers only when selected).
PYTHON ?= $(shell for p in python3.12 $${PYENV_ROOT:-$$HOME/.pyenv}/versions/3.12*/bin/python3.12; do \
	$$p -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' 2>/dev/null && echo $$p && break; \
	done)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.humi-installed
# The public HuMI pipeline's own code (../shared/peers/openhlm) runs in a virtualenv of its own,
# with its dependencies (its pyproject files; viser pinned as there): tests/test_openhlm_peer.py
# runs it against humi.
PEER_VENV := .venv-openhlm
PEER_STAMP := $(PEER_VENV)/.installed
# Their openpi conversion (convert_g1_data_to_lerobot_multi.py) in one more, with lerobot's
# released v3.0 writer and the torch it needs (pinned as humi's, so pip's cache serves it).
OPENPI_VENV := .venv-openpi
OPENPI_STAMP := $(OPENPI_VENV)/.installed
# TWIST2's released tracker and the code that drives it (../shared/peers/twist2) in one more,
# with their dependencies (their README; torch pinned as humi's, so pip's cache serves it):
# tests/test_twist2_peer.py runs their sim2sim low level and motion server against humi.
TWIST2_VENV := .venv-twist2
TWIST2_STAMP := $(TWIST2_VENV)/.installed

.PHONY: demo test lint bench bench-smoke clean

$(STAMP): pyproject.toml
	@test -n "$(PYTHON)" || { echo "humi needs Python 3.12 (python3.12 or pyenv's 3.12)" >&2; exit 1; }
	@# A venv of another Python (humi was on 3.11 before) is made anew.
	@$(BIN)/python -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' 2>/dev/null \
		|| { rm -rf $(VENV) && $(PYTHON) -m venv $(VENV); }
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first, pinned, so that mjlab's and lerobot's ranges resolve to it (on Python 3.12
	# PyPI's build, about 3 GB; the README's Start section).
	$(BIN)/python -m pip install -q "torch==2.14.1"
	$(BIN)/python -m pip install -q -e ".[dev]"
	@touch $(STAMP)

# humi demo processes the bundled sample session into demo_out/dataset, prints the summary,
# writes the report and serves the preview (Ctrl-C ends it). `make demo DEMO_ARGS=--no-serve`
# stops after the report.
DEMO_ARGS ?=
demo: $(STAMP)
	$(BIN)/humi demo $(DEMO_ARGS)

$(PEER_STAMP):
	@test -n "$(PYTHON)" || { echo "humi needs Python 3.12 (python3.12 or pyenv's 3.12)" >&2; exit 1; }
	rm -rf $(PEER_VENV) && $(PYTHON) -m venv $(PEER_VENV)
	$(PEER_VENV)/bin/python -m pip install -q --upgrade pip
	$(PEER_VENV)/bin/python -m pip install -q mink mujoco daqp "viser==1.0.15" tyro pyzmq rich \
		numpy scipy pyyaml opencv-python-headless av tqdm pandas loguru PyExifTool
	@touch $(PEER_STAMP)

$(OPENPI_STAMP):
	@test -n "$(PYTHON)" || { echo "humi needs Python 3.12 (python3.12 or pyenv's 3.12)" >&2; exit 1; }
	rm -rf $(OPENPI_VENV) && $(PYTHON) -m venv $(OPENPI_VENV)
	$(OPENPI_VENV)/bin/python -m pip install -q --upgrade pip
	$(OPENPI_VENV)/bin/python -m pip install -q "torch==2.14.1"
	$(OPENPI_VENV)/bin/python -m pip install -q "lerobot[dataset]==0.7.1" tyro pillow \
		opencv-python-headless tqdm numpy
	@touch $(OPENPI_STAMP)

$(TWIST2_STAMP):
	@test -n "$(PYTHON)" || { echo "humi needs Python 3.12 (python3.12 or pyenv's 3.12)" >&2; exit 1; }
	rm -rf $(TWIST2_VENV) && $(PYTHON) -m venv $(TWIST2_VENV)
	$(TWIST2_VENV)/bin/python -m pip install -q --upgrade pip
	$(TWIST2_VENV)/bin/python -m pip install -q "torch==2.14.1"
	@# NumPy 1: their motion library patches numpy._core for pickles, which recurses on NumPy 2.
	$(TWIST2_VENV)/bin/python -m pip install -q onnxruntime mujoco "numpy<2" "scipy<1.14" \
		"matplotlib<3.10" "contourpy<1.3.1" redis rich tqdm pyyaml
	@touch $(TWIST2_STAMP)

# The suite runs on TEST_WORKERS processes (pytest-xdist; the tests of one trained fixture
# share a worker: --dist loadgroup). TEST_WORKERS=0 runs it in this process.
TEST_WORKERS ?= 2
test: $(STAMP) $(PEER_STAMP) $(OPENPI_STAMP) $(TWIST2_STAMP)
	$(BIN)/ruff check src tests bench
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup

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
	$(BIN)/python bench/tracker.py --motions demo_out/dataset/motions $(TRACKER_MOTIONS)

# Every bench at a tiny size (CI runs it: a bench that no longer runs fails CI).
bench-smoke: $(STAMP)
	bash bench/smoke.sh

clean:
	rm -rf demo_out .pytest_cache
