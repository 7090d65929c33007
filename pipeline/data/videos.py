"""The shapes-world videos every method reads: all frames in memory with their captions and visible objects,
as float tensors, and the uniformly spaced frames a video is annotated or captioned on (§4.5.3, §5.3)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.errors import ArtifactError
from pipeline.io import load_npy, read_table


def with_article(name: str) -> str:
    """ "red circle" -> "a red circle", "orange star" -> "an orange star"."""
    return f"an {name}" if name[0] in "aeiou" else f"a {name}"


def scene_caption(objects: Sequence[dict[str, Any]]) -> str:
    """The objects visible in a frame, e.g. "a red circle and a blue star" ("an empty scene" when none)."""
    names = [with_article(f"{o['color']} {o['category']}") for o in objects]
    if not names:
        return "an empty scene"
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


@dataclass
class WorldVideos:
    """Videos of some splits of the shapes world, all frames in memory: (N, T, H, W, 3) uint8."""

    ids: list[str]
    motions: list[str]
    captions: list[str]
    frames: np.ndarray
    objects: list[list[list[dict[str, Any]]]]  # [video][frame] -> visible objects, largest first

    @classmethod
    def load(cls, world_dir: Path, splits: Sequence[str]) -> WorldVideos:
        world_dir = Path(world_dir)
        videos = [v for v in read_table(world_dir / "videos.parquet", "videos").to_pylist() if v["split"] in splits]
        if not videos:
            raise ArtifactError(f"{world_dir}/videos.parquet: no videos in splits {list(splits)}; make "
                                "world.num_videos larger")
        frames = np.stack([load_npy(world_dir / "frames" / f"{v['video_id']}.npy", "uint8", 4) for v in videos])
        per: dict[tuple[str, int], list[dict[str, Any]]] = {}
        for o in read_table(world_dir / "objects.parquet", "objects").to_pylist():
            if o["visible"]:
                per.setdefault((o["video_id"], o["frame"]), []).append(o)
        area = lambda o: (o["x2"] - o["x1"]) * (o["y2"] - o["y1"])  # noqa: E731
        objects = [[sorted(per.get((v["video_id"], t), []), key=lambda o: (-area(o), o["object_id"]))
                    for t in range(frames.shape[1])] for v in videos]
        return cls([v["video_id"] for v in videos], [v["motion"] for v in videos], [v["caption"] for v in videos],
                   frames, objects)

    def __len__(self) -> int:
        return len(self.ids)


def to_float(frames: np.ndarray | torch.Tensor) -> torch.Tensor:
    """(..., H, W, 3) uint8 -> (..., 3, H, W) float in [0, 1]."""
    x = torch.as_tensor(np.asarray(frames))
    return x.movedim(-1, -3).float() / 255.0


def uniform_frames(num_frames: int, count: int) -> list[int]:
    """`count` evenly spaced frame indices over [0, num_frames) (all of them when the video is shorter)."""
    return sorted({int(round(v)) for v in np.linspace(0, num_frames - 1, min(count, num_frames))})
