"""The per-view augmentations of a clip (CVRL-style, §3.4), drawn from an explicit generator."""

from __future__ import annotations

import numpy as np
import torch
import torchvision.transforms.v2.functional as TF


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
