"""Classical baselines in the same harness: OpenCV DIS presets and Farnebäck (docs/design.md §6 Flow)."""

from __future__ import annotations

import cv2
import numpy as np

DIS_PRESETS = {
    "dis_ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "dis_fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "dis_medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}
# OpenCV's documented example settings (samples/python/opt_flow.py); 3 levels still fit 64 px frames
FARNEBACK = {"pyr_scale": 0.5, "levels": 3, "winsize": 15, "iterations": 3, "poly_n": 5, "poly_sigma": 1.2,
             "flags": 0}
CLASSICAL = (*DIS_PRESETS, "farneback")


def _gray(frame: np.ndarray) -> np.ndarray:
    # DIS needs C-contiguous 8-bit grey images (docs/design.md §3)
    return np.ascontiguousarray(cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY))


class ClassicalFlow:
    """A callable (B, H, W, 3) uint8 × 2 -> (B, H, W, 2) float32 forward flow, one pair at a time."""

    def __init__(self, name: str) -> None:
        if name not in CLASSICAL:
            raise ValueError(f"unknown classical flow method '{name}'; choose one of {list(CLASSICAL)}")
        self.name = name
        self.dis = cv2.DISOpticalFlow_create(DIS_PRESETS[name]) if name in DIS_PRESETS else None

    def pair(self, frame1: np.ndarray, frame2: np.ndarray) -> np.ndarray:
        g1, g2 = _gray(frame1), _gray(frame2)
        if self.dis is not None:
            return self.dis.calc(g1, g2, None)
        return cv2.calcOpticalFlowFarneback(g1, g2, None, **FARNEBACK)

    def __call__(self, frames1: np.ndarray, frames2: np.ndarray) -> np.ndarray:
        return np.stack([self.pair(a, b) for a, b in zip(frames1, frames2, strict=True)]).astype(np.float32)
