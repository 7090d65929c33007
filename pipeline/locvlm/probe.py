"""What the LM could read: a linear (ridge) probe from an arm's visual tokens to each object's box, fitted on
training frames, its strength chosen on val frames and scored once on test, beside the mean training box (the
trivial predictor). If the probe cannot beat the mean box, the tokens do not carry the position and no change to
the LM can make LocPred localise."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from pipeline.boxes.detect import box_iou, box_ious

LAMBDAS = (1e-3, 1e-2, 1e-1, 1.0, 10.0)  # ridge strength × the mean squared norm of the centred features
SPLITS = ("train", "val", "test")


def ridge_fit(x: np.ndarray, y: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Ridge regression y ≈ x W + b in its dual form (fewer samples than features): W = Xcᵀ (Xc Xcᵀ + α I)⁻¹ Yc on
    centred data, α = lam × mean(diag Xc Xcᵀ) so that lam does not depend on the features' scale."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    mx, my = x.mean(0), y.mean(0)
    xc, yc = x - mx, y - my
    gram = xc @ xc.T
    alpha = lam * max(float(np.mean(np.diag(gram))), 1e-12)
    w = xc.T @ np.linalg.solve(gram + alpha * np.eye(len(x)), yc)
    return w, my - mx @ w


def as_box(y: np.ndarray) -> list[float]:
    """A predicted (x1, y1, x2, y2) in [0, 1], clipped and with its corners ordered."""
    y = np.clip(y, 0.0, 1.0)
    return [float(v) for v in (min(y[0], y[2]), min(y[1], y[3]), max(y[0], y[2]), max(y[1], y[3]))]


def best_constant_box(boxes: np.ndarray, candidates: int = 129, rounds: int = 8) -> list[float]:
    """The one box of highest mean IoU with `boxes` (n, 4) (x1, y1, x2, y2): the strongest trivial LocPred answer,
    stronger than the mean box, whose averaged corners give a box of the mean size where IoU favours a larger one.
    Coordinate ascent from the mean box, each corner over the data's corner values on its axis (at most
    `candidates` of them, evenly spaced in rank: a grid, not the exact optimum), until a round changes nothing."""
    boxes = np.asarray(boxes, np.float64)
    box = boxes.mean(0)
    grids = []
    for axis in (0, 1):
        values = np.unique(boxes[:, [axis, axis + 2]])
        grids.append(values if len(values) <= candidates else
                     np.unique(np.quantile(values, np.linspace(0, 1, candidates), method="nearest")))
    best = float(box_ious(box[None], boxes).mean())
    for _ in range(rounds):
        moved = False
        for k in range(4):  # every value of corner k at once, the others held; the first best one if it gains
            trial = np.tile(box, (len(grids[k % 2]), 1))
            trial[:, k] = grids[k % 2]
            trial = trial[(trial[:, 2] > trial[:, 0]) & (trial[:, 3] > trial[:, 1])]
            if not len(trial):
                continue
            scores = box_ious(trial, boxes).mean(1)
            if scores.max() > best:
                box, best, moved = trial[int(scores.argmax())], float(scores.max()), True
        if not moved:
            break
    return [float(v) for v in box]


def box_probe(features: dict[str, np.ndarray], categories: dict[str, Sequence[str]], boxes: dict[str, np.ndarray],
              lambdas: Sequence[float] = LAMBDAS) -> dict[str, Any]:
    """Per split s: features[s] (n_s, d) of each object's frame, categories[s] its label, boxes[s] (n_s, 4) in
    [0, 1]. One ridge per category (the frame's tokens -> that category's box) fitted on train; lam chosen by the
    mean val IoU, then test scored once. A category with fewer than 2 training objects is answered with the mean
    training box. Returns the IoUs of each split at the chosen lam and the mean training box's test IoU."""
    mean_box = boxes["train"].mean(0)

    def predict(lam: float, split: str) -> np.ndarray:
        out = np.tile(mean_box, (len(boxes[split]), 1))
        for c in sorted(set(categories[split])):
            fit_rows = [i for i, k in enumerate(categories["train"]) if k == c]
            rows = [i for i, k in enumerate(categories[split]) if k == c]
            if len(fit_rows) >= 2:
                w, b = ridge_fit(features["train"][fit_rows], boxes["train"][fit_rows], lam)
                out[rows] = features[split][rows] @ w + b
        return out

    def ious(pred: np.ndarray, split: str) -> list[float]:
        return [box_iou(as_box(p), t.tolist()) for p, t in zip(pred, boxes[split], strict=True)]

    val = {lam: float(np.mean(ious(predict(lam, "val"), "val"))) for lam in lambdas} if len(boxes["val"]) else {}
    lam = max(val, key=val.__getitem__) if val else float(np.median(lambdas))  # ties: the smallest lam
    test = ious(predict(lam, "test"), "test")
    prior = [box_iou(mean_box.tolist(), t.tolist()) for t in boxes["test"]]
    return {"items": {s: len(boxes[s]) for s in SPLITS}, "lambda": lam, "val_iou_by_lambda": val,
            "train_iou": float(np.mean(ious(predict(lam, "train"), "train"))), "val_iou": val.get(lam),
            "test_iou": float(np.mean(test)) if test else None,
            "mean_box_test_iou": float(np.mean(prior)) if prior else None,
            "test_iou_over_mean_box": np.subtract(test, prior).tolist()}


@torch.no_grad()
def token_features(model: Any, frames: torch.Tensor, batch: int = 32) -> np.ndarray:
    """(B, 3, H, W) frames -> (B, N · d) float32: the visual tokens the LM reads (after the adapter), flattened in
    the tower's raster order."""
    model.eval()
    out = [model.visual_tokens(frames[i:i + batch]).flatten(1).float().numpy() for i in range(0, len(frames), batch)]
    return np.concatenate(out)
