"""Flow accuracy on held-out pairs: EPE over valid pixels, over moving and static ones, and the outlier rate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MOVING_PX = 0.5  # a pixel is moving when |f_gt| > 0.5 px: half a pixel, visible at these frame sizes
OUTLIER_PX, OUTLIER_REL = 1.0, 0.05  # outlier: EPE > 1 px and > 5 % of |f_gt| (KITTI's Fl rule at 1 px, §6 Flow)


def endpoint_error(flow: np.ndarray, flow_gt: np.ndarray) -> np.ndarray:
    """‖f − f_gt‖₂ per pixel; flows (..., 2) -> (...)."""
    return np.linalg.norm(flow.astype(np.float64) - flow_gt.astype(np.float64), axis=-1)


def outliers(epe: np.ndarray, flow_gt: np.ndarray) -> np.ndarray:
    return (epe > OUTLIER_PX) & (epe > OUTLIER_REL * np.linalg.norm(flow_gt.astype(np.float64), axis=-1))


def moving(flow_gt: np.ndarray) -> np.ndarray:
    return np.linalg.norm(flow_gt.astype(np.float64), axis=-1) > MOVING_PX


@dataclass
class FlowScore:
    """Pixel-weighted running sums: every valid pixel of every pair counts once (not a mean of means)."""

    epe_sum: float = 0.0
    count: int = 0
    moving_sum: float = 0.0
    moving_count: int = 0
    outlier_count: int = 0

    def add(self, flow: np.ndarray, flow_gt: np.ndarray, valid: np.ndarray) -> None:
        """flow, flow_gt: (..., H, W, 2); valid: pixels with known, non-occluded ground truth."""
        valid = valid.astype(bool)
        mov = moving(flow_gt) & valid
        epe = endpoint_error(flow, flow_gt)
        self.epe_sum += float(epe[valid].sum())
        self.count += int(valid.sum())
        self.moving_sum += float(epe[mov].sum())
        self.moving_count += int(mov.sum())
        self.outlier_count += int(outliers(epe, flow_gt)[valid].sum())

    def result(self) -> dict[str, float | None]:
        static = self.count - self.moving_count
        return {
            "epe": self.epe_sum / self.count if self.count else None,
            "epe_moving": self.moving_sum / self.moving_count if self.moving_count else None,
            "epe_static": (self.epe_sum - self.moving_sum) / static if static else None,
            "outliers": self.outlier_count / self.count if self.count else None,
            "moving_share": self.moving_count / self.count if self.count else None,
        }
