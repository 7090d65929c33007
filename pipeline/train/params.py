"""Params of the shared training loop: the `train:` block of every training stage's section."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from pipeline.config import Section
from pipeline.train.device import Bf16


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
    bf16: Bf16 = Field(False, description="torch.autocast bfloat16 on the device in use; auto: only where the "
                       "device runs bf16 natively (pipeline.train.device.native_bf16)")
    num_workers: int = Field(0, ge=0, description="DataLoader worker processes")
