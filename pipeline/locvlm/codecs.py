"""Coordinates as text (thesis §4.5.1): NFP, IVB and DIGA, for boxes (x1, y1, x2, y2) and points (cx, cy), both
directions. Pixels in, text as it appears in an answer out, e.g. `[0.0195, 0.2344, 0.0586, 0.2832]`.

- NFP: x / W and y / H with 4 decimals.
- IVB: round(n_b · x / W), round(n_b · y / H), integers 0..n_b (n_b = `bins`: 224 for B, 336 for L).
- DIGA: the IVB integers measured from the centre of one of (bins / 14)² anchors of 14 × 14 bins — the anchor whose
  centre is closest to the object's — as [p, q, dx1, dy1, dx2, dy2] (boxes) or [p, q, dx, dy] (points).

Worked example (512² image, box (10, 120, 30, 145), n_b = 224): NFP [0.0195, 0.2344, 0.0586, 0.2832]; IVB
[4, 52, 13, 63]; DIGA anchor (0, 4) centred at (7, 63) and deviations (−3, −11, 6, 0). The thesis prints the
deviations without their signs, (0, 4, 3, 11, 6, 0); we keep the signs so that the code is invertible. Its
"p, q = 0 … 13" would be 14 anchors a side; 16² anchors of 14 px span the 224 bins, so p, q run 0 … 15."""

from __future__ import annotations

import re
from collections.abc import Sequence

CODECS = ("nfp", "ivb", "diga")
ANCHOR = 14  # bins per anchor side (§4.5.1: "each anchor covers a 14 × 14 pixel patch" of the 224² input)
LIST = re.compile(r"\[([^\[\]]*)\]")
INT = re.compile(r"[+-]?\d+")
FLOAT = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)")


def _check(codec: str, width: float, height: float, bins: int) -> None:
    if codec not in CODECS:
        raise ValueError(f"unknown coordinate codec {codec!r}; use one of {', '.join(CODECS)}")
    if not (width > 0 and height > 0):
        raise ValueError(f"image size {width}×{height} must be positive")
    if bins < 1 or (codec == "diga" and bins % ANCHOR):
        raise ValueError(f"bins={bins}: IVB needs ≥ 1 and DIGA a multiple of {ANCHOR} (224: 16² anchors, 336: 24²)")


def _bin(v: float, size: float, bins: int) -> int:
    return min(max(round(bins * v / size), 0), bins)  # "integer rounding" (Python's: half to even, 52.5 → 52)


def _anchor(c: float, bins: int) -> int:
    """The anchor index whose centre (14 a + 7) is closest to bin coordinate c."""
    return min(max(int((c - ANCHOR / 2) / ANCHOR + 0.5), 0), bins // ANCHOR - 1)


def _encode(xy: Sequence[float], width: float, height: float, codec: str, bins: int) -> str:
    _check(codec, width, height, bins)
    sizes = [width, height] * (len(xy) // 2)
    if codec == "nfp":
        return "[" + ", ".join(f"{min(max(v / s, 0.0), 1.0):.4f}" for v, s in zip(xy, sizes, strict=True)) + "]"
    ints = [_bin(v, s, bins) for v, s in zip(xy, sizes, strict=True)]
    if codec == "ivb":
        return "[" + ", ".join(map(str, ints)) + "]"
    cx, cy = (sum(ints[0::2]) / (len(ints) // 2), sum(ints[1::2]) / (len(ints) // 2))
    p, q = _anchor(cx, bins), _anchor(cy, bins)
    centre = [ANCHOR * p + ANCHOR // 2, ANCHOR * q + ANCHOR // 2]
    return "[" + ", ".join(map(str, [p, q] + [v - centre[i % 2] for i, v in enumerate(ints)])) + "]"


def _values(text: str, n: int, number: re.Pattern[str], what: str) -> list[str]:
    """The n comma-separated numbers of the one bracketed list in `text` (an answer may carry words around it)."""
    if not isinstance(text, str):
        raise ValueError(f"{what}: expected text, got {type(text).__name__}")
    lists = LIST.findall(text)
    if len(lists) != 1:
        raise ValueError(f"{what}: expected one bracketed list of {n} numbers, found {len(lists)} in {text!r}")
    parts = [p.strip() for p in lists[0].split(",")]
    if len(parts) != n or not all(number.fullmatch(p) for p in parts):
        raise ValueError(f"{what}: expected {n} comma-separated {'integers' if number is INT else 'numbers'}, got "
                         f"[{lists[0]}] in {text!r}")
    return parts


def _decode(text: str, n: int, width: float, height: float, codec: str, bins: int) -> tuple[float, ...]:
    _check(codec, width, height, bins)
    what = f"{codec.upper()} {'box' if n == 4 else 'point'}"
    sizes = [width, height] * (n // 2)
    if codec == "nfp":
        vals = [float(v) for v in _values(text, n, FLOAT, what)]
        if not all(0.0 <= v <= 1.0 for v in vals):
            raise ValueError(f"{what}: normalised coordinates must lie in [0, 1], got {text!r}")
        return tuple(v * s for v, s in zip(vals, sizes, strict=True))
    if codec == "ivb":
        ints = [int(v) for v in _values(text, n, INT, what)]
    else:
        p, q, *dev = [int(v) for v in _values(text, n + 2, INT, what)]
        side = bins // ANCHOR
        if not (0 <= p < side and 0 <= q < side):
            raise ValueError(f"{what}: anchor ({p}, {q}) is outside the {side}×{side} grid of bins={bins} in {text!r}")
        centre = [ANCHOR * p + ANCHOR // 2, ANCHOR * q + ANCHOR // 2]
        ints = [d + centre[i % 2] for i, d in enumerate(dev)]
    if not all(0 <= v <= bins for v in ints):
        raise ValueError(f"{what}: bins must lie in 0..{bins}, got {ints} from {text!r}")
    return tuple(v * s / bins for v, s in zip(ints, sizes, strict=True))


def encode_box(box: Sequence[float], width: float, height: float, codec: str, bins: int = 224) -> str:
    """(x1, y1, x2, y2) in pixels of a width × height image -> the codec's text (§4.5.1)."""
    if len(box) != 4:
        raise ValueError(f"a box is (x1, y1, x2, y2), got {len(box)} values")
    return _encode([float(v) for v in box], width, height, codec, bins)


def decode_box(text: str, width: float, height: float, codec: str,
               bins: int = 224) -> tuple[float, float, float, float]:
    """The codec's text (alone or inside an answer) -> (x1, y1, x2, y2) in pixels; ValueError when malformed."""
    x1, y1, x2, y2 = _decode(text, 4, width, height, codec, bins)
    return x1, y1, x2, y2


def encode_point(point: Sequence[float], width: float, height: float, codec: str, bins: int = 224) -> str:
    """(cx, cy) in pixels -> the codec's text: the point form of §4.5.1 ("rep_point")."""
    if len(point) != 2:
        raise ValueError(f"a point is (cx, cy), got {len(point)} values")
    return _encode([float(v) for v in point], width, height, codec, bins)


def decode_point(text: str, width: float, height: float, codec: str, bins: int = 224) -> tuple[float, float]:
    cx, cy = _decode(text, 2, width, height, codec, bins)
    return cx, cy


def quantisation_px(width: float, height: float, codec: str, bins: int = 224) -> tuple[float, float]:
    """The largest round-trip error in pixels (x, y): half a step of the codec's grid."""
    _check(codec, width, height, bins)
    if codec == "nfp":
        return 0.5e-4 * width, 0.5e-4 * height
    return 0.5 * width / bins, 0.5 * height / bins
