"""The `device` and `deterministic` params: where training and inference run, and how (docs/design.md §7)."""

from __future__ import annotations

import os
from contextlib import AbstractContextManager

import torch

from pipeline.errors import ConfigError


def resolve_device(name: str | torch.device = "auto") -> torch.device:
    """auto: CUDA when present, else the CPU. "cuda" (and auto on a GPU machine) is cuda:LOCAL_RANK, so each
    torchrun rank takes its own GPU; "cuda:N" is that GPU."""
    if isinstance(name, torch.device):
        return name
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cpu":
        return torch.device("cpu")
    if not name.startswith("cuda"):
        raise ConfigError(f"device '{name}': not auto, cpu, cuda or cuda:N")
    if not torch.cuda.is_available():
        raise ConfigError(f"device '{name}': this machine has no CUDA device (torch.cuda.is_available() is "
                          "False); set device: auto or cpu")
    index = int(name[5:]) if name.startswith("cuda:") else int(os.environ.get("LOCAL_RANK", "0"))
    if index >= torch.cuda.device_count():
        raise ConfigError(f"device '{name}': cuda:{index} does not exist ({torch.cuda.device_count()} CUDA "
                          "device(s) here)")
    return torch.device("cuda", index)


def dist_backend(device: torch.device) -> str:
    """torch.distributed backend for the device: nccl between GPUs, gloo between CPU processes."""
    return "nccl" if device.type == "cuda" else "gloo"


def autocast(device: torch.device, bf16: bool) -> AbstractContextManager:
    """bfloat16 autocast on the device in use (CPU or CUDA), or nothing when bf16 is off."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16)


def set_deterministic(on: bool) -> None:
    """torch deterministic algorithms: byte-identical outputs on CPU. On CUDA, ops without a deterministic
    kernel (e.g. grid_sample's backward, used by RAFT) only warn, so GPU runs match approximately."""
    if on:
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # cuBLAS needs it for determinism
    torch.use_deterministic_algorithms(on, warn_only=True)
    torch.backends.cudnn.benchmark = not on
    torch.backends.cudnn.deterministic = on
