"""Shared test set-up: the repository root, a headless GL default, one thread per xdist worker."""

import os
from pathlib import Path

if os.environ.get("PYTEST_XDIST_WORKER"):  # `make test` runs a worker per core: one thread each, since two
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # multi-threaded torch processes on two cores slow both
        os.environ[var] = "1"  # many times over (docs/design.md §3); the stages the tests spawn inherit it

import diffusers  # noqa: F401, E402  (before any test module imports mujoco or cv2: the other order crashed, design §3)
import pytest  # noqa: E402

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

ROOT = Path(__file__).resolve().parents[1]
FIRST = ("test_pipeline.py",)  # the longest file starts first, so that it is not the suite's tail under xdist


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: item.path.name not in FIRST)  # stable: the rest keep their order


@pytest.fixture
def root() -> Path:
    return ROOT
