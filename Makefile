# wlst developer commands. `make help` lists them.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
PYTHON ?= python3
# PyTorch's GPU kernel compiler (1.0 GB) is left out where no NVIDIA driver is installed.
SKIP ?= $(if $(shell command -v nvidia-smi),,--skip triton)

.DEFAULT_GOAL := help

.PHONY: help
help: ## show this help
	@grep -hE '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-12s %s\n", $$1, $$2}'

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --no-cache-dir --upgrade pip

.PHONY: install
install: $(PY) ## create .venv and install wlst (editable, with dev extras; builds the Rust core)
	$(PY) tools/pip_install_in_steps.py $(SKIP) -c constraints.txt -e '.[dev]'
	$(PIP) install -q --no-cache-dir --no-deps -c constraints.txt -e '.[dev]'

.PHONY: demo
demo: install ## install, then run the main job: `wlst demo`
	$(VENV)/bin/wlst demo $(DEMO_ARGS)

.PHONY: test
test: install ## install, then run every check: cargo test, clippy, ruff, mypy, stub check, wheel check, pytest
	cargo test --quiet
	cargo clippy --quiet --all-targets -- -D warnings
	$(PY) -m ruff check python/wlst
	$(PY) -m mypy python/wlst
	$(PY) -m mypy.stubtest wlst._core --allowlist .mypy-stubtest-allowlist
	$(MAKE) --no-print-directory wheel-check
	$(PY) -m pytest -q

.PHONY: bench
bench: install ## geometry benchmarks: criterion and the side-by-side with the peers
	cargo bench --bench geometry
	$(PY) benches/bench_geometry.py

.PHONY: bench-eval
bench-eval: install ## KITTI evaluation on a KITTI-val-sized generated set (3,769 frames)
	$(PY) benches/bench_eval.py

.PHONY: bench-fusion
bench-fusion: install ## consistency fusion: Rust kernel vs the Python/shapely reference
	$(PY) benches/bench_fusion.py

.PHONY: bench-sim
bench-sim: install ## simulator: 131k-ray scans vs numpy / Open3D-Embree, frames/s written
	$(PY) benches/bench_sim.py

.PHONY: wheel
wheel: $(PY) ## build a release wheel into dist/
	$(VENV)/bin/maturin build --release --quiet --out dist

.PHONY: wheel-check
wheel-check: wheel ## install the wheel in a fresh venv with no Rust toolchain on PATH and import it
	rm -rf .wheel-venv
	$(PYTHON) -m venv .wheel-venv
	.wheel-venv/bin/pip install -q --no-cache-dir -c constraints.txt --no-deps dist/wlst-*.whl numpy
	cd /tmp && env -i PATH=/usr/bin:/bin HOME=$$HOME $(CURDIR)/.wheel-venv/bin/python -c \
	  "import shutil, numpy as np, wlst._core as c; assert shutil.which('cargo') is None; \
	   print('wheel ok:', c.__version__, c.build_profile, c.iou_bev(np.zeros((1, 7)), np.zeros((1, 7))).shape)"
	rm -rf .wheel-venv
