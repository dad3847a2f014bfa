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
# released v3.0 writer and the torch it needs (the shared .torch below).
OPENPI_VENV := .venv-openpi
OPENPI_STAMP := $(OPENPI_VENV)/.installed
# TWIST2's released tracker and the code that drives it (../shared/peers/twist2) in one more,
# with their dependencies (their README; torch: the shared .torch below):
# tests/test_twist2_peer.py runs their sim2sim low level and motion server against humi.
TWIST2_VENV := .venv-twist2
TWIST2_STAMP := $(TWIST2_VENV)/.installed
# Unitree's own code (../shared/peers/unitree: their SDK from source on PYTHONPATH, their MuJoCo
# simulator over DDS) in one more, with cyclonedds 11.0.1 (the README there: PyPI's
# unitree-sdk2 is broken and its cyclonedds 0.10.2 has no wheel for 3.12) and what their
# simulator imports; tests/test_unitree_peer.py runs it against humi's unitree backend.
UNITREE_VENV := .venv-unitree
UNITREE_STAMP := $(UNITREE_VENV)/.installed
# humi's robot install alone (`pip install humi[robot]`: no torch, mjlab or rsl-rl), as on
# the G1's computer: the same tests run humi's side of the DDS link from it.
ROBOT_VENV := .venv-robot
ROBOT_STAMP := $(ROBOT_VENV)/.installed
# One torch for all four virtualenvs. PyPI's torch 2.14.1 is a CUDA build, about 5.5 GB
# installed with its nvidia-* and triton wheels; a copy in each venv (22 GB, and 3 GB more of
# pip's cache) did not fit a CI machine's disk. It is installed once into .torch (pip --target,
# no cache) and each venv reads it through a .pth file, which site appends after the venv's own
# site-packages: a venv's own packages (TWIST2's NumPy 1, say) come first.
TORCH_PIN := 2.14.1
TORCH_DIR := .torch
TORCH_STAMP := $(TORCH_DIR)/.installed-$(TORCH_PIN)
# link_torch VENV: VENV reads .torch (its site-packages gets humi-torch.pth).
link_torch = $(1)/bin/python -c 'import sys, sysconfig, pathlib; \
	pathlib.Path(sysconfig.get_path("purelib"), "humi-torch.pth").write_text(sys.argv[1] + "\n")' \
	"$(abspath $(TORCH_DIR))"

.PHONY: demo test lint bench bench-smoke clean

$(TORCH_STAMP):
	@test -n "$(PYTHON)" || { echo "humi needs Python 3.12 (python3.12 or pyenv's 3.12)" >&2; exit 1; }
	rm -rf $(TORCH_DIR)
	$(PYTHON) -m pip install -q --no-cache-dir --target $(TORCH_DIR) "torch==$(TORCH_PIN)"
	@touch $(TORCH_STAMP)

$(STAMP): pyproject.toml $(TORCH_STAMP)
	@test -n "$(PYTHON)" || { echo "humi needs Python 3.12 (python3.12 or pyenv's 3.12)" >&2; exit 1; }
	@# A venv of another Python (humi was on 3.11 before) is made anew.
	@$(BIN)/python -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' 2>/dev/null \
		|| { rm -rf $(VENV) && $(PYTHON) -m venv $(VENV); }
	$(BIN)/python -m pip install -q --upgrade pip
	@# torch first (the shared .torch), so that mjlab's and lerobot's ranges resolve to it.
	$(call link_torch,$(VENV))
	@# torchrun, which the layer's own script cannot be (its #! names another Python).
	printf '#!%s\nimport sys\nfrom torch.distributed.run import main\nsys.exit(main())\n' \
		"$(abspath $(BIN))/python" > $(BIN)/torchrun && chmod +x $(BIN)/torchrun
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

$(OPENPI_STAMP): $(TORCH_STAMP)
	@test -n "$(PYTHON)" || { echo "humi needs Python 3.12 (python3.12 or pyenv's 3.12)" >&2; exit 1; }
	rm -rf $(OPENPI_VENV) && $(PYTHON) -m venv $(OPENPI_VENV)
	$(OPENPI_VENV)/bin/python -m pip install -q --upgrade pip
	$(call link_torch,$(OPENPI_VENV))
	$(OPENPI_VENV)/bin/python -m pip install -q "lerobot[dataset]==0.7.1" tyro pillow \
		opencv-python-headless tqdm numpy
	@touch $(OPENPI_STAMP)

$(TWIST2_STAMP): $(TORCH_STAMP)
	@test -n "$(PYTHON)" || { echo "humi needs Python 3.12 (python3.12 or pyenv's 3.12)" >&2; exit 1; }
	rm -rf $(TWIST2_VENV) && $(PYTHON) -m venv $(TWIST2_VENV)
	$(TWIST2_VENV)/bin/python -m pip install -q --upgrade pip
	$(call link_torch,$(TWIST2_VENV))
	@# NumPy 1: their motion library patches numpy._core for pickles, which recurses on NumPy 2.
	$(TWIST2_VENV)/bin/python -m pip install -q onnxruntime mujoco "numpy<2" "scipy<1.14" \
		"matplotlib<3.10" "contourpy<1.3.1" redis rich tqdm pyyaml
	@touch $(TWIST2_STAMP)

$(UNITREE_STAMP):
	@test -n "$(PYTHON)" || { echo "humi needs Python 3.12 (python3.12 or pyenv's 3.12)" >&2; exit 1; }
	rm -rf $(UNITREE_VENV) && $(PYTHON) -m venv $(UNITREE_VENV)
	$(UNITREE_VENV)/bin/python -m pip install -q --upgrade pip
	$(UNITREE_VENV)/bin/python -m pip install -q "cyclonedds==11.0.1" numpy mujoco pygame \
		opencv-python-headless
	@touch $(UNITREE_STAMP)

$(ROBOT_STAMP): pyproject.toml
	@test -n "$(PYTHON)" || { echo "humi needs Python 3.12 (python3.12 or pyenv's 3.12)" >&2; exit 1; }
	rm -rf $(ROBOT_VENV) && $(PYTHON) -m venv $(ROBOT_VENV)
	$(ROBOT_VENV)/bin/python -m pip install -q --upgrade pip
	$(ROBOT_VENV)/bin/python -m pip install -q -e ".[robot]"
	@touch $(ROBOT_STAMP)

# The suite runs on TEST_WORKERS processes (pytest-xdist; the tests of one trained fixture
# share a worker: --dist loadgroup). TEST_WORKERS=0 runs it in this process.
TEST_WORKERS ?= 2
test: $(STAMP) $(PEER_STAMP) $(OPENPI_STAMP) $(TWIST2_STAMP) $(UNITREE_STAMP) $(ROBOT_STAMP)
	$(BIN)/ruff check src tests bench
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup -m "not unitree_sim"
	@# Unitree's simulator keeps real time only with the machine to itself.
	$(BIN)/python -m pytest -q -m unitree_sim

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
