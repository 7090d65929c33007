"""Typed params: one pydantic model per params.yaml section; unknown keys are errors (DESIGN.md §7)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from pipeline.errors import ConfigError

AVDC_TASKS = [
    "door-open-v3", "door-close-v3", "basketball-v3", "shelf-place-v3", "button-press-v3",
    "button-press-topdown-v3", "faucet-close-v3", "faucet-open-v3", "handle-press-v3", "hammer-v3",
    "assembly-v3",
]  # the 11 tasks of the AVDC protocol (§6.4, Table 6.1)


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SeedRange(Section):
    """Half-open range of integer seeds [start, stop)."""

    start: int = Field(ge=0)
    stop: int = Field(gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> SeedRange:
        if self.stop <= self.start:
            raise ValueError(f"stop ({self.stop}) must be greater than start ({self.start})")
        return self

    def seeds(self) -> list[int]:
        return list(range(self.start, self.stop))


class TrainConfig(Section):
    """Settings of the shared training loop (pipeline/train)."""

    steps: int = Field(200, ge=1, description="optimiser steps in total")
    batch_size: int = Field(8, ge=1, description="samples per step on each rank")
    lr: float = Field(4e-4, gt=0, description="peak learning rate of AdamW")
    weight_decay: float = Field(1e-4, ge=0, description="AdamW decoupled weight decay")
    betas: tuple[float, float] = Field((0.9, 0.999), description="AdamW betas")
    schedule: Literal["cosine", "onecycle", "constant"] = Field("onecycle", description="LR schedule")
    warmup_steps: int = Field(0, ge=0, description="linear warm-up steps (cosine, constant)")
    pct_start: float = Field(0.05, gt=0, lt=1, description="OneCycle fraction of steps spent rising")
    grad_clip: float = Field(1.0, ge=0, description="max global grad norm; 0 disables clipping")
    ema_decay: float = Field(0.0, ge=0, lt=1, description="EMA of weights per step; 0 disables EMA")
    checkpoint_every: int = Field(100, ge=1, description="steps between checkpoints")
    log_every: int = Field(10, ge=1, description="steps between dvclive log lines")
    bf16: bool = Field(False, description="torch.autocast bfloat16 on CPU / GPU")
    num_workers: int = Field(0, ge=0, description="DataLoader worker processes")


class WorldConfig(Section):
    """The procedural shapes world of DESIGN.md §5."""

    num_videos: int = Field(48, ge=3, description="videos in total, split by seed")
    num_frames: int = Field(16, ge=4, le=64, description="frames per video")
    size: int = Field(64, ge=32, le=512, description="frame height and width in pixels")
    max_objects: int = Field(3, ge=1, le=4, description="objects per video, 1..max_objects")
    max_speed: float = Field(2.5, gt=0, description="largest translation in pixels per frame")
    val_fraction: float = Field(0.15, ge=0, lt=1, description="share of videos in the val split")
    test_fraction: float = Field(0.15, ge=0, lt=1, description="share of videos in the test split")
    drift_speed: float = Field(0.3, ge=0, description="largest drift of non-actor objects in pixels per frame")
    texture_contrast: float = Field(40.0, ge=0, le=100, description="background texture amplitude in grey levels")


class DemosConfig(Section):
    """MetaWorld expert rollouts (DESIGN.md §3, §5)."""

    tasks: list[str] = Field(default_factory=lambda: list(AVDC_TASKS))
    cameras: list[str] = Field(default_factory=lambda: ["corner"])
    train_seeds: SeedRange = SeedRange(start=0, stop=2)
    eval_seeds: SeedRange = SeedRange(start=1000, stop=1025)
    resolution: int = Field(64, ge=32, le=512, description="rendered height and width")
    max_steps: int = Field(500, ge=10, le=500, description="episode truncation")
    steps_after_success: int = Field(10, ge=0, description="steps recorded after the first success")
    workers: int = Field(2, ge=1, description="rendering worker processes (spawned)")
    keep_failed: bool = Field(False, description="keep episodes the expert failed")

    @model_validator(mode="after")
    def _disjoint_seeds(self) -> DemosConfig:
        a, b = self.train_seeds, self.eval_seeds
        if a.start < b.stop and b.start < a.stop:
            raise ValueError(f"train_seeds {a.start}..{a.stop} and eval_seeds {b.start}..{b.stop} overlap")
        return self


class FlowModelConfig(Section):
    """RAFT-style estimator built from torchvision's RAFT class (DESIGN.md §6 Flow)."""

    preset: Literal["small", "large"] = Field("small", description="raft_small or raft_large widths")
    corr_levels: int = Field(3, ge=1, le=4, description="correlation pyramid levels (4 needs ≥128 px)")
    corr_radius: int = Field(3, ge=1, le=4, description="correlation lookup radius")
    num_updates: int = Field(12, ge=1, description="GRU refinement iterations")
    convex_upsample: bool = Field(False, description="learned convex upsampling of the 1/8 flow (RAFT §3.3); "
                                  "false: bilinear, as torchvision's raft_small")
    upscale: int = Field(1, description="enlarge frames this many times (1, 2, 4, 8) before RAFT, for a "
                         "finer 1/8 grid on small frames; costs upscale² in time")


class FlowDemosConfig(Section):
    """Flow of every demo episode for LangToMo (§6.5.2)."""

    offset: int = Field(8, ge=1, description="frame offset k between x_i and x_{i+k}")
    estimator: Literal["raft", "dis_ultrafast", "dis_fast", "dis_medium", "farneback"] = "raft"
    bf16: bool = Field(False, description="run the raft estimator under bf16 autocast (reports/flow.json "
                       "scores both precisions as raft and raft_bf16)")


class FlowConfig(Section):
    model: FlowModelConfig = FlowModelConfig()
    train: TrainConfig = TrainConfig(steps=300, batch_size=8, lr=4e-4, weight_decay=1e-4)
    gamma: float = Field(0.8, gt=0, le=1, description="sequence loss decay γ")
    crop: int = Field(64, ge=32, description="training crop size in pixels")
    max_shift: int = Field(0, ge=0, description="pan x_{t+1} by up to this many whole pixels in training "
                           "(the flow stays exact); 0 disables")
    pan_fraction: float = Field(0.8, ge=0, le=1, description="share of the training steps, from the start, "
                                "that pan (shrinking from max_shift to 0); later steps use the pairs as is")
    paste_shift: int = Field(0, ge=0, description="paste a training object into every sample, moved by up to "
                             "this many whole pixels (exact flow, FlyingChairs-style); 0 disables")
    eval_pairs: int = Field(0, ge=0, description="held-out frame pairs to score; 0 means all")
    demos: FlowDemosConfig = FlowDemosConfig()


class Params(Section):
    seed: int = Field(0, ge=0, description="the one seed every stage derives its RNG from")
    world: WorldConfig = WorldConfig()
    demos: DemosConfig = DemosConfig()
    flow: FlowConfig = FlowConfig()


def _allowed_keys(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    """Field names of the sub-model that `loc` (minus its last element) points into."""
    for part in loc[:-1]:
        field = model.model_fields.get(str(part))
        ann = field.annotation if field else None
        if not (isinstance(ann, type) and issubclass(ann, BaseModel)):
            return []
        model = ann
    return sorted(model.model_fields)


def _describe(err: ValidationError, source: str) -> str:
    first = err.errors()[0]
    loc = tuple(first["loc"])
    key = ".".join(str(p) for p in loc) or "<root>"
    if first["type"] == "extra_forbidden":
        allowed = ", ".join(_allowed_keys(Params, loc))
        return f"{source}: unknown key '{key}'; allowed keys here: {allowed}"
    return f"{source}: bad value for '{key}': {first['msg']} (got {first.get('input')!r})"


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Recursive dict merge; override wins."""
    out = dict(base)
    for k, v in override.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def read_yaml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: params file not found; run from the repository root or pass --params")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc.__class__.__name__}); fix the syntax") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping of sections")
    return data


def parse_params(data: dict[str, Any], source: str = "params.yaml") -> Params:
    try:
        return Params.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_describe(exc, source)) from None


def load_params(path: str | Path = "params.yaml", overrides: str | Path | None = None) -> Params:
    """Read and validate params.yaml, optionally merged with a tier file such as configs/quality.yaml."""
    data = read_yaml(path)
    source = str(path)
    if overrides is not None:
        extra = read_yaml(overrides)
        parse_params(merge(data, extra), str(overrides))  # name the override file on its own errors
        data, source = merge(data, extra), f"{path} + {overrides}"
    return parse_params(data, source)


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """{'a': {'b': 1}} -> {'a.b': 1}; lists stay values (as `dvc exp run -S` expects)."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        out.update(flatten(v, key + ".") if isinstance(v, dict) else {key: v})
    return out
