"""The hand-crafted System 1 of LangToMo, "LTM-H" (thesis §6.5.5, after AVDC, Ko et al. 2023).

A pixel-motion field (optical flow, pixels) predicted for the current camera frame becomes MetaWorld Sawyer
actions: sample pixels of the tracked mask (the task object, or the robot's gripper as in §6.5.8), lift them
to 3D with the frame's metric depth, move them with the flow, fit the rigid motion whose reprojection explains
the moved pixels (RANSAC + least squares with an analytic Jacobian), carry a contact point along that motion,
and follow the resulting 3D subgoals with a proportional position controller.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field
from scipy.optimize import least_squares

from pipeline.config import Section
from pipeline.data.camera import pixel_to_world, world_to_pixel

SEG_OBJECT, SEG_GRIPPER = 1, 2  # the segmentation ids of pipeline.data.metaworld (not imported: it loads mujoco)
MIN_POINTS = 4  # a RANSAC sample: 8 pixel coordinates for the 6 degrees of freedom of a rigid motion
SAMPLE_NFEV = 15  # residual evaluations at most per RANSAC sample's fit (about as many Levenberg-Marquardt steps)


class HandcraftedConfig(Section):
    """LTM-H: flow → rigid motion of the tracked mask → 3D subgoals → position control (thesis §6.5.5)."""

    track: Literal["object", "controller"] = Field(
        "controller", description="controller: the gripper's mask (thesis §6.5.5 / §6.5.8, after Ko et al.), whose "
        "motion moves the hand directly; object: the task object's mask (AVDC's code, row ltm_h_object)")
    points: int = Field(128, ge=MIN_POINTS, description="mask pixels sampled (evenly, in raster order) per plan")
    # 16 samples: 33 ms a fit instead of 142 ms at 64 (a plan every 10 control steps of every LTM-H episode)
    ransac_iters: int = Field(16, ge=0, description="RANSAC samples of 4 points per fit")
    inlier_px: float = Field(1.0, gt=0, description="reprojection error (px) below which a point is an inlier")
    gain: float = Field(20.0, gt=0, description="p of the position controller: action = clip(p (target − hand))")
    grasp_rise: float = Field(0.1, ge=0, description="metres: grasp when the planned object path rises more than "
                              "this above its start (AVDC), else push")
    replan_still_steps: int = Field(15, ge=1, description="steps the hand stays still (< still_m) before a replan "
                                    "is asked for (AVDC)")
    max_replans: int = Field(5, ge=0, description="replans asked for at most per episode (AVDC)")
    still_m: float = Field(0.001, gt=0, description="metres: a hand that moved less than this in a step is still")
    reach_m: float = Field(0.01, gt=0, description="metres: a waypoint within this of the hand is reached")
    # the thesis leaves these open; the values follow AVDC's policy and MetaWorld's scripted experts
    approach_xy_m: float = Field(0.02, gt=0, description="metres: horizontal distance to the contact point "
                                 "under which the hand stops approaching from above and descends (AVDC)")
    approach_height: float = Field(0.1, ge=0, description="metres above the contact point the hand approaches "
                                   "at (MetaWorld's scripted policies use 0.1)")
    push_offset: float = Field(0.03, ge=0, description="metres behind the object (against its planned motion) "
                               "the hand starts pushing from (AVDC)")
    min_motion: float = Field(0.005, ge=0, description="metres: a planned object motion shorter than this has no "
                              "direction, and the hand approaches the object itself (AVDC)")
    close_steps: int = Field(10, ge=0, description="steps the hand waits at the grasp point closing the gripper")
    blocked_steps: int = Field(3, ge=1, description="steps still before the hand's current waypoint counts as "
                               "reached anyway (the hand is pressing on the object or the table)")
    hold_m: float = Field(0.06, gt=0, description="metres: at a replan, a hand within this of the object keeps "
                          "its grasp or push and moves with the object, else it approaches again")
    grip_m: float = Field(0.02, gt=0, description="metres: controller tracking closes the gripper when the hand "
                          "is within this of the object (obs[4:7])")


# --- geometry -------------------------------------------------------------------------------------------

def _motion(x: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of parameters x = [rotation vector about `centre`, translation of `centre`]."""
    import cv2  # here, not at the top: cv2 must load after diffusers (docs/design.md §3)

    R = cv2.Rodrigues(np.asarray(x[:3], np.float64))[0]  # 4× faster than scipy's Rotation in this inner loop
    return R, centre + x[3:] - R @ centre


def _reprojection_errors(x: np.ndarray, centre: np.ndarray, points: np.ndarray, pixels: np.ndarray,
                         K: np.ndarray, cam_to_world: np.ndarray) -> np.ndarray:
    R, t = _motion(x, centre)
    uv, z = world_to_pixel(points @ R.T + t, K, cam_to_world)
    return np.where(z > 0, np.linalg.norm(uv - pixels, axis=1), np.inf)


def reprojection_jacobian(x: np.ndarray, centre: np.ndarray, points: np.ndarray, K: np.ndarray,
                          cam_to_world: np.ndarray) -> np.ndarray:
    """(2N, 6) d(u_0, v_0, u_1, …)/dx of the reprojected moved points, x as in _motion: the chain rule through
    cv2.Rodrigues' own derivative (3×9, d vec(R) / d rotation vector), the camera frame and the pinhole."""
    import cv2

    R, dR = cv2.Rodrigues(np.asarray(x[:3], np.float64))
    local = points - centre
    pc = (local @ R.T + centre + x[3:] - cam_to_world[:3, 3]) @ cam_to_world[:3, :3]  # camera frame (N, 3)
    h = pc @ K.T
    uv = h[:, :2] / h[:, 2:3]
    duv_dpc = (K[None, :2, :] - uv[:, :, None] * K[None, 2:3, :]) / h[:, 2, None, None]  # (N, 2, 3)
    duv_dq = duv_dpc @ cam_to_world[:3, :3].T  # q the moved world point: pc = R_cw^T (q - t_cw)
    dq_dr = np.einsum("kij,nj->nik", dR.reshape(3, 3, 3), local)  # column k: dR/dr_k (p - centre)
    return np.concatenate([duv_dq @ dq_dr, duv_dq], axis=2).reshape(-1, 6)


def _least_squares(x0: np.ndarray, centre: np.ndarray, points: np.ndarray, pixels: np.ndarray,
                   K: np.ndarray, cam_to_world: np.ndarray, max_nfev: int | None = None) -> np.ndarray:
    def residuals(x: np.ndarray) -> np.ndarray:
        R, t = _motion(x, centre)
        return (world_to_pixel(points @ R.T + t, K, cam_to_world)[0] - pixels).ravel()

    jac = lambda x: reprojection_jacobian(x, centre, points, K, cam_to_world)  # noqa: E731
    return least_squares(residuals, x0, jac=jac, method="lm", max_nfev=max_nfev).x


def fit_rigid_transform(points: np.ndarray, pixels: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray,
                        iters: int = 64, inlier_px: float = 1.0, seed: int = 0
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R 3×3, t (3,), inliers (N,) bool) with world_to_pixel(points @ R.T + t) ≈ pixels (AVDC's rigid fit).

    RANSAC over `iters` random 4-point samples, each fitted by least squares on its reprojection error, keeps
    the motion with the most points within `inlier_px`; a final least-squares fit on those inliers gives the
    result, and its own inliers are returned. Deterministic for a given seed.
    """
    points, pixels = np.asarray(points, np.float64), np.asarray(pixels, np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or pixels.shape != (len(points), 2):
        raise ValueError(f"fit_rigid_transform: points {points.shape} and pixels {pixels.shape} must be (N, 3) and "
                         f"(N, 2)")
    if len(points) < MIN_POINTS:
        raise ValueError(f"fit_rigid_transform: {len(points)} points given, a rigid motion needs at least "
                         f"{MIN_POINTS}; sample more pixels of the mask")
    if not (np.isfinite(points).all() and np.isfinite(pixels).all()):
        raise ValueError("fit_rigid_transform: points or pixels are not finite; drop pixels without valid depth")
    centre = points.mean(0)  # rotate about the points' centre: rotation and translation decouple
    errors = lambda x: _reprojection_errors(x, centre, points, pixels, K, cam_to_world)  # noqa: E731
    best_x, best_key = np.zeros(6), (-1, 0.0)
    rng = np.random.default_rng(seed)
    for _ in range(iters if len(points) > MIN_POINTS else 0):
        sample = rng.choice(len(points), MIN_POINTS, replace=False)
        # a sample's fit stops early: a degenerate sample (nearly collinear pixels) would iterate long for nothing
        x = _least_squares(np.zeros(6), centre, points[sample], pixels[sample], K, cam_to_world, SAMPLE_NFEV)
        err = errors(x)
        inl = err < inlier_px
        key = (int(inl.sum()), -float(err[inl].sum()))  # most inliers, then the smallest error on them
        if key > best_key:
            best_x, best_key = x, key
    inliers = errors(best_x) < inlier_px
    if inliers.sum() < MIN_POINTS:  # no sample found a consensus: fit all points
        inliers = np.ones(len(points), bool)
    x = _least_squares(best_x, centre, points[inliers], pixels[inliers], K, cam_to_world)
    R, t = _motion(x, centre)
    return R, t, errors(x) < inlier_px


def track_pixels(pixels: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) as (u, v) moved by flow (H, W, 2) [du, dv], sampled bilinearly (clamped at the border)."""
    pixels, flow = np.asarray(pixels, np.float64), np.asarray(flow, np.float64)
    if flow.ndim != 3 or flow.shape[2] != 2 or pixels.ndim != 2 or pixels.shape[1] != 2:
        raise ValueError(f"track_pixels: pixels {pixels.shape} and flow {flow.shape} must be (N, 2) and (H, W, 2)")
    h, w = flow.shape[:2]
    u, v = np.clip(pixels[:, 0], 0, w - 1), np.clip(pixels[:, 1], 0, h - 1)
    u0 = np.minimum(np.floor(u), max(w - 2, 0)).astype(np.int64)
    v0 = np.minimum(np.floor(v), max(h - 2, 0)).astype(np.int64)
    u1, v1 = np.minimum(u0 + 1, w - 1), np.minimum(v0 + 1, h - 1)
    fu, fv = (u - u0)[:, None], (v - v0)[:, None]
    d = (flow[v0, u0] * (1 - fu) * (1 - fv) + flow[v0, u1] * fu * (1 - fv)
         + flow[v1, u0] * (1 - fu) * fv + flow[v1, u1] * fu * fv)
    return pixels + d


def sample_mask(mask: np.ndarray, n: int) -> np.ndarray:
    """Up to n pixels (u, v) of a boolean mask, evenly spaced in raster order (float64, (M, 2))."""
    v, u = np.nonzero(mask)
    if len(u) > n:
        keep = np.unique(np.linspace(0, len(u) - 1, n).round().astype(np.int64))
        u, v = u[keep], v[keep]
    return np.stack([u, v], 1).astype(np.float64)


# --- the policy -------------------------------------------------------------------------------------------

class HandcraftedSystem1:
    """LTM-H: `plan` on each new flow of the current frame, `act` every control step.

    Modes: grasp (approach above the object, descend, close, carry it), push (approach behind the object
    against its planned motion, gripper open, move along), follow (controller tracking: the hand goes where
    the gripper's flow says). Phases of grasp and push: approach → descend → (close) → carry.
    """

    def __init__(self, cfg: HandcraftedConfig, seed: int = 0) -> None:
        self.cfg, self.seed = cfg, seed
        self.reset()

    def reset(self) -> None:
        self.mode: Literal["grasp", "push", "follow"] | None = None  # None until a plan saw the mask
        self.phase: Literal["approach", "descend", "close", "carry"] = "carry"
        self.contact = np.zeros(3)  # where the hand engages the object (grasp point, or behind it for push)
        self.subgoals: list[np.ndarray] = []  # the latest plan's hand target(s) of the carry phase
        self.path: list[np.ndarray] = []  # the object's observed and planned positions over all plans
        self.plans = self.replans = 0
        self.still = self.closing = 0
        self.last_hand: np.ndarray | None = None

    # planning -------------------------------------------------------------------------------------------

    def plan(self, flow: np.ndarray, depth: np.ndarray, seg: np.ndarray, K: np.ndarray,
             cam_to_world: np.ndarray, obs: np.ndarray) -> None:
        """New subgoals from flow (H, W, 2) px of this frame to k steps later, its depth (H, W) m and seg (H, W)."""
        cfg = self.cfg
        flow, depth, seg = np.asarray(flow), np.asarray(depth), np.asarray(seg)
        if flow.shape != (*depth.shape, 2) or seg.shape != depth.shape:
            raise ValueError(f"HandcraftedSystem1.plan: flow {flow.shape}, depth {depth.shape} and seg {seg.shape} "
                             f"must be (H, W, 2), (H, W) and (H, W) of the same frame")
        if self.still >= cfg.replan_still_steps:
            self.replans += 1  # this plan answers needs_replan()
        self.still = 0
        uv = sample_mask(seg == (SEG_OBJECT if cfg.track == "object" else SEG_GRIPPER), cfg.points)
        if len(uv) < MIN_POINTS:
            return  # the mask is not visible: keep the previous plan
        ij = uv.astype(np.int64)
        points = pixel_to_world(uv, depth[ij[:, 1], ij[:, 0]], K, cam_to_world)
        R, t, inliers = fit_rigid_transform(points, track_pixels(uv, flow), K, cam_to_world, cfg.ransac_iters,
                                            cfg.inlier_px, seed=self.seed + self.plans)
        self.plans += 1
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            return  # a forecast no rigid motion explains: keep the previous plan
        hand = np.asarray(obs[:3], np.float64)
        if cfg.track == "controller":  # §6.5.8: the gripper's own motion says where the hand goes
            self.mode, self.phase, self.subgoals = "follow", "carry", [R @ hand + t]
            return
        centre = points[inliers].mean(0) if inliers.any() else points.mean(0)  # no inlier left after the refit
        goal = R @ centre + t
        self.path += [centre, goal]  # chained over plans: grasp vs push looks at the whole planned path
        rise = max(p[2] for p in self.path) - self.path[0][2]
        mode = "grasp" if rise > cfg.grasp_rise else "push"  # AVDC: lifting the object needs a grasp
        if mode == self.mode and self.phase != "approach" and np.linalg.norm(hand - centre) < cfg.hold_m:
            if self.phase == "descend":  # AVDC: a hand that came down onto the object engages it where it is
                self.contact = hand.copy()
                self._advance("close" if mode == "grasp" else "carry")
            self.subgoals = [R @ hand + t]  # holding or pushing it: the hand moves with the object
            return
        motion = goal - centre
        if mode == "push" and np.linalg.norm(motion) > cfg.min_motion:
            self.contact = centre - cfg.push_offset * motion / np.linalg.norm(motion)  # AVDC: push from behind
        else:
            self.contact = centre
        self.mode, self.phase, self.closing = mode, "approach", 0
        self.subgoals = [R @ self.contact + t]

    def needs_replan(self) -> bool:
        """The hand has been still for replan_still_steps steps and replans are left (AVDC)."""
        return self.still >= self.cfg.replan_still_steps and self.replans < self.cfg.max_replans

    # control --------------------------------------------------------------------------------------------

    def act(self, obs: np.ndarray) -> np.ndarray:
        """One control step: (4,) float32 in [-1, 1], hand xyz delta and gripper effort (+1 closes)."""
        hand = np.asarray(obs[:3], np.float64)
        moved = self.last_hand is None or np.linalg.norm(hand - self.last_hand) >= self.cfg.still_m
        self.still = 0 if moved else self.still + 1
        self.last_hand = hand.copy()
        if self.mode is None:  # nothing planned yet: hold still with the gripper open
            return np.array([0, 0, 0, -1], np.float32)
        delta = np.clip((self._target(hand) - hand) * self.cfg.gain, -1, 1)
        return np.append(delta, self._effort(hand, obs)).astype(np.float32)

    def _reached(self, hand: np.ndarray, waypoint: np.ndarray) -> bool:
        return bool(np.linalg.norm(hand - waypoint) < self.cfg.reach_m or self.still >= self.cfg.blocked_steps)

    def _advance(self, phase: Literal["approach", "descend", "close", "carry"]) -> None:
        self.phase, self.still = phase, 0

    def _target(self, hand: np.ndarray) -> np.ndarray:
        """The current waypoint, after advancing past the reached ones (AVDC's _desired_pos, §6.5.5)."""
        cfg, contact = self.cfg, self.contact
        if self.phase == "approach":  # AVDC: above the contact point first, unless already over it
            above = contact + np.array([0.0, 0.0, cfg.approach_height])
            if np.linalg.norm(hand[:2] - contact[:2]) > cfg.approach_xy_m and not self._reached(hand, above):
                return above
            self._advance("descend")
        if self.phase == "descend":
            if not self._reached(hand, contact):
                return contact
            self._advance("close" if self.mode == "grasp" else "carry")
        if self.phase == "close":  # stay at the grasp point while the fingers close
            self.closing += 1
            if self.closing <= cfg.close_steps:
                return contact
            self._advance("carry")
        return self.subgoals[-1]  # carry: the latest plan's subgoal, held once reached

    def _effort(self, hand: np.ndarray, obs: np.ndarray) -> float:
        if self.mode == "follow":  # controller tracking: close when the hand is at the object
            return 1.0 if np.linalg.norm(hand - np.asarray(obs[4:7], np.float64)) < self.cfg.grip_m else -1.0
        return 1.0 if self.mode == "grasp" and self.phase in ("close", "carry") else -1.0
