"""RAFT-style flow model configuration, saved as config.json beside model.safetensors (docs/design.md §1, §6)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from pipeline.errors import ArtifactError
from pipeline.flow.params import FlowModelConfig

STRIDE = 8  # torchvision's RAFT feature/context encoders downsample by 8 (fixed in RAFT.forward)


@dataclass(frozen=True)
class RAFTConfig:
    """Everything needed to rebuild the network; the widths come from torchvision's raft_small/raft_large."""

    preset: str = "small"          # "small" = raft_small widths, "large" = raft_large widths
    corr_levels: int = 3           # correlation pyramid levels (torchvision's builders use 4)
    corr_radius: int = 3           # lookup radius r: (2r+1)^2 correlations per level
    num_updates: int = 12          # GRU refinement iterations at inference
    convex_upsample: bool = False  # learned convex upsampling (RAFT §3.3); raft_small uses bilinear
    upscale: int = 1               # frames enlarged this many times before RAFT, flow shrunk back after

    def __post_init__(self) -> None:
        # the same rules as params.yaml's flow.model: a hand-edited config.json gets the params' checks
        try:
            FlowModelConfig.model_validate(asdict(self), strict=True)
        except ValidationError as exc:
            first = exc.errors()[0]
            key = ".".join(str(p) for p in first["loc"])
            raise ArtifactError(f"RAFTConfig: bad value for '{key}': {first['msg']} (got {first.get('input')!r})"
                                ) from None

    @property
    def min_size(self) -> int:
        """Smallest input side: the coarsest correlation level must keep 2 cells (torchvision CorrBlock)."""
        return -(-STRIDE * 2 * 2 ** (self.corr_levels - 1) // self.upscale)

    @property
    def multiple(self) -> int:
        """Input sides must be multiples of this (the 1/8 feature grid at the enlarged size)."""
        return -(-STRIDE // self.upscale)

    @classmethod
    def from_params(cls, cfg: FlowModelConfig) -> RAFTConfig:
        return cls(**cfg.model_dump())

    def to_dict(self) -> dict[str, Any]:
        return {"model_type": "raft", **asdict(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "config") -> RAFTConfig:
        data = {k: v for k, v in data.items() if k != "model_type"}
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ArtifactError(f"{where}: unknown keys {unknown}; a RAFT config has {sorted(known)}")
        try:
            return cls(**data)
        except ArtifactError as exc:
            raise ArtifactError(f"{where}: {exc}; fix it or retrain the flow model (dvc repro flow)") from None

    @classmethod
    def from_json(cls, path: str | Path) -> RAFTConfig:
        path = Path(path)
        if not path.is_file():
            raise ArtifactError(f"{path}: file not found; train the flow model first (dvc repro flow)")
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ArtifactError(f"{path}: not valid JSON ({exc.msg}); delete the model folder and retrain"
                                ) from exc
        return cls.from_dict(data, str(path))
