"""Exact flow of rendered MetaWorld frames from the simulator's own geometry (docs/design.md §6 Flow).

For frames t and t + k: back-project every pixel of t with its depth and the camera matrix, attach it to
the geom it shows (the geom-id segmentation), move it with that geom's pose change from t to t + k,
project it with the camera at t + k. A pixel is occluded when its projected depth disagrees with the
depth rendered at t + k around the point it lands on. Pixels that show no geom (the far plane) are
static world points.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.data.camera import pixel_to_world, world_to_pixel
from pipeline.errors import ArtifactError
from pipeline.io import load_npy

DEPTH_TOL_M, DEPTH_TOL_REL = 0.01, 0.01  # visible if |z' − depth_{t+k}| ≤ 1 cm + 1 % of z' at a neighbour


def move_points(points: np.ndarray, geom: np.ndarray, poses1: np.ndarray, poses2: np.ndarray) -> np.ndarray:
    """World points (N, 3) on geoms `geom` (N,), −1 for none, carried from poses1 to poses2 (ngeom, 3, 4)."""
    moved = points.copy()
    changed = np.any(poses1 != poses2, axis=(1, 2))  # unchanged geoms keep their points bit for bit
    on = (geom >= 0) & changed[np.clip(geom, 0, None)]
    g = geom[on].astype(np.int64)
    R1, t1, R2, t2 = poses1[g, :, :3], poses1[g, :, 3], poses2[g, :, :3], poses2[g, :, 3]
    local = np.einsum("nji,nj->ni", R1, points[on] - t1)  # R1ᵀ (X − t1): the point in the geom's frame
    moved[on] = np.einsum("nij,nj->ni", R2, local) + t2
    return moved


def visible(uv: np.ndarray, z: np.ndarray, depth2: np.ndarray) -> np.ndarray:
    """(N,) bool: inside frame t + k, in front of the camera, and at the depth rendered next to (u, v)."""
    h, w = depth2.shape
    u, v = uv[:, 0], uv[:, 1]
    inside = (z > 0) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    tol = DEPTH_TOL_M + DEPTH_TOL_REL * np.abs(z)
    ok = np.zeros(len(z), bool)
    uf, vf = np.clip(np.floor(u), 0, w - 1).astype(int), np.clip(np.floor(v), 0, h - 1).astype(int)
    for du in (0, 1):  # the 4 pixels around the sub-pixel landing point: depth varies within a pixel
        for dv in (0, 1):
            uu, vv = np.clip(uf + du, 0, w - 1), np.clip(vf + dv, 0, h - 1)
            ok |= np.abs(depth2[vv, uu] - z) <= tol
    return inside & ok


def exact_flow(depth1: np.ndarray, geom1: np.ndarray, poses1: np.ndarray, cam1: np.ndarray,
               depth2: np.ndarray, poses2: np.ndarray, cam2: np.ndarray, K: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Flow (H, W, 2) float32 from frame 1 to frame 2 on frame 1's pixels, and valid (H, W) bool.

    depth: (H, W) metres along the optical axis; geom1: (H, W) geom ids, −1 for none; poses: (ngeom, 3, 4)
    [R | t] of each geom; cam: 4×4 cam_to_world of each frame; K: the 3×3 intrinsics of both.
    Occluded pixels keep their geometric flow (where the point went) but are not valid.
    """
    h, w = depth1.shape
    v, u = np.mgrid[0:h, 0:w]
    uv = np.stack([u.ravel(), v.ravel()], 1).astype(np.float64)
    points = pixel_to_world(uv, depth1.ravel(), K, cam1)
    moved = move_points(points, geom1.ravel(), poses1, poses2)
    uv2, z2 = world_to_pixel(moved, K, cam2)
    still = world_to_pixel(points, K, cam2)[0]  # where the points would be, had nothing moved
    # (object motion seen by camera 2) + (camera motion): each term exactly 0 when nothing moved
    flow = ((uv2 - still) + (still - world_to_pixel(points, K, cam1)[0])).reshape(h, w, 2).astype(np.float32)
    return flow, visible(uv2, z2, depth2).reshape(h, w)


@dataclass
class EpisodeGeometry:
    """What exact flow needs of one demo episode (data/demos/episodes/<id>/)."""

    depth: np.ndarray   # (N, H, W) float32
    geom: np.ndarray    # (N, H, W) int16
    poses: np.ndarray   # (N, ngeom, 3, 4) float64
    cams: np.ndarray    # (N, 4, 4) float64
    K: np.ndarray       # (3, 3)

    @classmethod
    def load(cls, folder: str | Path) -> EpisodeGeometry:
        folder = Path(folder)
        depth = load_npy(folder / "depth.npy", np.float32, 3)
        geom = load_npy(folder / "geom.npy", np.int16, 3)
        poses = load_npy(folder / "poses.npy", np.float64, 4)
        cams = load_npy(folder / "cameras.npy", np.float64, 3)
        K = np.asarray(json.loads((folder / "camera.json").read_text())["K"], np.float64)
        n = len(depth)
        if geom.shape != depth.shape or len(poses) != n or cams.shape != (n, 4, 4) or poses.shape[2:] != (3, 4):
            raise ArtifactError(f"{folder}: depth {depth.shape}, geom {geom.shape}, poses {poses.shape} and "
                                f"cameras {cams.shape} disagree; rerun the demos stage")
        return cls(depth, geom, poses, cams, K)

    def __len__(self) -> int:
        return len(self.depth)

    def flow(self, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Exact flow and valid mask from frame i to frame j (either direction)."""
        return exact_flow(self.depth[i], self.geom[i], self.poses[i], self.cams[i],
                          self.depth[j], self.poses[j], self.cams[j], self.K)
