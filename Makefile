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

.PHONY: setup apt repro test bench device-smoke lint quality

setup: apt $(STAMP)

apt:
	@missing=$$(for p in $(APT_PKGS); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:" $$missing; \
	  sudo=$$([ "$$(id -u)" -eq 0 ] || echo sudo); \
	  $$sudo apt-get update -q && $$sudo apt-get install -y -q $$missing; \
	fi

$(STAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

repro: setup
	$(VENV)/bin/dvc repro

test: setup
	$(VENV)/bin/pytest -q

bench: setup
	$(PY) bench/flow.py
	$(PY) bench/langtomo.py
	$(PY) bench/locvlm.py

# every model of the pipeline trained and evaluated a few steps on `DEVICE` (auto: CUDA when present)
device-smoke: setup
	$(PY) bench/device_smoke.py --device $(or $(DEVICE),auto)

lint: setup
	$(VENV)/bin/ruff check pipeline tests bench

# Quality tier (docs/design.md §2): the fixture pipeline with configs/quality.yaml's overrides, as a DVC
# experiment; its reports are copied under results/quality/ with the command and commit.
# STAGES="concepts itp lss": only that stage group at the quality tier, on the fixture outputs above it
quality: setup
	$(PY) -m pipeline tier-args configs/quality.yaml --stages "$(STAGES)" > .dvc/tmp/quality.args
	xargs -a .dvc/tmp/quality.args $(VENV)/bin/dvc exp run $(STAGES)  # xargs undoes tier-args' shell quotes
	$(PY) -m pipeline keep-results quality --stages "$(STAGES)"
