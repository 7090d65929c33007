"""Params of stage `flow`: the RAFT-style estimator, its training and the demo flows (docs/design.md §6 Flow)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from pipeline.config import Deterministic, Device, Section, Seed, StageParams
from pipeline.train.device import Bf16
from pipeline.train.params import TrainConfig


class FlowModelConfig(Section):
    """RAFT-style estimator built from torchvision's RAFT class (docs/design.md §6 Flow); config.json of a
    saved model holds these same fields and is validated by this model too."""

    preset: Literal["small", "large"] = Field("small", description="raft_small or raft_large widths")
    corr_levels: int = Field(3, ge=1, le=4, description="correlation pyramid levels (4 needs ≥128 px)")
    corr_radius: int = Field(3, ge=1, le=4, description="correlation lookup radius")
    num_updates: int = Field(12, ge=1, le=64, description="GRU refinement iterations")
    convex_upsample: bool = Field(False, description="learned convex upsampling of the 1/8 flow (RAFT §3.3); "
                                  "false: bilinear, as torchvision's raft_small")
    upscale: Literal[1, 2, 4, 8] = Field(1, description="enlarge frames this many times before RAFT, for a "
                                         "finer 1/8 grid on small frames; costs upscale² in time")


class FlowDemosConfig(Section):
    """Flow of every demo episode for LangToMo (§6.5.2)."""

    offset: int = Field(8, ge=1, description="frame offset k between x_i and x_{i+k}")
    estimator: Literal["auto", "exact", "raft", "dis_ultrafast", "dis_fast", "dis_medium", "farneback"] = Field(
        "auto", description="auto: the method this run ranks best on exact MetaWorld flow of held-out val "
        "episodes at this offset; exact: the simulator's exact flow (LangToMo's exact targets); or a method")
    bf16: Bf16 = Field("auto", description="run the raft estimator under bf16 autocast; auto: only where the "
                       "device runs bf16 natively")


class ChairsConfig(Section):
    """FlyingChairs-style pairs (docs/design.md §6 Flow): a textured background and foreground layers, each
    under its own random affine motion, with exact flow and occlusion. Motion sizes are in pixels at 64² and
    scale with the frame size."""

    layers: tuple[int, int] = Field((1, 3), description="foreground layers per pair: inclusive range")
    layer_size: tuple[float, float] = Field((0.2, 0.6), description="layer extent as a fraction of the side")
    max_translation: float = Field(12.0, ge=0, description="foreground translation per axis, ± px at 64²")
    max_rotation: float = Field(10.0, ge=0, description="foreground rotation, ± degrees")
    max_scale: float = Field(0.1, ge=0, lt=1, description="foreground scale change, factor 1 ± this")
    background_motion: float = Field(0.3, ge=0, le=1, description="background affine motion as this fraction "
                                     "of the foreground ranges")


class MixConfig(Section):
    """Relative weights of the training sources, drawn per sample (need not sum to 1)."""

    shapes: float = Field(0.4, ge=0, description="shapes-world pairs (with pans and pasted objects)")
    chairs: float = Field(0.4, ge=0, description="FlyingChairs-style textured affine pairs")
    metaworld: float = Field(0.2, ge=0, description="exact flow of the training demos, offsets 1..demos.offset")

    @model_validator(mode="after")
    def _some(self) -> MixConfig:
        if self.shapes + self.chairs + self.metaworld <= 0:
            raise ValueError("every weight is 0; give at least one training source a positive weight")
        return self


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
    runs: int = Field(1, ge=1, description="training runs, seeds seed, seed + 1, …: all are scored, the best "
                      "on the val benchmarks is kept as models/flow")
    mix: MixConfig = MixConfig()
    chairs: ChairsConfig = ChairsConfig()
    eval_pairs: int = Field(48, ge=0, description="pairs per benchmark and split (val, test); 0: all of "
                            "shapes and metaworld, 64 chairs")
    eval_bf16: Bf16 = Field("auto", description="also score the kept model under bf16 autocast (the raft_bf16 "
                            "row); auto: only where the device runs bf16 natively")
    demos: FlowDemosConfig = FlowDemosConfig()
    pretrained: str | None = Field(None, description="a local torchvision raft_large / raft_small state_dict "
                                   "(.pth, never downloaded) that makes the demo flows instead of the trained "
                                   "model, as the thesis's pretrained RAFT (§6.5.2); needs demos.estimator: raft; "
                                   "null: the trained model")


class FlowParams(StageParams):
    """What stage `flow` reads from params.yaml."""

    seed: Seed = 0
    device: Device = "auto"
    deterministic: Deterministic = True
    flow: FlowConfig = FlowConfig()
