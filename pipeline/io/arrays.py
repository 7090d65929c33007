"""Validating readers for .npy and safetensors files (no pickle: allow_pickle=False)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from pipeline.errors import ArtifactError, one_line


def load_npy(path: str | Path, dtype: str | np.dtype | None = None, ndim: int | None = None,
             mmap: bool = True) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path}: file not found; run the stage that writes it (dvc repro)")
    try:
        arr = np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise ArtifactError(f"{path}: not a readable .npy array ({exc}); delete it and rerun its stage") from exc
    if dtype is not None and arr.dtype != np.dtype(dtype):
        raise ArtifactError(f"{path}: dtype {arr.dtype}, expected {np.dtype(dtype)}")
    if ndim is not None and arr.ndim != ndim:
        raise ArtifactError(f"{path}: shape {arr.shape} has {arr.ndim} dims, expected {ndim}")
    return arr


def load_safetensors(path: str | Path,
                     hint: str = "run the stage that writes it (dvc repro)") -> dict[str, torch.Tensor]:
    """The tensors of a safetensors file, or one ArtifactError line naming the file and `hint` (how to fix)."""
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path}: file not found; {hint}")
    try:
        return load_file(str(path))
    except (SafetensorError, OSError) as exc:
        raise ArtifactError(f"{path}: not a readable safetensors file ({one_line(exc)}); {hint}") from None
