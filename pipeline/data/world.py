"""The procedural shapes world (docs/design.md §5): textured shapes on a static textured background, one
motion program per video (its action label), and exact ground truth read from the generator's own state.

Coordinates: pixel (x, y) covers [x, x+1) × [y, y+1) and is sampled at its centre (x + 0.5, y + 0.5).
Each object is a unit shape v mapped to the image by the similarity p = c_t + s_t·r·R(θ_t)·v, and is
rendered by inverse-mapping pixel centres, so its forward flow is exactly T_{t+1}(T_t^{-1}(p)) − p.
"""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from pipeline.data.world_params import WorldConfig
from pipeline.data.world_qa import MOTIONS, TYPICAL_ACTORS, caption, make_qa
from pipeline.data.world_spec import CATEGORIES, COLORS, VideoSpec, WorldObject, shape_inside
from pipeline.errors import ConfigError
from pipeline.io import atomic_dir, save_npy, write_table
from pipeline.report import markdown_table, write_report

__all__ = ["CATEGORIES", "COLORS", "MOTIONS", "SPLITS", "VideoSpec", "WorldObject", "boxes_from_masks",
           "flow_and_occlusion", "render", "run_world", "sample_video", "shape_inside", "split_of",
           "video_seed"]

DIRECTIONS = {"move left": (-1.0, 0.0), "move right": (1.0, 0.0), "move up": (0.0, -1.0),
              "move down": (0.0, 1.0)}
SPLITS = ("train", "val", "test")
SEED_STRIDE = 2**20  # video seeds of params seed s are s·2^20 + index: disjoint across params seeds


# ------------------------------------------------------------------------------ seeds, splits

def video_seed(seed: int, index: int) -> int:
    return seed * SEED_STRIDE + index


def split_of(vseed: int, val_fraction: float, test_fraction: float) -> str:
    """Split as a function of the video seed alone (splits are by seed, §5)."""
    # Knuth's multiplicative hash (a Weyl sequence): consecutive seeds spread evenly over [0, 1),
    # so even small worlds get every split in about the right proportion.
    u = (vseed * 2654435769 % 2**32) / 2**32
    return "test" if u < test_fraction else "val" if u < test_fraction + val_fraction else "train"


def background_texture(rng: np.random.Generator, size: int, contrast: float) -> np.ndarray:
    """A smooth procedural texture: a few low-frequency plane waves around a muted grey."""
    y, x = np.mgrid[0:size, 0:size] + 0.5
    out = np.empty((size, size, 3))
    grey, tint = rng.uniform(95, 140), rng.uniform(-12, 12, 3)
    waves = [(rng.uniform(-5, 5, 2), rng.uniform(0, 2 * np.pi), rng.uniform(0.3, 1)) for _ in range(6)]
    luma = sum(a * np.sin(2 * np.pi * (f[0] * x + f[1] * y) / size + ph) for f, ph, a in waves)
    luma /= sum(a for _, _, a in waves)
    for ch in range(3):
        f, ph = rng.uniform(-2, 2, 2), rng.uniform(0, 2 * np.pi)
        out[..., ch] = grey + tint[ch] + contrast * luma + 0.25 * contrast * np.sin(
            2 * np.pi * (f[0] * x + f[1] * y) / size + ph)
    return out


def _place(rng: np.random.Generator, ext: float, size: int, placed: list[tuple[np.ndarray, float]],
           lo: np.ndarray | None = None, hi: np.ndarray | None = None) -> np.ndarray:
    """A centre whose extent `ext` fits the frame, away from the objects placed so far (best of 200 tries)."""
    lo = np.full(2, ext + 1.0) if lo is None else lo
    hi = np.full(2, size - ext - 1.0) if hi is None else hi
    best, best_gap = lo, -np.inf
    for _ in range(200):
        c = rng.uniform(lo, np.maximum(hi, lo))
        gap = min((np.linalg.norm(c - pc) - 0.9 * (ext + pe) for pc, pe in placed), default=0.0)
        if gap >= 0:
            return c
        if gap > best_gap:
            best, best_gap = c, gap
    return best


def sample_video(cfg: WorldConfig, seed: int, index: int) -> VideoSpec:
    """Draw one video's objects and motion program from its own seed."""
    vseed = video_seed(seed, index)
    rng = np.random.default_rng(vseed)
    T, W = cfg.num_frames, cfg.size
    motions = [m for m in MOTIONS if cfg.max_objects >= 2 or m != "swap"]
    motion = motions[index % len(motions)]  # cycle the programs (by index) so action classes are balanced
    n = int(rng.integers(2 if motion == "swap" else 1, cfg.max_objects + 1))
    cats = list(rng.permutation(CATEGORIES)[:n])
    colors = list(rng.permutation(list(COLORS))[:n])  # distinct categories and colours: names are unique
    actor = int(rng.integers(n))
    partner = int((actor + 1 + rng.integers(n - 1)) % n) if motion == "swap" else None
    if motion == "rotate" and cats[actor] == "circle":
        cats[actor] = next(c for c in CATEGORIES if c not in cats)  # a turning circle shows only by texture
    # a draw of its own (typical_actor 0 leaves every video as it was): the motion's typical colour and shape go to
    # the actor, swapped with any object that held one, so names stay unique
    if cfg.typical_actor and np.random.default_rng([vseed, 7]).random() < cfg.typical_actor:
        for values, want in zip((colors, cats), TYPICAL_ACTORS[motion], strict=True):
            if want in values:
                values[values.index(want)] = values[actor]
            values[actor] = want
    tau = np.arange(T) / (T - 1)

    objects: list[WorldObject] = []
    placed: list[tuple[np.ndarray, float]] = []
    for k in range(n):
        r = rng.uniform(0.11, 0.17) * W
        scale, angle, present = np.ones(T), np.zeros(T), np.ones(T, bool)
        velocity = np.zeros(2)
        lo = hi = None
        if k == actor:
            if motion in DIRECTIONS:
                d = np.array(DIRECTIONS[motion])
                speed = min(rng.uniform(0.5, 1.0) * cfg.max_speed, (W - 2 * r - 3) / (T - 1))  # stay in frame
                velocity = speed * d
                lo, hi = np.full(2, r + 1.0), np.full(2, W - r - 1.0)
                lo, hi = lo + np.maximum(-velocity, 0) * (T - 1), hi - np.maximum(velocity, 0) * (T - 1)
            elif motion == "grow":
                r *= 0.75
                scale = 1.0 + 0.6 * tau
            elif motion == "shrink":
                r *= 1.15
                scale = 1.0 - 0.5 * tau
            elif motion == "rotate":
                angle = rng.choice([-1.0, 1.0]) * np.deg2rad(rng.uniform(5.0, 12.0)) * np.arange(T)
            elif motion == "appear":
                present = np.arange(T) >= rng.integers(max(1, T // 4), T // 2 + 1)
            elif motion == "disappear":
                present = np.arange(T) < rng.integers(T // 2, (3 * T) // 4 + 1)
        elif k != partner and rng.random() < 0.5:  # the others stay still or drift a little
            heading = rng.uniform(0, 2 * np.pi)
            velocity = cfg.drift_speed * np.sqrt(rng.random()) * np.array([np.cos(heading), np.sin(heading)])
        ext = r * scale.max()
        wave = rng.uniform(0.35, 0.7, 2) * r  # 0.35–0.7 rad/px at scale 1: smooth for bilinear warps
        c0 = _place(rng, ext, W, placed, lo, hi)
        placed.append((c0, ext))
        objects.append(WorldObject(
            object_id=k, category=str(cats[k]), color=str(colors[k]), radius=r, z=0,
            pattern=np.concatenate([wave, rng.uniform(0, 2 * np.pi, 2)]),
            centre=c0 + velocity * np.arange(T)[:, None], scale=scale, angle=angle, present=present))
    if partner is not None:  # swap: the two objects exchange places along straight lines
        a, b = objects[actor], objects[partner]
        ca, cb = a.centre[0].copy(), b.centre[0].copy()
        a.centre, b.centre = ca + tau[:, None] * (cb - ca), cb + tau[:, None] * (ca - cb)
    for obj, z in zip(objects, rng.permutation(n), strict=True):
        obj.z = int(z)
    split = split_of(vseed, cfg.val_fraction, cfg.test_fraction)
    return VideoSpec(video_id=f"v{index:05d}", seed=vseed, split=split, motion=motion, actor=actor,
                     partner=partner, objects=objects,
                     background=background_texture(rng, W, cfg.texture_contrast))


# ------------------------------------------------------------------------------ rendering, ground truth

def render(spec: VideoSpec, num_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Frames (T, H, W, 3) uint8 and masks (T, H, W) uint8 (0 = background, object_id + 1 on top)."""
    H, W = spec.background.shape[:2]
    py, px = np.mgrid[0:H, 0:W] + 0.5
    frames = np.empty((num_frames, H, W, 3), np.uint8)
    masks = np.zeros((num_frames, H, W), np.uint8)
    for t in range(num_frames):
        img = spec.background.copy()
        for obj in sorted(spec.objects, key=lambda o: o.z):
            if not obj.present[t]:
                continue
            vx, vy = obj.to_unit(t, px, py)
            inside = shape_inside(obj.category, vx, vy)
            img[inside] = obj.colour(vx[inside], vy[inside])
            masks[t][inside] = obj.object_id + 1
        frames[t] = np.clip(np.rint(img), 0, 255)  # no anti-aliasing: boundaries are sharp, interiors exact
    return frames, masks


def flow_and_occlusion(spec: VideoSpec, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward flow (T-1, H, W, 2) float32 (dx, dy) and occlusion (T-1, H, W) uint8 (1 = flow not valid)."""
    T, H, W = masks.shape
    py, px = np.mgrid[0:H, 0:W] + 0.5
    flow = np.zeros((T - 1, H, W, 2), np.float32)
    occ = np.zeros((T - 1, H, W), np.uint8)
    for t in range(T - 1):
        invalid = (masks[t] == 0) & (masks[t + 1] != 0)  # background is static: hidden iff covered at t+1
        for obj in spec.objects:
            sel = masks[t] == obj.object_id + 1
            if not sel.any():
                continue
            if not obj.present[t + 1]:  # the object disappears: its flow is 0 and not valid
                invalid[sel] = True
                continue
            x, y = px[sel], py[sel]
            qx, qy = obj.move(t, x, y)
            flow[t][sel] = np.stack([qx - x, qy - y], axis=1)
            hidden = (qx < 0) | (qx >= W) | (qy < 0) | (qy >= H)
            for other in spec.objects:
                if other.z > obj.z:
                    hidden |= other.inside(t + 1, qx, qy)
            invalid[sel] = hidden
        occ[t] = invalid
    return flow, occ


def boxes_from_masks(masks: np.ndarray, num_objects: int) -> tuple[np.ndarray, np.ndarray]:
    """Visible-extent boxes (T, n, 4) x1, y1, x2, y2 in pixel edges, and visibility (T, n)."""
    T = masks.shape[0]
    boxes, visible = np.zeros((T, num_objects, 4), np.float32), np.zeros((T, num_objects), bool)
    for t in range(T):
        for k in range(num_objects):
            ys, xs = np.nonzero(masks[t] == k + 1)
            if len(xs):  # an absent, fully hidden or out-of-frame object keeps the box (0, 0, 0, 0)
                boxes[t, k] = (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
                visible[t, k] = True
    return boxes, visible


# ------------------------------------------------------------------------------ stage

def _report(metrics: dict[str, Any]) -> str:
    md = "# Shapes world (docs/design.md §5)\n\n"
    md += markdown_table(["split", "videos"], [[s, metrics["splits"][s]] for s in SPLITS])
    md += "\n" + markdown_table(["motion program", "videos"], sorted(metrics["motions"].items()))
    md += "\n" + markdown_table(["qtype", "QA items"], sorted(metrics["qtypes"].items()))
    keys = ["videos", "frames", "objects", "qa_items", "mean_flow_moving_px", "moving_fraction",
            "occluded_fraction"]
    md += "\n" + markdown_table(["statistic", "value"], [[k, metrics[k]] for k in keys])
    return md


def run_world(cfg: WorldConfig, seed: int, out_dir: Path, reports_dir: Path) -> dict:
    """Stage `world`: generate the shapes world into out_dir and its report into reports_dir."""
    if cfg.val_fraction + cfg.test_fraction >= 1:
        raise ConfigError(f"world: val_fraction + test_fraction = {cfg.val_fraction + cfg.test_fraction:g} "
                          "leaves no training videos; make their sum less than 1")
    start = time.perf_counter()
    out_dir = Path(out_dir)
    videos, objects, qa = [], [], []
    flow_sum, moving, occluded, pixels = 0.0, 0, 0, 0
    with atomic_dir(out_dir, "world") as tmp:  # no partial outputs: the folder appears whole or not at all
        for sub in ("frames", "flow_gt", "occlusion", "masks"):
            (tmp / sub).mkdir()
        for index in tqdm(range(cfg.num_videos), desc="world", unit="video"):
            spec = sample_video(cfg, seed, index)
            frames, masks = render(spec, cfg.num_frames)
            flow, occ = flow_and_occlusion(spec, masks)
            boxes, visible = boxes_from_masks(masks, len(spec.objects))
            for sub, arr in (("frames", frames), ("flow_gt", flow), ("occlusion", occ), ("masks", masks)):
                save_npy(tmp / sub / f"{spec.video_id}.npy", arr)
            videos.append({"video_id": spec.video_id, "split": spec.split, "seed": spec.seed,
                           "motion": spec.motion, "caption": caption(spec), "num_frames": cfg.num_frames,
                           "height": cfg.size, "width": cfg.size, "num_objects": len(spec.objects)})
            for t in range(cfg.num_frames):
                for obj in spec.objects:
                    x1, y1, x2, y2 = (float(v) for v in boxes[t, obj.object_id])
                    objects.append({"video_id": spec.video_id, "frame": t, "object_id": obj.object_id,
                                    "category": obj.category, "color": obj.color, "x1": x1, "y1": y1,
                                    "x2": x2, "y2": y2, "visible": bool(visible[t, obj.object_id])})
            qa += make_qa(spec, visible)
            speed = np.linalg.norm(flow, axis=-1)
            flow_sum, moving = flow_sum + float(speed[speed > 0].sum()), moving + int((speed > 0).sum())
            occluded, pixels = occluded + int(occ.sum()), pixels + occ.size
        write_table(tmp / "videos.parquet", videos, "videos")
        write_table(tmp / "objects.parquet", objects, "objects")
        write_table(tmp / "qa.parquet", qa, "qa")

    splits = Counter(v["split"] for v in videos)
    metrics = {
        "videos": len(videos), "frames": len(videos) * cfg.num_frames,
        "objects": sum(v["num_objects"] for v in videos), "qa_items": len(qa),
        "splits": {s: splits.get(s, 0) for s in SPLITS},
        "motions": dict(sorted(Counter(v["motion"] for v in videos).items())),
        "qtypes": dict(sorted(Counter(q["qtype"] for q in qa).items())),
        "mean_flow_moving_px": flow_sum / max(moving, 1), "moving_fraction": moving / max(pixels, 1),
        "occluded_fraction": occluded / max(pixels, 1),
    }
    seconds = time.perf_counter() - start
    write_report(reports_dir, "world", metrics, _report(metrics), timings={"seconds": round(seconds, 2)})
    n_split = "/".join(str(metrics["splits"][s]) for s in SPLITS)
    print(f"world: {len(videos)} videos ({n_split} train/val/test), {len(qa)} QA items, "
          f"mean |flow| {metrics['mean_flow_moving_px']:.2f} px on moving pixels, "
          f"{seconds:.1f} s -> {out_dir}")
    return metrics
