"""Shapes-world frames with their captions, and the per-view augmentations drawn from an explicit generator."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torchvision.transforms.v2.functional as TF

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


def _uniform(g: torch.Generator, lo: float, hi: float) -> float:
    return lo + (hi - lo) * float(torch.rand((), generator=g))


def random_resized_crop_box(g: torch.Generator, size: int, scale: tuple[float, float],
                            ratio: tuple[float, float] = (3 / 4, 4 / 3)) -> tuple[int, int, int, int]:
    """(top, left, h, w) of torchvision's RandomResizedCrop, drawn from g (10 tries, then the whole frame)."""
    for _ in range(10):
        area = size * size * _uniform(g, *scale)
        aspect = float(np.exp(_uniform(g, float(np.log(ratio[0])), float(np.log(ratio[1])))))
        w, h = round((area * aspect) ** 0.5), round((area / aspect) ** 0.5)
        if 0 < w <= size and 0 < h <= size:
            top = int(torch.randint(0, size - h + 1, (), generator=g))
            left = int(torch.randint(0, size - w + 1, (), generator=g))
            return top, left, h, w
    return 0, 0, size, size


def augment_view(clip: torch.Tensor, g: torch.Generator, out: int, scale: tuple[float, float], flip: float,
                 jitter: float, grayscale: float) -> torch.Tensor:
    """CVRL-style augmentation of one view (T, 3, H, W) in [0, 1], the same draw for all its frames: random-
    resized crop, horizontal flip, colour jitter (brightness, contrast, saturation 0.4, hue 0.1) with
    probability `jitter`, grayscale with probability `grayscale`."""
    top, left, h, w = random_resized_crop_box(g, clip.shape[-1], scale)
    x = TF.resized_crop(clip, top, left, h, w, [out, out], antialias=True)
    if float(torch.rand((), generator=g)) < flip:
        x = TF.horizontal_flip(x)
    if float(torch.rand((), generator=g)) < jitter:
        b, c, s = (_uniform(g, 0.6, 1.4) for _ in range(3))
        hue = _uniform(g, -0.1, 0.1)
        x = TF.adjust_hue(TF.adjust_saturation(TF.adjust_contrast(TF.adjust_brightness(x, b), c), s), hue)
    if float(torch.rand((), generator=g)) < grayscale:
        x = TF.rgb_to_grayscale(x, num_output_channels=3)
    return x.clamp(0, 1)
