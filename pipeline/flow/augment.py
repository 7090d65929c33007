"""Training augmentation that keeps the ground-truth flow exact (no resampling of the flow field).

Photometric: RAFT's colour jitter (brightness/contrast/saturation 0.4, hue 0.5/π), the same for both
frames, or drawn per frame with probability 0.2 (RAFT's asymmetric jitter). Spatial: a random crop and the
8 symmetries of the square (flips and a transpose), each with its exact action on (dx, dy), and a pan:
x_{t+1} moved by whole pixels, which adds the pan to every flow vector. Pans give every pixel motion, which
the mostly static shapes world lacks; without them the model stays at its zero-flow start.
"""

from __future__ import annotations

import math

import torch
import torchvision.transforms.v2.functional as TF
from torch import Tensor

JITTER = 0.4                # brightness / contrast / saturation factor range 1 ± 0.4 (RAFT)
HUE = 0.5 / math.pi         # hue shift range ± 0.5/π (RAFT)
ASYMMETRIC_P = 0.2          # probability of jittering the two frames independently (RAFT)


def _uniform(g: torch.Generator, low: float, high: float) -> float:
    return low + (high - low) * torch.rand((), generator=g).item()


def color_jitter(image: Tensor, g: torch.Generator) -> Tensor:
    """image: (3, H, W) float in [0, 255]; brightness, contrast, saturation, hue in that fixed order."""
    x = image / 255.0
    x = TF.adjust_brightness(x, _uniform(g, 1 - JITTER, 1 + JITTER))
    x = TF.adjust_contrast(x, _uniform(g, 1 - JITTER, 1 + JITTER))
    x = TF.adjust_saturation(x, _uniform(g, 1 - JITTER, 1 + JITTER))
    x = TF.adjust_hue(x, _uniform(g, -HUE, HUE))
    return x.clamp(0, 1) * 255.0


def photometric(image1: Tensor, image2: Tensor, g: torch.Generator) -> tuple[Tensor, Tensor]:
    if torch.rand((), generator=g).item() < ASYMMETRIC_P:
        return color_jitter(image1, g), color_jitter(image2, g)
    state = g.get_state()
    out1 = color_jitter(image1, g)
    g.set_state(state)  # replay the same draws: one jitter for both frames
    return out1, color_jitter(image2, g)


def flip_transpose(image1: Tensor, image2: Tensor, flow: Tensor, valid: Tensor, mask: Tensor,
                   hflip: bool, vflip: bool, transpose: bool) -> tuple[Tensor, ...]:
    """Exact dihedral transforms: images (3,H,W), flow (2,H,W) = (dx,dy), valid and mask (H,W)."""
    if hflip:  # x -> W-1-x: dx changes sign
        image1, image2, flow, valid, mask = (t.flip(-1) for t in (image1, image2, flow, valid, mask))
        flow = flow * torch.tensor([-1.0, 1.0]).view(2, 1, 1)
    if vflip:  # y -> H-1-y: dy changes sign
        image1, image2, flow, valid, mask = (t.flip(-2) for t in (image1, image2, flow, valid, mask))
        flow = flow * torch.tensor([1.0, -1.0]).view(2, 1, 1)
    if transpose:  # (x, y) -> (y, x): the two components swap
        image1, image2, flow, valid, mask = (t.transpose(-1, -2) for t in (image1, image2, flow, valid, mask))
        flow = flow.flip(0)
    return image1, image2, flow, valid, mask


def random_crop(tensors: tuple[Tensor, ...], size: int, g: torch.Generator) -> tuple[Tensor, ...]:
    """The same size×size window of every tensor (last two dims H, W); flow values are unchanged."""
    h, w = tensors[0].shape[-2:]
    top = int(torch.randint(0, h - size + 1, (), generator=g))
    left = int(torch.randint(0, w - size + 1, (), generator=g))
    return tuple(t[..., top:top + size, left:left + size] for t in tensors)


def shift_second(image2: Tensor, flow: Tensor, valid: Tensor, sx: int, sy: int
                 ) -> tuple[Tensor, Tensor, Tensor]:
    """Translate x_{t+1} by whole pixels (sx, sy), as a camera pan would: every flow vector gains (sx, sy).

    Exact: x_{t+1}'(q) = x_{t+1}(q − s), so pixel p of x_t lands at p + f + s. Edges are replicated, and a
    pixel whose new target falls outside the frame becomes invalid.
    """
    h, w = image2.shape[-2:]
    ys = (torch.arange(h) - sy).clamp(0, h - 1)
    xs = (torch.arange(w) - sx).clamp(0, w - 1)
    image2 = image2[:, ys][:, :, xs]
    flow = flow + torch.tensor([float(sx), float(sy)]).view(2, 1, 1)
    gx, gy = torch.arange(w).view(1, w) + flow[0], torch.arange(h).view(h, 1) + flow[1]
    inside = (gx >= 0) & (gx <= w - 1) & (gy >= 0) & (gy <= h - 1)
    return image2, flow, valid * inside


def paste_object(image1: Tensor, image2: Tensor, flow: Tensor, valid: Tensor, mask: Tensor, patch: Tensor,
                 patch_mask: Tensor, top: int, left: int, dx: int, dy: int) -> tuple[Tensor, ...]:
    """Paste an object in front of everything, at (top, left) in x_t and moved by whole pixels (dx, dy) in
    x_{t+1} (FlyingChairs-style): its pixels get flow (dx, dy); pixels of x_t whose target it covers in
    x_{t+1} become invalid (occluded). Exact, as the object moves rigidly by whole pixels.

    patch: (3, h, w) colours, patch_mask: (h, w) bool; the object may extend past the frame edges.
    """
    image1, image2, flow, valid, mask = (t.clone() for t in (image1, image2, flow, valid, mask))
    H, W = valid.shape

    def footprint(y0: int, x0: int) -> tuple[Tensor, Tensor, Tensor]:
        """Frame pixels (ys, xs) covered by the object placed at (y0, x0), and the patch pixels they show."""
        py, px = torch.nonzero(patch_mask, as_tuple=True)
        ys, xs = py + y0, px + x0
        keep = (ys >= 0) & (ys < H) & (xs >= 0) & (xs < W)
        return ys[keep], xs[keep], patch[:, py[keep], px[keep]]

    y1, x1, c1 = footprint(top, left)
    y2, x2, c2 = footprint(top + dy, left + dx)
    covered = torch.zeros(H, W, dtype=torch.bool)
    covered[y2, x2] = True
    # a pixel of x_t is hidden at t+1 if any pixel next to its (sub-pixel) target is covered by the object
    gy, gx = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    ty, tx = gy + flow[1], gx + flow[0]
    hidden = torch.zeros(H, W, dtype=torch.bool)
    for yy in (ty.floor(), ty.ceil()):
        for xx in (tx.floor(), tx.ceil()):
            yi, xi = yy.long().clamp(0, H - 1), xx.long().clamp(0, W - 1)
            hidden |= covered[yi, xi]
    valid = valid * ~hidden
    image2[:, y2, x2] = c2
    image1[:, y1, x1] = c1
    flow[:, y1, x1] = torch.tensor([float(dx), float(dy)]).view(2, 1)
    inside = (y1 + dy >= 0) & (y1 + dy < H) & (x1 + dx >= 0) & (x1 + dx < W)
    valid[y1, x1] = inside.float()
    mask[y1, x1] = 1.0
    return image1, image2, flow, valid, mask


def augment_pair(image1: Tensor, image2: Tensor, flow: Tensor, valid: Tensor, mask: Tensor,
                 g: torch.Generator, crop: int, max_shift: int = 0,
                 donor: tuple[Tensor, Tensor] | None = None, paste_shift: int = 0) -> tuple[Tensor, ...]:
    """One training sample: random crop; a pan of x_{t+1} by up to max_shift px; the donor object
    (colours, mask) pasted and moved by up to paste_shift px; a random dihedral transform; colour jitter."""
    image1, image2, flow, valid, mask = random_crop((image1, image2, flow, valid, mask), crop, g)
    if max_shift:
        sx, sy = torch.randint(-max_shift, max_shift + 1, (2,), generator=g).tolist()
        image2, flow, valid = shift_second(image2, flow, valid, sx, sy)
    if donor is not None and paste_shift:
        patch, patch_mask = donor
        (h, w), (H, W) = patch_mask.shape, valid.shape
        top = int(torch.randint(-(h // 2), H - h // 2, (), generator=g))
        left = int(torch.randint(-(w // 2), W - w // 2, (), generator=g))
        dx, dy = torch.randint(-paste_shift, paste_shift + 1, (2,), generator=g).tolist()
        image1, image2, flow, valid, mask = paste_object(image1, image2, flow, valid, mask, patch, patch_mask,
                                                         top, left, dx, dy)
    hflip, vflip, transpose = (bool(b) for b in torch.rand(3, generator=g) < 0.5)
    image1, image2, flow, valid, mask = flip_transpose(image1, image2, flow, valid, mask,
                                                       hflip, vflip, transpose)
    image1, image2 = photometric(image1, image2, g)
    return image1, image2, flow, valid, mask
