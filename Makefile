# The two quickstart commands: `make repro` and `make test`. Each one installs what is missing
# (Debian packages for headless MuJoCo, a venv under .venv, the package) and is safe to repeat.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
APT_PKGS := libegl1 libgl1-mesa-dri libosmesa6 wordnet-base

# DVC runs stage commands with `python`: the venv's.
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= $(MUJOCO_GL)
export HF_HUB_OFFLINE := 1
export TRANSFORMERS_OFFLINE := 1
export DVC_NO_ANALYTICS := 1

.PHONY: setup apt repro test bench device-smoke lint quality repro-avx2 test-avx2

setup: apt $(STAMP)

apt:
	@missing=$$(for p in $(APT_PKGS); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:" $$missing; \
	  sudo=$$([ "$$(id -u)" -eq 0 ] || echo sudo); \
	  $$sudo apt-get update -q && $$sudo apt-get install -y -q $$missing; \
	fi

# uv (installed from the package registry into the venv) when it installs, pip otherwise (INSTALLER=pip forces it):
# the same pins, and tools/uv_args.py hands uv pip's own find-links, indexes and constraints (local torch wheels)
# --compile-bytecode: uv writes no .pyc by default, and under PYTHONDONTWRITEBYTECODE every stage and test
# process would then compile torch, transformers and diffusers from source (~10 s a process here)
INSTALLER ?= uv
$(STAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv $(VENV)
	@if [ "$(INSTALLER)" = uv ] && $(PY) -m pip install -q uv 2>/dev/null; then \
	  echo "installing the package with uv"; \
	  $(VENV)/bin/uv pip install -q --compile-bytecode --python $(PY) $$($(PY) tools/uv_args.py $(PY)) -e '.[dev]' \
	    || { echo "uv failed; installing with pip"; $(PY) -m pip install -q -e '.[dev]'; }; \
	else \
	  echo "installing the package with pip"; $(PY) -m pip install -q -e '.[dev]'; \
	fi
	@touch $(STAMP)

repro: setup
	$(VENV)/bin/dvc repro

test: setup
	$(VENV)/bin/pytest -q -n auto --dist loadfile --no-loadscope-reorder --durations=12

# the same on torch's AVX2 kernels and oneDNN's AVX2 code (no AVX-512, no AMX: bf16 is emulated, so auto = fp32),
# to check the fixture budgets of an AVX2-only laptop on any x86 machine; run it in a clone, since float results,
# and so the committed reports, differ by CPU kind (docs/design.md §2)
AVX2_ENV := ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2
repro-avx2: setup
	$(AVX2_ENV) $(VENV)/bin/dvc repro

test-avx2: setup
	$(AVX2_ENV) $(VENV)/bin/pytest -q -n auto --dist loadfile --no-loadscope-reorder

bench: setup
	$(PY) bench/precision.py
	$(PY) bench/flow.py
	$(PY) bench/langtomo.py
	$(PY) bench/locvlm.py
	$(PY) bench/mvu.py

# every model of the pipeline trained and evaluated a few steps on `DEVICE` (auto: CUDA when present)
device-smoke: setup
	$(PY) bench/device_smoke.py --device $(or $(DEVICE),auto)

lint: setup
	$(VENV)/bin/ruff check pipeline tests bench tools

# Quality tier (docs/design.md §2): the fixture pipeline with configs/quality.yaml's overrides, as a DVC
# experiment; its reports are copied under results/quality/ with the command and commit.
# STAGES="concepts itp lss": only that stage group at the quality tier, on the fixture outputs above it;
# SET="key=value …" (keys of STAGES' sections): a stated subset on top of the tier, recorded in provenance.json;
# ONLY="eval_metaworld" (stages of STAGES): only those rerun (dvc exp run -s), on the other STAGES' quality outputs
# that an earlier make quality STAGES=… left in this workspace, and only they are kept. xargs undoes tier-args'
# shell quotes.
quality: setup
	mkdir -p .dvc/tmp
	$(PY) -m pipeline tier-args configs/quality.yaml --stages "$(STAGES)" --set "$(SET)" --only "$(ONLY)" \
		> .dvc/tmp/quality.args
	xargs -a .dvc/tmp/quality.args $(VENV)/bin/dvc exp run $(if $(ONLY),-s $(ONLY),$(STAGES))
	$(PY) -m pipeline keep-results quality --stages "$(STAGES)" --set "$(SET)" --only "$(ONLY)"
