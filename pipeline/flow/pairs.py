"""Frame pairs with exact ground-truth flow: the one format every flow benchmark and source is scored in."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.errors import ArtifactError


@dataclass
class FlowPairs:
    """N frame pairs of one benchmark split. The flow lives on the pixels of frames1 (forward flow)."""

    frames1: np.ndarray  # (N, H, W, 3) uint8 RGB
    frames2: np.ndarray  # (N, H, W, 3) uint8 RGB
    flow: np.ndarray     # (N, H, W, 2) float32, (dx, dy) in pixels
    valid: np.ndarray    # (N, H, W) bool: ground truth known and not occluded in frames2

    def __post_init__(self) -> None:
        n, h, w = self.frames1.shape[:3]
        expected = {"frames1": (n, h, w, 3), "frames2": (n, h, w, 3), "flow": (n, h, w, 2), "valid": (n, h, w)}
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise ArtifactError(f"flow pairs: {name} has shape {getattr(self, name).shape}, expected {shape}")

    def __len__(self) -> int:
        return len(self.frames1)

    def take(self, idx: np.ndarray) -> FlowPairs:
        return FlowPairs(self.frames1[idx], self.frames2[idx], self.flow[idx], self.valid[idx])

    @classmethod
    def stack(cls, pairs: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]) -> FlowPairs:
        """From (frame1, frame2, flow, valid) tuples of one size."""
        if not pairs:
            raise ArtifactError("flow pairs: no pairs to stack")
        f1, f2, fl, va = (np.stack(col) for col in zip(*pairs, strict=True))
        return cls(f1.astype(np.uint8), f2.astype(np.uint8), fl.astype(np.float32), va.astype(bool))
