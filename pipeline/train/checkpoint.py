"""Checkpoints of the shared loop: weights as safetensors, the rest in state.pt, no pickle (docs/design.md §7).

Layout of ckpt_dir: model-<step>.safetensors, ema-<step>.safetensors (when EMA is on) and state.pt, which
names them. state.pt is written last, so it is the commit point: a kill at any moment leaves either the
previous checkpoint or the new one, never a mix. Weights of other steps are removed after the commit.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_model, save_file
from torch import nn

from pipeline.errors import ArtifactError
from pipeline.io import atomic_path
from pipeline.train.params import TrainConfig

STATE = "state.pt"
FORMAT = 2  # 2: the dvclive rows (log) are part of the state
NOT_HASHED = {"checkpoint_every", "log_every", "num_workers"}  # they do not change the loss curve
PACKAGE = Path(__file__).resolve().parents[1]  # the `pipeline` package whose code a run hash covers


def code_digest(package: Path = PACKAGE) -> str:
    """sha256 of every .py file of the package (path and bytes): a checkpoint resumes only under the same
    code, so an edit that makes DVC rerun a stage trains afresh instead of loading the old weights."""
    h = hashlib.sha256()
    for file in sorted(package.rglob("*.py")):
        h.update(file.relative_to(package).as_posix().encode() + b"\0" + file.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def run_hash(cfg: TrainConfig, seed: int, model: nn.Module, world_size: int = 1,
             fingerprint: Any = None) -> str:
    """Identity of a run: cfg + seed + model class and parameter shapes + world size + the caller's extras +
    the package's code (code_digest)."""
    spec = {
        "cfg": cfg.model_dump(mode="json", exclude=NOT_HASHED),
        "seed": seed,
        "model": f"{type(model).__module__}.{type(model).__qualname__}",
        "shapes": [[k, list(v.shape), str(v.dtype)] for k, v in model.state_dict().items()],
        "world_size": world_size,
        "fingerprint": fingerprint,
        "code": code_digest(),
    }
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _canonical(obj: Any) -> Any:
    """Pickle memoises by object identity, so equal states could differ in bytes: rebuild the containers
    and intern every string, and equal states write equal files."""
    if isinstance(obj, str):
        return sys.intern(obj)
    if isinstance(obj, dict):
        return {_canonical(k): _canonical(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(_canonical(v) for v in obj)
    return obj


def _untied(module: nn.Module) -> dict[str, torch.Tensor]:
    """state_dict with each tied tensor once (safetensors refuses shared storage); load_model re-ties."""
    out: dict[str, torch.Tensor] = {}
    seen: set[tuple[int, torch.dtype, tuple[int, ...]]] = set()
    for name, t in module.state_dict().items():
        key = (t.data_ptr(), t.dtype, tuple(t.shape))
        if t.numel() and key in seen:
            continue
        seen.add(key)
        out[name] = t.detach().contiguous().cpu()
    return out


def _weights_name(kind: str, step: int) -> str:
    return f"{kind}-{step:08d}.safetensors"


def save_checkpoint(ckpt_dir: Path, *, run_id: str, step: int, model: nn.Module, ema: nn.Module | None,
                    optimizer: torch.optim.Optimizer, scheduler: torch.optim.lr_scheduler.LRScheduler,
                    losses: list[float], log: list[tuple[int, dict[str, float]]], rng: list[str]) -> None:
    """Write the checkpoint after `step` optimiser steps; `log` holds the (step, metrics) rows logged so far,
    `rng` one rng_state() per rank."""
    modules = {"model": model} if ema is None else {"model": model, "ema": ema}
    weights = {kind: _weights_name(kind, step) for kind in modules}
    for kind, module in modules.items():
        with atomic_path(ckpt_dir / weights[kind]) as tmp:
            # one metadata key only: safetensors writes several in a random order, breaking byte-identity
            save_file(_untied(module), str(tmp), metadata={"checkpoint": f"run {run_id} step {step}"})
    state = {
        "format": FORMAT, "run_hash": run_id, "step": step, "weights": weights,
        "losses": torch.tensor(losses, dtype=torch.float64), "log": [[s, m] for s, m in log],
        "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(), "rng": rng,
    }
    # through a file object, so the archive's inner name is fixed and equal runs write equal bytes
    with atomic_path(ckpt_dir / STATE) as tmp, open(tmp, "wb") as f:
        torch.save(_canonical(state), f)
    for stale in [*ckpt_dir.glob("model-*.safetensors"), *ckpt_dir.glob("ema-*.safetensors")]:
        if stale.name not in weights.values():
            stale.unlink()


def load_checkpoint(ckpt_dir: Path, run_id: str, model: nn.Module, ema: nn.Module | None,
                    verbose: bool = True) -> dict[str, Any] | None:
    """Load weights into model/ema in place and return the rest of the state; None if there is none to
    resume (no checkpoint, or one of another run, which is reported and later overwritten)."""
    path = ckpt_dir / STATE
    if not path.is_file():
        return None
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several unrelated types for a damaged archive
        msg = f"{path}: unreadable checkpoint ({exc}); delete {ckpt_dir} to start over"
        raise ArtifactError(msg) from exc
    if not isinstance(state, dict) or state.get("run_hash") != run_id or state.get("format") != FORMAT:
        if verbose:
            other = state.get("run_hash") if isinstance(state, dict) else None
            fmt = state.get("format") if isinstance(state, dict) else None
            print(f"{ckpt_dir}: ignoring a checkpoint of another run (hash {other} format {fmt}, this run "
                  f"{run_id} format {FORMAT}: code, params, data or shapes differ); training afresh, it will be "
                  "overwritten", flush=True)
        return None
    for kind, module in (("model", model), ("ema", ema)):
        if module is None:
            continue
        file = ckpt_dir / state["weights"][kind]
        if not file.is_file():
            raise ArtifactError(f"{file}: missing, but {path} names it; delete {ckpt_dir} to start over")
        load_model(module, file, strict=True)
    state["losses"] = state["losses"].tolist()
    state["log"] = [(int(s), m) for s, m in state["log"]]
    return state
