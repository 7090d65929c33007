"""Flow pictures: the colour wheel (hue = direction, brightness = speed) and arrow overlays."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipeline.io import atomic_path


def flow_to_rgb(flow: np.ndarray, max_magnitude: float | None = None) -> np.ndarray:
    """(H, W, 2) flow -> (H, W, 3) uint8; one max_magnitude for several flows puts them on one scale."""
    flow = np.nan_to_num(flow.astype(np.float32))
    mag, ang = cv2.cartToPolar(np.ascontiguousarray(flow[..., 0]), np.ascontiguousarray(flow[..., 1]))
    scale = float(max_magnitude) if max_magnitude else float(mag.max())
    hsv = np.empty((*flow.shape[:2], 3), np.uint8)
    hsv[..., 0] = (ang * (90.0 / np.pi)).astype(np.uint8) % 180  # OpenCV hue runs 0..179 for 0..2π
    hsv[..., 1] = 255
    hsv[..., 2] = np.clip(255.0 * mag / max(scale, 1e-6), 0, 255).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def color_wheel(size: int = 64) -> np.ndarray:
    """The legend: the colour of every flow vector up to the rim's magnitude."""
    r = (size - 1) / 2
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) - r
    wheel = flow_to_rgb(np.stack([x, y], -1), max_magnitude=r)
    wheel[np.hypot(x, y) > r] = 255
    return wheel


def draw_arrows(frame: np.ndarray, flow: np.ndarray, step: int = 8, upscale: int = 4,
                gain: float = 1.0, color: tuple[int, int, int] = (255, 40, 40)) -> np.ndarray:
    """Arrows of flow × gain on a grid of `step` px, drawn on the frame enlarged `upscale` times (RGB)."""
    canvas = cv2.resize(np.ascontiguousarray(frame), None, fx=upscale, fy=upscale,
                        interpolation=cv2.INTER_NEAREST)
    h, w = flow.shape[:2]
    for y in range(step // 2, h, step):
        for x in range(step // 2, w, step):
            dx, dy = flow[y, x] * gain
            p0 = (int(x * upscale + upscale // 2), int(y * upscale + upscale // 2))
            p1 = (int(round(p0[0] + dx * upscale)), int(round(p0[1] + dy * upscale)))
            if p0 != p1:
                cv2.arrowedLine(canvas, p0, p1, color, 1, cv2.LINE_AA, tipLength=0.3)
    return canvas


def label(image: np.ndarray, text: str, height: int = 14) -> np.ndarray:
    """The image with a white caption strip above it."""
    strip = np.full((height, image.shape[1], 3), 255, np.uint8)
    cv2.putText(strip, text, (2, height - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([strip, image], axis=0)


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an RGB uint8 image as PNG atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes())
    return path
