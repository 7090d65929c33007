"""Figures of every method's flow on held-out pairs, side by side with the ground truth and the EPE maps."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipeline.flow.metrics import endpoint_error
from pipeline.flow.pairs import FlowPairs
from pipeline.flow.viz import color_wheel, flow_to_rgb, label, write_png

EPE_RANGE = 3.0  # px shown as the hottest colour of the error maps


def _panel(image: np.ndarray, text: str, upscale: int) -> np.ndarray:
    big = cv2.resize(image, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_NEAREST)
    return label(big, text)


def comparison_figure(frame: np.ndarray, flow_gt: np.ndarray, valid: np.ndarray, flows: dict[str, np.ndarray],
                      upscale: int = 2) -> np.ndarray:
    """Row 1: frame, ground truth, each method (one colour scale); row 2: legend and EPE maps (0–3 px)."""
    scale = float(np.linalg.norm(flow_gt, axis=-1).max()) or 1.0
    h, w = frame.shape[:2]
    top = [_panel(frame, "frame x_t", upscale), _panel(flow_to_rgb(flow_gt, scale), "ground truth", upscale)]
    wheel = cv2.resize(color_wheel(min(h, w)), (w, h), interpolation=cv2.INTER_NEAREST)
    valid_rgb = np.where(valid[..., None], 255, 0).astype(np.uint8).repeat(3, -1)
    bottom = [_panel(wheel, f"wheel {scale:.1f}px", upscale), _panel(valid_rgb, "valid", upscale)]
    for name, flow in flows.items():
        epe = endpoint_error(flow, flow_gt)
        top.append(_panel(flow_to_rgb(flow, scale), name, upscale))
        level = np.clip(255 * epe / EPE_RANGE, 0, 255).astype(np.uint8)
        heat = cv2.applyColorMap(level, cv2.COLORMAP_INFERNO)
        bottom.append(_panel(cv2.cvtColor(heat, cv2.COLOR_BGR2RGB), f"EPE {epe[valid].mean():.2f}", upscale))
    return np.concatenate([np.concatenate(top, 1), np.concatenate(bottom, 1)], 0)


def write_comparisons(plots_dir: Path, name: str, held_out: FlowPairs, flows: dict[str, np.ndarray],
                      count: int = 2) -> list[Path]:
    """PNGs plots_dir/compare_<name>_<rank>.png of the `count` pairs with the most motion (the hardest)."""
    motion = [np.linalg.norm(f, axis=-1)[v].sum() for f, v in zip(held_out.flow, held_out.valid, strict=True)]
    picks = np.argsort(-np.asarray(motion), kind="stable")[:count]
    figures = [comparison_figure(held_out.frames1[j], held_out.flow[j], held_out.valid[j],
                                 {n: f[j] for n, f in flows.items()}) for j in picks]
    return [write_png(plots_dir / f"compare_{name}_{rank}.png", fig) for rank, fig in enumerate(figures)]
