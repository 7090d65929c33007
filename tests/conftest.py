"""Shared test set-up: the repository root and a headless GL default."""

import os
from pathlib import Path

import diffusers  # noqa: F401  (before any test module imports mujoco or cv2: the other order crashed, design §3)
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def root() -> Path:
    return ROOT
