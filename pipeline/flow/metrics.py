"""Flow accuracy on held-out videos: EPE over valid pixels, outlier rate, object/background split."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OUTLIER_PX, OUTLIER_REL = 3.0, 0.05  # outlier: EPE > 3 px and > 5 % of |f_gt| (KITTI Fl-all, §6 Flow)


def endpoint_error(flow: np.ndarray, flow_gt: np.ndarray) -> np.ndarray:
    """‖f − f_gt‖₂ per pixel; flows (..., 2) -> (...)."""
    return np.linalg.norm(flow.astype(np.float64) - flow_gt.astype(np.float64), axis=-1)


def outliers(epe: np.ndarray, flow_gt: np.ndarray) -> np.ndarray:
    return (epe > OUTLIER_PX) & (epe > OUTLIER_REL * np.linalg.norm(flow_gt.astype(np.float64), axis=-1))


@dataclass
class FlowScore:
    """Pixel-weighted running sums: every valid pixel of every pair counts once (not a mean of means)."""

    epe_sum: float = 0.0
    count: int = 0
    obj_sum: float = 0.0
    obj_count: int = 0
    outlier_count: int = 0

    def add(self, flow: np.ndarray, flow_gt: np.ndarray, valid: np.ndarray, objects: np.ndarray) -> None:
        """flow, flow_gt: (..., H, W, 2); valid: non-occluded pixels; objects: pixels of a moving object."""
        valid, objects = valid.astype(bool), objects.astype(bool) & valid.astype(bool)
        epe = endpoint_error(flow, flow_gt)
        self.epe_sum += float(epe[valid].sum())
        self.count += int(valid.sum())
        self.obj_sum += float(epe[objects].sum())
        self.obj_count += int(objects.sum())
        self.outlier_count += int(outliers(epe, flow_gt)[valid].sum())

    def result(self) -> dict[str, float | None]:
        bg_count = self.count - self.obj_count
        return {
            "epe": self.epe_sum / self.count if self.count else None,
            "epe_objects": self.obj_sum / self.obj_count if self.obj_count else None,
            "epe_background": (self.epe_sum - self.obj_sum) / bg_count if bg_count else None,
            "outliers": self.outlier_count / self.count if self.count else None,
        }
