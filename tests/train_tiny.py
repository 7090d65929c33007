"""A tiny regression trained with pipeline.train.fit; tests run it as a subprocess and under torchrun.

    python tests/train_tiny.py --ckpt DIR --out DIR [--steps N] [--sleep S] [--dropout P] [--live DIR]

Writes OUT/rank<r>.safetensors (final weights of every rank) and, on rank 0, OUT/result.json.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import torch
from safetensors.torch import save_file
from torch import nn

from pipeline.train import fit, seed_everything
from pipeline.train.params import TrainConfig

DIM, BATCH = 8, 16
TRUE_W = torch.linspace(-1.0, 1.0, DIM)  # y = x·w + 0.3·sin(2x₀) + noise: mostly linear, quick to fit


class TinyMLP(nn.Module):
    def __init__(self, dropout: float = 0.0) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(DIM, 32), nn.Tanh(), nn.Dropout(dropout), nn.Linear(32, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)


def make_batch(step: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    x = torch.randn(BATCH, DIM, generator=g)
    y = x @ TRUE_W + 0.3 * torch.sin(2 * x[:, 0]) + 0.01 * torch.randn(BATCH, generator=g)
    return x, y


def mse_loss(model: nn.Module, batch: tuple[torch.Tensor, torch.Tensor]) -> dict[str, torch.Tensor]:
    x, y = batch
    err = model(x) - y
    return {"loss": err.pow(2).mean(), "mae": err.abs().mean().detach()}


def tiny_config(steps: int = 40, **overrides: object) -> TrainConfig:
    base = dict(steps=steps, batch_size=BATCH, lr=1e-2, weight_decay=1e-4, schedule="cosine", warmup_steps=4,
                grad_clip=1.0, ema_decay=0.9, checkpoint_every=5, log_every=2)
    return TrainConfig(**{**base, **overrides})


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ckpt", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--sleep", type=float, default=0.0, help="seconds batch_fn waits, to make a run slow")
    ap.add_argument("--dropout", type=float, default=0.0)
    ap.add_argument("--live", type=Path, default=None)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    seed_everything(args.seed)
    model = TinyMLP(args.dropout)

    def batch_fn(step: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        time.sleep(args.sleep)
        return make_batch(step, g)

    result = fit(model, batch_fn, mse_loss, tiny_config(args.steps), seed=args.seed, ckpt_dir=args.ckpt,
                 live_dir=args.live, desc="tiny")
    rank = int(os.environ.get("RANK", "0"))
    args.out.mkdir(parents=True, exist_ok=True)
    weights = {k: v.contiguous() for k, v in result.model.state_dict().items()}
    save_file(weights, str(args.out / f"rank{rank}.safetensors"))
    if rank == 0:
        (args.out / "result.json").write_text(json.dumps(
            {"losses": result.losses, "steps": result.steps, "resumed_from": result.resumed_from}))


if __name__ == "__main__":
    main()
