"""Flow accuracy on held-out pairs: EPE over valid pixels, over moving and static ones, and the outlier rate; each
pair's own EPE, pooled over pairs one of two named ways (POOLINGS)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

MOVING_PX = 0.5  # a pixel is moving when |f_gt| > 0.5 px: half a pixel, visible at these frame sizes
OUTLIER_PX, OUTLIER_REL = 1.0, 0.05  # outlier: EPE > 1 px and > 5 % of |f_gt| (KITTI's Fl rule at 1 px, §6 Flow)

Pooling = Literal["pair_mean", "pixel_weighted"]
# pair_mean: the mean of per-pair values, a pair an item (KITTI's EPE); pixel_weighted: every valid pixel of every
# pair counts once (MPI-Sintel's). The reports name the one they print with these words.
POOLINGS: dict[str, str] = {"pair_mean": "mean over pairs", "pixel_weighted": "pixel-weighted"}


def endpoint_error(flow: np.ndarray, flow_gt: np.ndarray) -> np.ndarray:
    """‖f − f_gt‖₂ per pixel; flows (..., 2) -> (...)."""
    return np.linalg.norm(flow.astype(np.float64) - flow_gt.astype(np.float64), axis=-1)


def outliers(epe: np.ndarray, flow_gt: np.ndarray) -> np.ndarray:
    return (epe > OUTLIER_PX) & (epe > OUTLIER_REL * np.linalg.norm(flow_gt.astype(np.float64), axis=-1))


def moving(flow_gt: np.ndarray) -> np.ndarray:
    return np.linalg.norm(flow_gt.astype(np.float64), axis=-1) > MOVING_PX


def _pairs(x: np.ndarray) -> np.ndarray:
    """(..., H, W) -> (pairs, H, W): the leading dimensions are pairs."""
    return x.reshape(-1, *x.shape[-2:])


def _pair_means(epe: np.ndarray, valid: np.ndarray, mov: np.ndarray) -> dict[str, np.ndarray]:
    def means(masks: np.ndarray) -> np.ndarray:
        return np.array([float(e[m].mean()) if m.any() else np.nan for e, m in zip(_pairs(epe), masks, strict=True)])

    return {"epe": means(_pairs(valid)), "epe_moving": means(_pairs(mov))}


def pair_epe(flow: np.ndarray, flow_gt: np.ndarray, valid: np.ndarray) -> dict[str, np.ndarray]:
    """Each pair's EPE: `epe` its mean over its valid pixels, `epe_moving` over its moving ones (|f_gt| > MOVING_PX);
    NaN where a pair has none. flow, flow_gt: (..., H, W, 2); valid (..., H, W) -> (pairs,) float64 each."""
    valid = valid.astype(bool)
    return _pair_means(endpoint_error(flow, flow_gt), valid, moving(flow_gt) & valid)


def pair_mean(values: Iterable[float]) -> float | None:
    """The "pair_mean" pooling: the mean of per-pair values over the pairs that have one (NaN: a pair without such
    pixels, left out); None when no pair has one."""
    kept = [v for v in values if not np.isnan(v)]
    return float(np.mean(kept)) if kept else None


@dataclass
class FlowScore:
    """Running EPE of flow pairs, read by `result(pooling)`: "pixel_weighted" (sums over every valid pixel of every
    pair: not a mean of means) or "pair_mean" (over `pairs`, each pair's own EPE from pair_epe)."""

    epe_sum: float = 0.0
    count: int = 0
    moving_sum: float = 0.0
    moving_count: int = 0
    outlier_count: int = 0
    pairs: dict[str, list[float]] = field(default_factory=lambda: {"epe": [], "epe_moving": []})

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
        for key, values in _pair_means(epe, valid, mov).items():
            self.pairs[key] += values.tolist()

    def result(self, pooling: Pooling = "pixel_weighted") -> dict[str, float | None]:
        """pixel_weighted: epe, epe_moving, epe_static, outliers (share of valid pixels) and moving_share;
        pair_mean: epe and epe_moving."""
        if pooling == "pair_mean":
            return {key: pair_mean(values) for key, values in self.pairs.items()}
        if pooling != "pixel_weighted":
            raise ValueError(f"unknown EPE pooling {pooling!r}; use one of {', '.join(POOLINGS)}")
        static = self.count - self.moving_count
        return {
            "epe": self.epe_sum / self.count if self.count else None,
            "epe_moving": self.moving_sum / self.moving_count if self.moving_count else None,
            "epe_static": (self.epe_sum - self.moving_sum) / static if static else None,
            "outliers": self.outlier_count / self.count if self.count else None,
            "moving_share": self.moving_count / self.count if self.count else None,
        }
