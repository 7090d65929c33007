"""The shared training loop: seeding, DDP, checkpoint/resume, EMA, schedules, dvclive (docs/design.md §7)."""

from pipeline.train.checkpoint import run_hash
from pipeline.train.ema import ema_update, make_ema
from pipeline.train.loop import TrainResult, fit, to_device
from pipeline.train.optim import clip_gradients, make_optimizer, make_scheduler
from pipeline.train.seeding import derive_seed, seed_everything, step_generator

__all__ = [
    "TrainResult", "clip_gradients", "derive_seed", "ema_update", "fit", "make_ema", "make_optimizer",
    "make_scheduler", "run_hash", "seed_everything", "step_generator", "to_device",
]
