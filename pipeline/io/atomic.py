"""Atomic writers: write to a temporary name beside the target, then rename (docs/design.md §7)."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import save_file

from pipeline.errors import ArtifactError


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path; on success it is renamed to `path`, on error it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


MARKER = ".langvideo-stage"  # in every folder a stage makes: the stage's name, so it may replace that folder


def check_replaceable(path: str | Path, stage: str) -> None:
    """Refuse, with one line naming the folder, to replace anything but a missing or empty folder or one that
    `stage` made itself (its marker file names the stage); call it before the long work, atomic_dir calls it
    again before the swap."""
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        return
    if not path.is_dir() or path.is_symlink():
        raise ArtifactError(f"{path}: exists and is not a folder; stage `{stage}` writes a folder there, so "
                            "pass a new or empty output folder")
    if not any(path.iterdir()):
        return
    marker = path / MARKER
    owner = marker.read_text().strip() if marker.is_file() else None
    if owner != stage:
        made_by = f"made by stage `{owner}`" if owner else f"has no {MARKER} marker"
        raise ArtifactError(f"{path}: not empty and not a folder of stage `{stage}` ({made_by}); it is left "
                            "untouched: pass a new or empty output folder, or delete this one yourself")


@contextmanager
def atomic_dir(path: str | Path, stage: str) -> Iterator[Path]:
    """Yield an empty folder beside `path` holding the stage's marker; on success it replaces `path` whole,
    on error it is removed. Only a folder that check_replaceable(path, stage) allows is ever replaced."""
    path = Path(path)
    check_replaceable(path, stage)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    old = path.with_name(f".{path.name}.{os.getpid()}.old")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    (tmp / MARKER).write_text(f"{stage}\n")
    try:
        yield tmp
        check_replaceable(path, stage)  # it may have appeared or changed while the stage ran
        if path.exists():
            os.replace(path, old)  # two renames: a kill between them leaves the old folder aside, never a mix
        os.replace(tmp, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)


def save_npy(path: str | Path, array: np.ndarray) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.save(f, np.ascontiguousarray(array), allow_pickle=False)


def save_safetensors(
    path: str | Path, tensors: dict[str, torch.Tensor], metadata: dict[str, str] | None = None
) -> None:
    with atomic_path(path) as tmp:
        save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, str(tmp), metadata=metadata)


def write_text(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path: str | Path, obj: Any) -> None:
    write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")
