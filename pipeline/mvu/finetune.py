"""The one fine-tune of the V-LLM (a deviation: no pretrained VLM exists here, §5.4 uses one untrained) on
training-video QA drawn uniformly over the trained row configurations; the vision tower stays frozen."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.mvu.extract import Timer
from pipeline.mvu.params import MVUConfig
from pipeline.mvu.questions import Question
from pipeline.mvu.rows import Context, Row, row_input, row_questions
from pipeline.mvu.vlm import Trainee, frames_to_pixels
from pipeline.train import fit


def batch_fn(train: Sequence[Question], ctx: Context, rows: dict[str, Row], batch_size: int
             ) -> Callable[[int, torch.Generator], dict[str, Any]]:
    """The fine-tune's batches: one trained row configuration a step, drawn uniformly, then its questions."""
    names = [k for k, r in rows.items() if r.trained]

    def batch(step: int, g: torch.Generator) -> dict[str, Any]:
        row = rows[names[int(torch.randint(len(names), (1,), generator=g))]]
        pool = row_questions(row, train) or list(train)
        picked = [pool[i] for i in torch.randint(len(pool), (batch_size,), generator=g).tolist()]
        inputs = [row_input(row, q, ctx) for q in picked]
        pixels = None if row.image is None else frames_to_pixels(np.stack([x[0] for x in inputs]))
        return {"pixels": pixels, "prompts": [x[1] for x in inputs], "answers": [x[2][x[3]] for x in inputs]}

    return batch


def _loss(model: torch.nn.Module, b: dict[str, Any]) -> dict[str, torch.Tensor]:
    return {"loss": model(b["pixels"], b["prompts"], b["answers"])}


def fine_tune(vlm: Any, cfg: MVUConfig, train: Sequence[Question], ctx: Context, rows: dict[str, Row], *, seed: int,
              ckpt_dir: Path, live_dir: Path, desc: str, device: str, timer: Timer) -> tuple[Any, dict[str, float]]:
    """(the fine-tuned `vlm`, in eval mode on `device`, where its rows are scored; its first and last losses, each
    a mean of 5 steps)."""
    for p in vlm.vision.parameters():
        p.requires_grad_(False)  # the vision tower stays frozen; the adapter and the LM are tuned
    s = time.perf_counter()
    result = fit(Trainee(vlm), batch_fn(train, ctx, rows, cfg.train.batch_size), _loss, cfg.train, seed=seed,
                 ckpt_dir=ckpt_dir, live_dir=live_dir, desc=desc,
                 fingerprint={"mvu": cfg.model_dump(), "train": len(train)}, device=device)
    timer.add("fine_tune", s)
    return result.model.vlm.eval(), {"first_loss": float(np.mean(result.losses[:5])),
                                     "last_loss": float(np.mean(result.losses[-5:]))}
