"""One interface for every flow method: (B, H, W, 3) uint8 × 2 -> (B, H, W, 2) float32 forward flow."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from pipeline.errors import ArtifactError, ConfigError
from pipeline.flow.baselines import CLASSICAL, ClassicalFlow
from pipeline.flow.modeling_flow import RAFTFlow
from pipeline.train.device import resolve_device

METHODS = ("raft", *CLASSICAL)
RANKING_NAME = "ranking.json"  # saved with the model: the stage's ranking of METHODS on held-out val pairs
Estimator = Callable[[np.ndarray, np.ndarray], np.ndarray]


def zero_flow(frames1: np.ndarray, frames2: np.ndarray) -> np.ndarray:
    """The floor every method must clear: no motion anywhere."""
    return np.zeros((*frames1.shape[:3], 2), np.float32)


def resolve_auto(model_dir: str | Path, purpose: str = "auto") -> str:
    """The method models/flow/ranking.json ranks best for `purpose` ("auto": every held-out benchmark;
    "demos": exact MetaWorld flow at the demos' offset)."""
    path = Path(model_dir) / RANKING_NAME
    if not path.is_file():
        raise ArtifactError(f"{path}: no estimator ranking, so --estimator auto cannot choose; run "
                            "`dvc repro flow` (it ranks every method on held-out pairs) or name an estimator")
    name = json.loads(path.read_text()).get(purpose)
    if name not in METHODS:
        raise ArtifactError(f"{path}: '{purpose}' is {name!r}, not one of {', '.join(METHODS)}; rerun the flow stage")
    return name


def make_estimator(name: str, model: RAFTFlow | str | Path | None = None, batch_size: int = 16,
                   bf16: bool = False, device: str | torch.device = "auto") -> Estimator:
    """`model` (a RAFTFlow or its folder) is needed for "raft" only, and runs on `device` (the `device`
    param; the model is moved there); classical methods and "zero" ignore both."""
    if name == "zero":
        return zero_flow
    if name not in METHODS:
        raise ConfigError(f"unknown flow estimator '{name}'; choose auto, {', '.join(METHODS)} or zero")
    if name != "raft":
        return ClassicalFlow(name)
    if model is None:
        raise ConfigError("the 'raft' estimator needs a trained model folder (models/flow); "
                          "run `dvc repro flow`")
    raft = model if isinstance(model, RAFTFlow) else RAFTFlow.from_pretrained(model)
    raft.to(resolve_device(device))
    return lambda a, b: raft.predict(a, b, batch_size=batch_size, bf16=bf16)
