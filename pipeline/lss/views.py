"""§3.4 view generation: two random intervals of a video, T frames uniformly spaced inside each (SVT's global
views), each view augmented CVRL-style with its own draw."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from pipeline.data.augment import augment_view
from pipeline.data.videos import to_float
from pipeline.lss.params import ViewsConfig


def interval_indices(g: torch.Generator, num_frames: int, frames: int, min_span: float) -> np.ndarray:
    """T frame indices uniformly spaced over a random interval covering ≥ min_span of the video."""
    shortest = max(1, min(num_frames, round(min_span * num_frames)))
    span = int(torch.randint(shortest, num_frames + 1, (), generator=g))
    start = int(torch.randint(0, num_frames - span + 1, (), generator=g))
    return np.round(np.linspace(start, start + span - 1, frames)).astype(int)


def make_view(video: np.ndarray, g: torch.Generator, cfg: ViewsConfig) -> torch.Tensor:
    """One augmented view (T, 3, size, size) in [0, 1] of a video (F, H, W, 3) uint8."""
    clip = to_float(video[interval_indices(g, len(video), cfg.frames, cfg.min_span)])
    return augment_view(clip, g, cfg.size, cfg.crop_scale, cfg.flip, cfg.jitter, cfg.grayscale)


def view_batch_fn(frames: np.ndarray | Sequence[np.ndarray], cfg: ViewsConfig,
                  batch_size: int) -> Callable[[int, torch.Generator], dict[str, torch.Tensor]]:
    """batch_fn of the shared loop: `batch_size` random videos of frames ((N, F, H, W, 3), or a sequence of
    (F, H, W, 3) decoded on access), two views each."""

    def batch(step: int, g: torch.Generator) -> dict[str, torch.Tensor]:
        idx = torch.randint(0, len(frames), (batch_size,), generator=g).tolist()
        videos = [frames[i] for i in idx]  # decoded once for both views
        v1 = torch.stack([make_view(v, g, cfg) for v in videos])
        v2 = torch.stack([make_view(v, g, cfg) for v in videos])
        return {"view1": v1, "view2": v2}

    return batch
