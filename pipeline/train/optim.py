"""AdamW, the three learning-rate schedules of TrainConfig, and gradient clipping by global norm."""

from __future__ import annotations

import math
from collections.abc import Iterable

import torch
from torch import nn
from torch.optim.lr_scheduler import LambdaLR, LRScheduler, OneCycleLR

from pipeline.errors import ConfigError
from pipeline.train.params import TrainConfig


def make_optimizer(model: nn.Module, cfg: TrainConfig) -> torch.optim.AdamW:
    """AdamW over the trainable parameters only (frozen towers stay out); decay on all of them."""
    params = [p for p in model.parameters() if p.requires_grad]
    if not params:
        raise ConfigError(f"{type(model).__name__} has no trainable parameters; unfreeze some before fit()")
    return torch.optim.AdamW(params, lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay)


def warmup_cosine(step: int, warmup: int, total: int) -> float:
    """LR multiplier: linear 0→1 over `warmup` steps, then half a cosine to 0 at `total` (as diffusers)."""
    if step < warmup:
        return step / max(1, warmup)
    progress = (step - warmup) / max(1, total - warmup)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def warmup_constant(step: int, warmup: int) -> float:
    """LR multiplier: linear 0→1 over `warmup` steps, then 1 (as diffusers' constant-with-warm-up)."""
    return min(1.0, step / warmup) if warmup > 0 else 1.0


def make_scheduler(optimizer: torch.optim.Optimizer, cfg: TrainConfig) -> LRScheduler:
    """The schedule named by cfg.schedule, stepped once per optimiser step (cfg.steps in total)."""
    if cfg.schedule == "onecycle":
        # cycle_momentum=False keeps cfg.betas fixed, as RAFT's train.py does; cosine anneal as the brief sets
        return OneCycleLR(optimizer, max_lr=cfg.lr, total_steps=cfg.steps, pct_start=cfg.pct_start,
                          anneal_strategy="cos", cycle_momentum=False)
    if cfg.schedule == "cosine":
        return LambdaLR(optimizer, lambda s: warmup_cosine(s, cfg.warmup_steps, cfg.steps))
    if cfg.schedule == "constant":
        return LambdaLR(optimizer, lambda s: warmup_constant(s, cfg.warmup_steps))
    raise ConfigError(f"train.schedule: unknown schedule {cfg.schedule!r}; use cosine, onecycle or constant")


def clip_gradients(params: Iterable[nn.Parameter], max_norm: float) -> float:
    """Scale gradients so their global L2 norm is at most max_norm (0 disables); returns the norm before."""
    norm = torch.nn.utils.clip_grad_norm_(list(params), max_norm if max_norm > 0 else math.inf)
    return float(norm)
