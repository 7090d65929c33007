"""The `device` and `deterministic` params: where training and inference run, and how (docs/design.md §7)."""

from __future__ import annotations

import os
from contextlib import AbstractContextManager
from typing import Any, Literal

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


# every bf16 switch of params.yaml: true / false force it, auto turns it on only where bf16 runs natively
Bf16 = bool | Literal["auto"]


def native_bf16(device: torch.device) -> bool:
    """Whether `device` runs bfloat16 natively: a CUDA device of compute capability 8.0 or above, or a CPU with AMX
    tiles or AVX-512-BF16 whose torch dispatch and oneDNN are not limited below them (ATEN_CPU_CAPABILITY,
    ONEDNN_MAX_CPU_ISA). On an AVX2-only CPU bf16 autocast is emulated and runs 4-1000x slower than fp32
    (docs/design.md §3)."""
    if device.type == "cuda":  # is_bf16_supported() counts emulation: bf16 tensor cores need Ampere (8.0) or newer
        return torch.cuda.get_device_capability(device) >= (8, 0)
    if device.type != "cpu":
        return False
    hardware = torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()
    dispatch = torch.backends.cpu.get_cpu_capability() == "AVX512"
    return hardware and dispatch and torch.ops.mkldnn._is_mkldnn_bf16_supported()


def resolve_bf16(setting: Bf16, device: torch.device) -> bool:
    """A bf16 switch as it runs: true / false as given, auto = native_bf16(device)."""
    return native_bf16(device) if setting == "auto" else bool(setting)


def precision_info(device: torch.device, **switches: Bf16) -> dict[str, Any]:
    """What reports/timings/<stage>.json (and the report of a stage whose numbers depend on it) record about
    precision: the device, torch's CPU dispatch, whether bf16 is native, and each switch as set and as run."""
    return {"device": str(device), "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "native_bf16": native_bf16(device),
            "bf16": {name: {"set": setting, "ran": resolve_bf16(setting, device)}
                     for name, setting in switches.items()}}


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
