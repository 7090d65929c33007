"""The RAFT-style model's training mix: shapes-world pairs, FlyingChairs-style pairs and exact MetaWorld flow
of the training demos, drawn per sample with the weights of `flow.mix` (docs/design.md §6 Flow)."""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.flow.augment import augment_pair
from pipeline.flow.chairs import chairs_pair, train_rng
from pipeline.flow.data import WorldPairs
from pipeline.flow.exact import EpisodeGeometry
from pipeline.flow.metrics import moving
from pipeline.flow.params import FlowConfig
from pipeline.io import load_npy

SOURCES = ("shapes", "chairs", "metaworld")
Sample = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]


def _tensors(a: np.ndarray, b: np.ndarray, flow: np.ndarray, valid: np.ndarray) -> Sample:
    img1, img2 = (torch.from_numpy(np.array(x)).permute(2, 0, 1).float() for x in (a, b))
    mask = torch.from_numpy(moving(flow)).float()
    return img1, img2, torch.from_numpy(np.array(flow)).permute(2, 0, 1), torch.from_numpy(valid).float(), mask


class DemoPairs:
    """Exact flow between frames i and i ± j (1 ≤ j ≤ max_offset) of the training demo episodes."""

    def __init__(self, demos_dir: Path, episodes: list[dict[str, Any]], max_offset: int) -> None:
        self.demos_dir, self.max_offset = Path(demos_dir), max_offset
        self.ids = [e["episode_id"] for e in episodes if e["split"] == "train"]
        self.rgb = [load_npy(self.demos_dir / "episodes" / i / "rgb.npy", np.uint8, 4) for i in self.ids]
        self.geometry = [EpisodeGeometry.load(self.demos_dir / "episodes" / i) for i in self.ids]

    def fingerprint(self) -> str:
        return hashlib.sha256((self.demos_dir / "episodes.parquet").read_bytes()).hexdigest()

    def sample(self, g: torch.Generator) -> Sample:
        e = int(torch.randint(0, len(self.ids), (), generator=g))
        n = len(self.rgb[e])
        k = int(torch.randint(1, min(self.max_offset, n - 1) + 1, (), generator=g))
        i = int(torch.randint(0, n - k, (), generator=g))
        i, j = (i, i + k) if torch.rand((), generator=g) < 0.5 else (i + k, i)  # forward or backward
        return _tensors(self.rgb[e][i], self.rgb[e][j], *self.geometry[e].flow(i, j))


class TrainingMix:
    """batch_fn of the shared loop over the sources of `cfg.mix` with a positive weight."""

    def __init__(self, cfg: FlowConfig, world: WorldPairs, demos: DemoPairs | None) -> None:
        self.cfg, self.world, self.demos = cfg, world, demos
        weights = cfg.mix.model_dump()
        self.names = [s for s in SOURCES if weights[s] > 0]
        self.weights = torch.tensor([weights[s] for s in self.names], dtype=torch.float64)

    def fingerprint(self) -> dict[str, str]:
        out = {"shapes": self.world.fingerprint()}
        if self.demos is not None:
            out["metaworld"] = self.demos.fingerprint()
        return out

    def sample(self, g: torch.Generator, shift: int) -> Sample:
        cfg, crop = self.cfg, self.cfg.crop
        source = self.names[int(torch.multinomial(self.weights, 1, generator=g))]
        if source == "shapes":
            i = int(torch.randint(0, len(self.world), (), generator=g))
            return self.world.sample(i, g, crop, shift, cfg.paste_shift)
        if source == "chairs":  # generated at the crop size; a seed of the training namespace
            rng = train_rng(int(torch.randint(0, 2**62, (), generator=g)))
            sample = _tensors(*chairs_pair(rng, crop, cfg.chairs))
        else:
            sample = self.demos.sample(g)
        return augment_pair(*sample, g, crop)  # crop, dihedral transform, colour jitter; no pan or paste

    def batch_fn(self, batch_size: int, pan_steps: int) -> Callable[[int, torch.Generator], dict[str, torch.Tensor]]:
        """B samples per step (drawn with g, so a pure function of the step); the shapes world's pans shrink
        from flow.max_shift px at step 0 to none at pan_steps."""
        max_shift = self.cfg.max_shift

        def batch(step: int, g: torch.Generator) -> dict[str, torch.Tensor]:
            shift = math.ceil(max_shift * (1 - step / pan_steps)) if step < pan_steps else 0
            cols = list(zip(*(self.sample(g, shift) for _ in range(batch_size)), strict=True))
            names = ("image1", "image2", "flow", "valid", "objects")
            return dict(zip(names, map(torch.stack, cols), strict=True))

        return batch
