"""Params of stage `itp`: the image tower and its LiT-style training (docs/design.md §6 ITP)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from pipeline.config import Deterministic, Device, Section, Seed, StageParams
from pipeline.text.params import EncoderConfig
from pipeline.train.params import TrainConfig


class TowerConfig(Section):
    """An open_clip VisionTransformer: built from these widths (kind vit) or loaded whole (kind open_clip)."""

    kind: Literal["vit", "open_clip"] = Field("vit", description="vit: a small ViT trained here against the "
                                              "locked text tower; open_clip: CLIP loaded from `checkpoint`")
    image_size: int = Field(64, ge=16, description="input side in pixels (vit)")
    patch_size: int = Field(8, ge=2, description="patch side in pixels (vit)")
    width: int = Field(128, ge=16, description="token width (vit)")
    layers: int = Field(4, ge=1, description="transformer blocks (vit)")
    heads: int = Field(4, ge=1, description="attention heads (vit)")
    mlp_ratio: float = Field(4.0, gt=0, description="MLP width / token width (vit)")
    open_clip_model: str = Field("ViT-B-16", description="open_clip model name (open_clip)")
    checkpoint: str = Field("", description="local open_clip checkpoint file (open_clip); never a hub download")


class ITPConfig(Section):
    """LiT-style image–text pre-training on shapes-world frame–caption pairs."""

    tower: TowerConfig = TowerConfig()
    text: EncoderConfig = EncoderConfig()
    train: TrainConfig = TrainConfig(steps=300, batch_size=64, lr=1e-3, weight_decay=0.05, schedule="cosine",
                                     warmup_steps=30, checkpoint_every=100, log_every=10)
    video_caption_share: float = Field(0.5, ge=0, le=1, description="share of pairs captioned with the video's "
                                       "caption (its action); the rest name the objects visible in the frame")
    crop_scale: tuple[float, float] = Field((0.6, 1.0), description="random-resized-crop area range")


class ITPParams(StageParams):
    """What stage `itp` reads from params.yaml."""

    seed: Seed = 0
    device: Device = "auto"
    deterministic: Deterministic = True
    itp: ITPConfig = ITPConfig()
