"""FlyingChairs-style frame pairs with exact flow (Dosovitskiy et al. 2015; docs/design.md §6 Flow).

A textured background and foreground layers (ellipses, convex polygons, stars), each placed in frame 1 by an
affine A1 and moved by its own affine M (rotation and scale about the layer centre, then a translation), so
frame 2 shows it under M∘A1. Both frames are rendered alike: cv2.warpAffine of every layer's texture and
antialiased mask, composited back to front. The flow at pixel centre p of frame 1 is then exactly
M_top(p) − p, top being the front-most layer there (layer-id maps: mask ≥ 0.5). A pixel is valid when its
destination lies in the frame and shows the same layer in frame 2, and neither p in frame 1 nor the rounded
destination in frame 2 is a layer edge (within 1 px of another layer id, or antialias-mixed).

Pixel (x, y) has its centre at integer coordinates; flow is (dx, dy) = (column, row) displacement, so
frame2(p + flow(p)) ≈ frame1(p) on valid pixels. numpy and OpenCV only; one generator state gives
byte-identical pairs. Split seeds: pair i of a split is drawn from default_rng([SPLIT_ID[split], i]).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from pipeline.flow.pairs import FlowPairs
from pipeline.flow.params import ChairsConfig

SPLIT_ID = {"train": 0, "val": 1, "test": 2}  # first word of every generator seed: splits never share one
HELD_OUT = ("val", "test")                    # the splits chairs_pairs builds; training draws via train_rng
REF_SIZE = 64             # ChairsConfig motion sizes are px at 64² and scale with size / 64
OCTAVES = 4               # value-noise octaves per texture
MIN_CELLS = 3             # coarsest octave: 3 noise cells per frame side
MIN_PERIOD = 4            # finest octave cell, px (two pyrUp steps): resamples within about 1 grey level
NOISE_DECAY = 0.5         # octave amplitude ∝ cells^-0.5: detail at every scale, coarse structure dominates
PATTERN_P = 0.5           # share of textures that also carry stripes or a soft checker
MIN_STRIPE = 8.0          # shortest stripe/checker-diagonal period, px: 6 px resampled 3× worse (measured)
CHECKER_GAIN = 2.0        # checker = tanh(gain · product of two crossed waves): soft squares
ALPHA_TOP = 0.5           # a layer owns a pixel where its warped mask is at least this
MIX_EPS = 0.02            # an owned pixel whose layer gives < 1 − this of its colour is antialias-mixed
AA_SHIFT = 4              # cv2 drawing with 4 fractional bits: sub-pixel shape vertices
BORDER = 2                # empty px round a layer's mask canvas: its bilinear warp fades to 0 inside it


@dataclass
class Layer:
    """One layer on its own canvas: texture and mask, canvas → frame 1 placement and frame 1 → 2 motion."""

    texture: np.ndarray       # (K, K, 3) float32 in 0..255
    mask: np.ndarray | None   # (K, K) float32 coverage 0..1; None: the background, covering everything
    place: np.ndarray         # (2, 3) float64 affine A1: canvas → frame 1
    motion: np.ndarray        # (2, 3) float64 affine M: frame 1 → frame 2


@dataclass
class Scene:
    """Layers back to front: layers[0] is the background, layer id i is layers[i]."""

    layers: list[Layer]


def train_rng(seed: int) -> np.random.Generator:
    """The generator of training sample `seed`; held-out splits use other first seed words."""
    return np.random.default_rng([SPLIT_ID["train"], seed])


def chairs_pair(rng: np.random.Generator, size: int, cfg: ChairsConfig
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """frame1, frame2 (size, size, 3) uint8 RGB; flow (size, size, 2) float32 (dx, dy) px on frame1's pixels;
    valid (size, size) bool."""
    return _render(_draw_scene(rng, size, cfg), size)


def chairs_pairs(split: str, count: int, size: int, cfg: ChairsConfig) -> FlowPairs:
    """`count` pairs of held-out split "val" or "test"; pair i drawn from default_rng([SPLIT_ID[split], i])."""
    if split not in HELD_OUT:
        raise ValueError(f"chairs pairs: unknown split {split!r}; expected one of {', '.join(HELD_OUT)}")
    if count < 1:
        raise ValueError(f"chairs pairs: count must be at least 1, got {count}")
    rngs = (np.random.default_rng([SPLIT_ID[split], i]) for i in range(count))
    return FlowPairs.stack([chairs_pair(rng, size, cfg) for rng in rngs])


def _affine(angle: float, scale: float, centre: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """2×3: rotate by `angle` degrees and scale about `centre`, then translate by `shift`."""
    a = math.radians(angle)
    c, s = scale * math.cos(a), scale * math.sin(a)
    cx, cy = float(centre[0]), float(centre[1])
    # the offset is centre − lin·centre + shift: exactly the shift when lin is the identity
    return np.array([[c, -s, cx - (c * cx - s * cy) + shift[0]], [s, c, cy - (s * cx + c * cy) + shift[1]]])


def _compose(outer: np.ndarray, inner: np.ndarray) -> np.ndarray:
    """2×3 affine outer∘inner."""
    out = outer[:, :2] @ inner
    out[:, 2] += outer[:, 2]
    return out


def _motion(rng: np.random.Generator, cfg: ChairsConfig, size: int, frac: float, centre: np.ndarray
            ) -> np.ndarray:
    """A motion affine from frac × the config's ranges: uniform translation per axis, rotation and scale."""
    shift = rng.uniform(-1, 1, 2) * (cfg.max_translation * frac * size / REF_SIZE)
    angle, scale = rng.uniform(-1, 1, 2) * (cfg.max_rotation * frac, cfg.max_scale * frac)
    return _affine(angle, 1 + scale, centre, shift)


def _displacement_bound(radius: float, cfg: ChairsConfig, size: int, frac: float) -> float:
    """Largest |M(p) − p| of a motion from `_motion` over |p − centre| ≤ radius (scale 1 + s at the max angle)."""
    s, a = 1 + cfg.max_scale * frac, math.radians(min(180.0, cfg.max_rotation * frac))
    shift = math.sqrt(2) * cfg.max_translation * frac * size / REF_SIZE
    return shift + radius * math.sqrt(max(0.0, s * s - 2 * s * math.cos(a) + 1))


@lru_cache(maxsize=16)
def _grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates xs, ys (h, w) float32, read-only (cached)."""
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    xs.flags.writeable = ys.flags.writeable = False
    return xs, ys


def _texture(rng: np.random.Generator, h: int, w: int, size: int) -> np.ndarray:
    """(h, w, 3) float32 in 0..255: multi-octave value noise under a random colour mix, maybe with stripes
    or a soft checker, each channel normalised to a random centre ± 2.5σ (clipped) so it spans most of 0..255.

    Octaves run from MIN_CELLS cells per frame side to one cell per MIN_PERIOD px. They are summed on the
    finest octave's grid (the coarser ones cubic-upsampled onto it), and the sum is upsampled 4× by two
    Gaussian pyramid steps (cv2.pyrUp: 4× cheaper than a cubic resize, measured). Feature sizes are in frame
    px, so every layer has the same scales whatever its canvas."""
    gh, gw = max(2, -(-h // MIN_PERIOD)), max(2, -(-w // MIN_PERIOD))
    ratio = size / (MIN_PERIOD * MIN_CELLS)  # finest / coarsest cells per frame side
    weights = rng.uniform(0.3, 1.0, OCTAVES)
    noise = rng.random((gh, gw, 3), np.float32)  # uncentred: the normalisation below removes the mean
    noise *= np.float32(weights[-1] * ratio ** -NOISE_DECAY)
    for k in range(OCTAVES - 1):
        cells = MIN_CELLS * ratio ** (k / (OCTAVES - 1))
        grid = rng.random((max(2, round(cells * h / size)), max(2, round(cells * w / size)), 3), np.float32)
        weight = np.float32(weights[k] * (MIN_CELLS / cells) ** NOISE_DECAY)
        noise += weight * cv2.resize(grid, (gw, gh), interpolation=cv2.INTER_CUBIC)
    noise = cv2.transform(noise, rng.normal(size=(3, 3)))  # colour mix: linear, so done on the small grid
    tex = np.ascontiguousarray(cv2.pyrUp(cv2.pyrUp(noise))[:h, :w])  # a copy only if h, w ∤ 4
    if rng.random() < PATTERN_P:
        xs, ys = _grid(h, w)
        period = math.exp(rng.uniform(math.log(MIN_STRIPE), math.log(max(MIN_STRIPE, size / 3))))  # log-uniform
        angle, phase, phase2 = rng.uniform(0, 1, 3) * (math.pi, 2 * math.pi, 2 * math.pi)
        checker = rng.random() < 0.5
        k = 2 * math.pi / period / (math.sqrt(2) if checker else 1)  # crossed waves k: product at √2·k
        c, s = np.float32(k * math.cos(angle)), np.float32(k * math.sin(angle))
        u = np.sin(xs * c + ys * s + np.float32(phase))
        if checker:  # soft checker: product of two crossed waves, squashed
            u = np.tanh(np.float32(CHECKER_GAIN) * u * np.sin(ys * c - xs * s + np.float32(phase2)))
        colour = rng.normal(0, 1, 3) * cv2.meanStdDev(tex)[1][:, 0]  # as strong as the noise, per channel
        tex += cv2.merge([u * np.float32(v) for v in colour])  # cv2, not numpy broadcasting: 3× faster here
    mean, std = (v[:, 0] for v in cv2.meanStdDev(tex))
    centre, spread = 110 + 36 * rng.random(3), 40 + 14 * rng.random(3)  # centre ± 2.5 spread: about 0..255
    gain, affine = spread / (std + 1e-6), np.zeros((3, 4))
    affine[(0, 1, 2), (0, 1, 2)], affine[:, 3] = gain, centre - gain * mean
    tex = cv2.transform(tex, affine)  # per-channel gain and offset
    return np.clip(tex, 0, 255, out=tex)


def _mask(rng: np.random.Generator, k: int, radius: float) -> np.ndarray:
    """(k, k) float32 coverage of an ellipse, convex polygon or star of circumradius `radius`, centred on the
    canvas, drawn antialiased with sub-pixel vertices."""
    img = np.zeros((k, k), np.uint8)
    one, c = 1 << AA_SHIFT, (k - 1) / 2
    kind = rng.integers(3)
    if kind == 0:  # ellipse, long axis = radius
        axes = (round(radius * one), round(radius * rng.uniform(0.4, 1.0) * one))
        cv2.ellipse(img, (round(c * one), round(c * one)), axes, rng.uniform(0, 180), 0, 360, 255, -1,
                    cv2.LINE_AA, AA_SHIFT)
    else:  # convex: jittered vertices on the circle; star: alternate tips and inner vertices
        n = int(rng.integers(3, 9)) if kind == 1 else 2 * int(rng.integers(4, 8))
        angles = (np.arange(n) + rng.uniform(-0.3, 0.3, n)) * (2 * math.pi / n) + rng.uniform(0, 2 * math.pi)
        radii = np.full(n, radius) if kind == 1 else np.where(np.arange(n) % 2, rng.uniform(0.35, 0.7), 1) * radius
        pts = np.stack([c + radii * np.cos(angles), c + radii * np.sin(angles)], axis=1)
        cv2.fillPoly(img, [np.round(pts * one).astype(np.int32)], 255, cv2.LINE_AA, AA_SHIFT)
    return img.astype(np.float32) / 255


def _draw_scene(rng: np.random.Generator, size: int, cfg: ChairsConfig) -> Scene:
    """Every random draw of one pair, in a fixed order: background, then each foreground layer."""
    lo, hi = cfg.layers
    if not 0 <= lo <= hi <= 254:
        raise ValueError(f"chairs: layers must be an inclusive range within 0..254, got {cfg.layers}")
    if not 0 < cfg.layer_size[0] <= cfg.layer_size[1]:
        raise ValueError(f"chairs: layer_size must be an increasing range of positive fractions, got {cfg.layer_size}")
    centre = np.full(2, (size - 1) / 2)
    # background canvas, a multiple of 4 px (the texture's pyramid): the frame plus a margin past the largest
    # displacement of the background's inverse motion (its bound / the smallest scale), 1 px for the sub-pixel
    # offset and 1 for bilinear lookups
    reach = _displacement_bound(size / math.sqrt(2), cfg, size, cfg.background_motion)
    margin = math.ceil(reach / (1 - cfg.max_scale * cfg.background_motion)) + 2
    side = -(-(size + 2 * margin) // MIN_PERIOD) * MIN_PERIOD
    texture = _texture(rng, side, side, size)
    offset = rng.uniform(0, 1, 2) - (side - size) / 2  # sub-pixel: frame 1 is bilinearly resampled, as frame 2 is
    background = Layer(texture, None, np.array([[1.0, 0, offset[0]], [0, 1.0, offset[1]]]),
                       _motion(rng, cfg, size, cfg.background_motion, centre))
    layers = [background]
    for _ in range(int(rng.integers(lo, hi + 1))):
        radius = rng.uniform(*cfg.layer_size) * size / 2  # extent = the shape's circumscribed diameter
        k = -(-(math.ceil(2 * radius) + 2 * BORDER + 1) // MIN_PERIOD) * MIN_PERIOD
        canvas_centre, where = np.full(2, (k - 1) / 2), rng.uniform(0, size - 1, 2)  # centre anywhere in frame
        place = _affine(rng.uniform(0, 360), 1.0, canvas_centre, where - canvas_centre)  # random orientation
        mask = _mask(rng, k, radius)
        layers.append(Layer(_texture(rng, k, k, size), mask, place, _motion(rng, cfg, size, 1.0, where)))
    return Scene(layers)


def _render_frame(scene: Scene, sources: list[tuple[np.ndarray, np.ndarray | None]], size: int, second: bool
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frame 1 (A1) or 2 (M∘A1) from each layer's (premultiplied texture, mask): image (size, size, 3) float32,
    layer ids (size, size) uint8 and edge (size, size) bool: pixels within 1 px of another id, or antialias-mixed
    (the owning layer gives < 1 − MIX_EPS of the colour)."""
    shape = (size, size)
    background, _ = sources[0]
    a = _compose(scene.layers[0].motion, scene.layers[0].place) if second else scene.layers[0].place
    # the background's margin covers the frame; reflected borders are only a fallback
    img = cv2.warpAffine(background, a, shape, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    ids, own = np.zeros(shape, np.uint8), np.ones(shape, np.float32)
    for i, (layer, (tex, mask)) in enumerate(zip(scene.layers, sources, strict=True)):
        if mask is None:
            continue
        a = _compose(layer.motion, layer.place) if second else layer.place
        # premultiplied alpha: texture and mask resample alike, and the canvas outside the mask is transparent
        alpha = cv2.warpAffine(mask, a, shape, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        rest = 1 - alpha
        img *= cv2.merge([rest, rest, rest])  # same-shape product: numpy broadcasting over 3 is 5× slower
        img += cv2.warpAffine(tex, a, shape, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        top = cv2.compare(alpha, ALPHA_TOP, cv2.CMP_GE)  # 255 where this layer owns the pixel
        ids = cv2.max(ids, cv2.bitwise_and(top, i))  # later layers have larger ids: the front-most wins
        # the owning layer's colour share: this alpha where it takes over, else the old share × (1 − alpha);
        # max() gives exactly that wherever either is ≥ 0.5, all the MIX_EPS test needs
        own = np.maximum(alpha, own * rest)
    edge = (cv2.dilate(ids, None) != cv2.erode(ids, None)) | (own < 1 - MIX_EPS)  # 3×3: within 1 px
    return img, ids, edge


def _render(scene: Scene, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pair of a scene: frames, exact flow M_top(p) − p and validity (see the module docstring)."""
    sources = [(layer.texture if layer.mask is None else layer.texture * cv2.merge([layer.mask] * 3), layer.mask)
               for layer in scene.layers]  # premultiplied textures
    img1, ids1, edge1 = _render_frame(scene, sources, size, False)
    img2, ids2, edge2 = _render_frame(scene, sources, size, True)
    xs, ys = _grid(size, size)
    # each layer's (A − I | b): flow (A − I) p + b, exactly b for a translation; taken per pixel by owner
    table = (np.stack([layer.motion for layer in scene.layers]) - np.eye(2, 3)).reshape(-1, 6).astype(np.float32)
    coef = np.take(table, ids1.astype(np.intp), axis=0)  # (size, size, 6); uint8 fancy indexing is 4× slower
    flow = np.empty((size, size, 2), np.float32)
    fx = np.multiply(coef[..., 0], xs, out=flow[..., 0])
    fx += coef[..., 1] * ys
    fx += coef[..., 2]
    fy = np.multiply(coef[..., 3], xs, out=flow[..., 1])
    fy += coef[..., 4] * ys
    fy += coef[..., 5]
    dx, dy = xs + fx, ys + fy  # destination M_top(p)
    inside = (dx >= 0) & (dx <= size - 1) & (dy >= 0) & (dy <= size - 1)  # bilinear lookups stay in frame
    rx = np.clip(dx + 0.5, 0, size - 1).astype(np.intp)  # ≥ 0 there: truncation rounds to the nearest pixel
    ry = np.clip(dy + 0.5, 0, size - 1).astype(np.intp)
    dest = ry * size + rx
    same = np.take(ids2.ravel(), dest) == ids1  # the same layer there in frame 2: not occluded
    valid = inside & same & ~edge1 & ~np.take(edge2.ravel(), dest)
    frames = (np.rint(img).astype(np.uint8) for img in (img1, img2))  # composites stay within 0..255
    return *frames, flow, valid
