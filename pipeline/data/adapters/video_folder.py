"""Every video under a folder, unlabelled (paper: Kinetics-400's training videos for LSS's self-distillation),
decoded lazily: the i-th item is its frames, uniformly sampled."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline.data.adapters.action_videos import sample_frames
from pipeline.errors import ArtifactError, ConfigError

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".webm", ".mov")


class VideoFolder(Sequence):
    """Videos (files ending in VIDEO_SUFFIXES, any depth, sorted by path) under root; item i: (frames, size,
    size, 3) uint8, `frames` uniform frames, short side resized to size and centre-cropped."""

    def __init__(self, root: Path, frames: int, size: int, max_videos: int = 0) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise ArtifactError(f"{self.root}: video folder not found; point lss.data.root at the folder of "
                                "training videos (e.g. Kinetics-400's train/)")
        if frames < 1 or size < 1 or max_videos < 0:
            raise ConfigError(f"VideoFolder: frames={frames}, size={size}, max_videos={max_videos}; frames and size "
                              "must be positive, max_videos ≥ 0")
        paths = sorted(p for p in self.root.rglob("*") if p.suffix.lower() in VIDEO_SUFFIXES and p.is_file())
        if not paths:
            raise ArtifactError(f"{self.root}: no video files ({', '.join(VIDEO_SUFFIXES)}) under it; extract the "
                                "training videos there")
        if max_videos and max_videos < len(paths):
            paths = [paths[i] for i in np.round(np.linspace(0, len(paths) - 1, max_videos)).astype(int)]
        self.paths, self.frames, self.size = paths, frames, size

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, i: int) -> np.ndarray:  # type: ignore[override]
        return sample_frames(self.paths[i], self.frames, self.size)
