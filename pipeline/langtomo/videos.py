"""Rollout videos with the motion System 1 follows drawn as arrows on the frames (reports/plots/metaworld/)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

SCALE = 4   # 64² frames drawn at 256²
GRID = 8    # one arrow per 8 × 8 frame pixels
GAIN = 2.0  # arrows drawn 2× their length: k-step motion in MetaWorld is a few pixels
STRIDE = 2  # every 2nd control step, played at 10 frames/s: about 0.5 MB for a 500-step episode


def draw_flow(frame: np.ndarray, flow: np.ndarray | None) -> np.ndarray:
    """The frame enlarged SCALE× (BGR) with an arrow from each grid point along its flow vector."""
    img = cv2.resize(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), None, fx=SCALE, fy=SCALE,
                     interpolation=cv2.INTER_NEAREST)
    if flow is None:
        return img
    h, w = flow.shape[:2]
    for v in range(GRID // 2, h, GRID):
        for u in range(GRID // 2, w, GRID):
            du, dv = flow[v, u]
            if du * du + dv * dv < 0.04:  # under 0.2 px: no arrow
                continue
            p = (int(u * SCALE), int(v * SCALE))
            q = (int((u + GAIN * du) * SCALE), int((v + GAIN * dv) * SCALE))
            cv2.arrowedLine(img, p, q, (0, 255, 255), 1, cv2.LINE_AA, tipLength=0.3)
    return img


def write_rollout_video(path: Path, frames: list[np.ndarray], flows: list[np.ndarray | None], success: bool,
                        stride: int = STRIDE) -> None:
    """An mp4 of every stride-th step of the episode at 10 frames/s; the last frame says whether it succeeded."""
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[0] * SCALE, frames[0].shape[1] * SCALE
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10, (w, h))
    keep = [*range(0, len(frames) - 1, stride), len(frames) - 1]
    for i in keep:
        img = draw_flow(frames[i], flows[i])
        if i == len(frames) - 1:
            cv2.putText(img, "success" if success else "failure", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                        (0, 255, 0) if success else (0, 0, 255), 2)
        writer.write(img)
    writer.release()
