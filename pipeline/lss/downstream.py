"""Downstream action classification sets of the LSS evaluation (§3.3): the shapes world's held-out videos, or
UCF-101 / HMDB-51 through their official split files, each split a (train, test) pair of frame arrays."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pipeline.concepts.labels import world_action_labels, world_typical_labels
from pipeline.data.videos import WorldVideos
from pipeline.data.world_qa import MOTIONS
from pipeline.lss.params import DownstreamConfig


@dataclass
class Split:
    """One official split: frames (N, T, H, W, 3) uint8 and 0-based labels of its train and test videos, and a
    stable id per test video (the world's video id; the file's path under the video root)."""

    name: str
    train_frames: np.ndarray
    train_labels: torch.Tensor
    test_frames: np.ndarray
    test_labels: torch.Tensor
    test_ids: list[str]


@dataclass
class Downstream:
    """Class names as text and the splits scored (zero-shot and linear probe are averaged over them); the shapes
    world adds a second name per class, its motion with its typical actor."""

    name: str
    labels: list[str]
    splits: list[Split]
    typical_labels: list[str] | None = None


def world_downstream(train: WorldVideos, held: WorldVideos) -> Downstream:
    """The shapes world: its 11 motion programs as action labels, training videos against the held-out ones the
    caller passes (the test videos)."""
    y = lambda videos: torch.tensor([MOTIONS.index(m) for m in videos.motions])  # noqa: E731
    return Downstream("world", world_action_labels(),
                      [Split("test", train.frames, y(train), held.frames, y(held), list(held.ids))],
                      world_typical_labels())


def _subset(items: list, limit: int) -> list:
    """At most `limit` items, evenly spaced (0: all): a quick look at a large split keeps every class."""
    if not limit or len(items) <= limit:
        return items
    return [items[i] for i in np.round(np.linspace(0, len(items) - 1, limit)).astype(int)]


def action_downstream(cfg: DownstreamConfig, frames: int, size: int) -> Downstream:
    """UCF-101 or HMDB-51: `frames` uniform frames per video, short side resized to `size`, centre-cropped."""
    from pipeline.data.adapters import class_names, label_text, read_dataset, sample_frames

    names = [label_text(cfg.dataset, raw) for raw in class_names(cfg.dataset, Path(cfg.splits_dir))]
    splits = []
    for number in cfg.splits:
        videos = read_dataset(cfg.dataset, Path(cfg.video_root), Path(cfg.splits_dir), number)
        sides, ids = {}, []
        for side in ("train", "test"):
            chosen = _subset([v for v in videos if v.split == side], cfg.max_videos)
            sides[side] = (np.stack([sample_frames(v.path, frames, size) for v in chosen]),
                           torch.tensor([v.label_index for v in chosen]))
            ids = [Path(v.path).relative_to(cfg.video_root).as_posix() for v in chosen]  # the test side's, last
        splits.append(Split(f"split {number}", *sides["train"], *sides["test"], ids))
    return Downstream(cfg.dataset, names, splits)
