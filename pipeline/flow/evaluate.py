"""Score every flow method on the same held-out pairs in one run, and draw them side by side."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from pipeline.flow.data import WorldPairs
from pipeline.flow.estimators import Estimator
from pipeline.flow.metrics import FlowScore, endpoint_error
from pipeline.flow.viz import color_wheel, flow_to_rgb, label, write_png

EPE_RANGE = 3.0  # px shown as the hottest colour of the error maps (the outlier threshold)


def eval_indices(pairs: WorldPairs, max_pairs: int) -> np.ndarray:
    """All pairs, or `max_pairs` of them evenly spaced (deterministic)."""
    n = len(pairs)
    if not max_pairs or max_pairs >= n:
        return np.arange(n)
    return np.linspace(0, n - 1, max_pairs).round().astype(int)


def score_methods(estimators: dict[str, Estimator], held_out: tuple[np.ndarray, ...]
                  ) -> tuple[dict[str, dict[str, float | None]], dict[str, np.ndarray]]:
    """EPE, EPE on objects / background, outlier rate and frames/s of each method on the held-out pairs
    (WorldPairs.gather: frames1, frames2, flow, valid, objects)."""
    frames1, frames2, flow_gt, valid, objects = held_out
    results, flows = {}, {}
    for name, estimate in tqdm(estimators.items(), desc="flow eval", unit="method"):
        estimate(frames1[:1], frames2[:1])  # warm-up: first-call allocations do not count toward frames/s
        start = time.perf_counter()
        flow = estimate(frames1, frames2)
        seconds = time.perf_counter() - start
        score = FlowScore()
        score.add(flow, flow_gt, valid, objects)
        results[name] = {**score.result(), "fps": len(frames1) / seconds}
        flows[name] = flow
    return results, flows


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


def write_comparisons(plots_dir: Path, held_out: tuple[np.ndarray, ...], flows: dict[str, np.ndarray],
                      count: int = 3) -> list[Path]:
    """PNG figures of the `count` held-out pairs with the most object motion (the hardest to get right)."""
    frames1, _, flow_gt, valid, objects = held_out
    motion = [np.linalg.norm(f, axis=-1)[o].sum() for f, o in zip(flow_gt, objects, strict=True)]
    picks = np.argsort(-np.asarray(motion), kind="stable")[:count]
    figures = [comparison_figure(frames1[j], flow_gt[j], valid[j], {n: f[j] for n, f in flows.items()})
               for j in picks]
    return [write_png(plots_dir / f"compare_{rank}.png", fig) for rank, fig in enumerate(figures)]
