"""Pinhole projection between world points and pixels of the flipped MetaWorld frames (numpy only).

The camera convention is that of `pipeline.data.metaworld.camera_frame`: pixel centres at integers,
a camera point (x, y, z) with depth z > 0 projects to (K @ p)[:2] / z.
"""

from __future__ import annotations

import numpy as np


def world_to_pixel(points: np.ndarray, K: np.ndarray,
                   cam_to_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) -> flipped-frame pixels (N, 2) as (u, v) and their depths (N,)."""
    R, t = cam_to_world[:3, :3], cam_to_world[:3, 3]
    p = (np.asarray(points, np.float64) - t) @ R  # = R.T @ (X - t) for each row
    uv = (p @ K.T)[:, :2] / p[:, 2:3]
    return uv, p[:, 2]


def pixel_to_world(uv: np.ndarray, depth: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray) -> np.ndarray:
    """Flipped-frame pixels (N, 2) with depths (N,) -> world points (N, 3): the inverse of world_to_pixel."""
    uv1 = np.concatenate([np.asarray(uv, np.float64), np.ones((len(uv), 1))], axis=1)
    p = (uv1 @ np.linalg.inv(K).T) * np.asarray(depth, np.float64)[:, None]
    return p @ cam_to_world[:3, :3].T + cam_to_world[:3, 3]
