"""One interface for every flow method: (B, H, W, 3) uint8 × 2 -> (B, H, W, 2) float32 forward flow."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from pipeline.errors import ConfigError
from pipeline.flow.baselines import CLASSICAL, ClassicalFlow
from pipeline.flow.modeling_flow import RAFTFlow
from pipeline.train.device import resolve_device

METHODS = ("raft", *CLASSICAL)
Estimator = Callable[[np.ndarray, np.ndarray], np.ndarray]


def make_estimator(name: str, model: RAFTFlow | str | Path | None = None, batch_size: int = 16,
                   bf16: bool = False, device: str | torch.device = "auto") -> Estimator:
    """`model` (a RAFTFlow or its folder) is needed for "raft" only, and runs on `device` (the `device`
    param; the model is moved there); classical methods ignore both."""
    if name not in METHODS:
        raise ConfigError(f"unknown flow estimator '{name}'; choose one of {', '.join(METHODS)}")
    if name != "raft":
        return ClassicalFlow(name)
    if model is None:
        raise ConfigError("the 'raft' estimator needs a trained model folder (models/flow); "
                          "run `dvc repro flow`")
    raft = model if isinstance(model, RAFTFlow) else RAFTFlow.from_pretrained(model)
    raft.to(resolve_device(device))
    return lambda a, b: raft.predict(a, b, batch_size=batch_size, bf16=bf16)
