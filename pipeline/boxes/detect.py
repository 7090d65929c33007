"""Pseudo-box detectors (§4.2.4, §4.5.3): a classical colour / contour detector for the shapes world at fixture
scale, OWL-ViT through `transformers` from a local folder at paper scale (queries "photo of a {x}", score
threshold 0.5 falling back to 0.1, then 0.05), and boxes from MuJoCo segmentation for the demos."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy import ndimage
from torchvision.ops import box_iou as _box_iou

from pipeline.data.world_spec import CATEGORIES, COLORS, shape_inside
from pipeline.errors import ArtifactError

OWL_QUERY = "photo of a {}"
OWL_THRESHOLDS = (0.5, 0.1, 0.05)  # a query with no box above the first tries the next (DESIGN.md §6 MVU / LocVLM)


@dataclass(frozen=True)
class Detection:
    category: str
    box: tuple[float, float, float, float]  # x1, y1, x2, y2 in pixel edges
    score: float


def box_ious(a: Sequence[Sequence[float]] | np.ndarray, b: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
    """IoU (m, n) of every (x1, y1, x2, y2) row of `a` with every row of `b` (torchvision's); 0 where both have no
    area."""
    iou = _box_iou(torch.as_tensor(np.asarray(a, np.float64)), torch.as_tensor(np.asarray(b, np.float64)))
    return torch.nan_to_num(iou, nan=0.0).numpy()


def box_iou(a: Sequence[float], b: Sequence[float]) -> float:
    """Intersection over union of two (x1, y1, x2, y2) boxes (torchvision's); 0 when both have no area."""
    return float(box_ious([a], [b])[0, 0])


# --- the shapes world: colour, then shape ------------------------------------------------------------------------

def _unit_stats(side: int = 256) -> dict[str, tuple[float, np.ndarray]]:
    """(area, centroid) of each category's unit shape, from a fine grid over [-1.1, 1.1]²."""
    v = (np.arange(side) + 0.5) / side * 2.2 - 1.1
    vx, vy = np.meshgrid(v, v)
    out = {}
    for c in CATEGORIES:
        inside = shape_inside(c, vx, vy)
        out[c] = (float(inside.mean()) * 2.2**2, np.array([vx[inside].mean(), vy[inside].mean()]))
    return out


_UNIT_STATS = _unit_stats()
_ANGLES = np.deg2rad(np.arange(0, 360, 10))
_UNIT = {name: np.asarray(rgb, float) / np.linalg.norm(rgb) for name, rgb in COLORS.items()}


def classify_shape(mask: np.ndarray) -> tuple[str, float]:
    """(category, IoU): the world's unit shape, scaled to the mask's area and centred on its centroid, that
    overlaps the mask best over rotations in 10° steps (the world's own shape test, so no learned classifier)."""
    ys, xs = np.nonzero(mask)
    area, centroid = float(len(xs)), np.array([xs.mean() + 0.5, ys.mean() + 0.5])
    pad = 3
    h, w = mask.shape
    y0, y1 = max(ys.min() - pad, 0), min(ys.max() + pad + 1, h)
    x0, x1 = max(xs.min() - pad, 0), min(xs.max() + pad + 1, w)
    px, py = np.meshgrid(np.arange(x0, x1) + 0.5, np.arange(y0, y1) + 0.5)
    patch = mask[y0:y1, x0:x1]
    best = ("", -1.0)
    for c, (unit_area, g) in _UNIT_STATS.items():
        k = np.sqrt(area / unit_area)
        for a in _ANGLES:
            cos, sin = np.cos(a), np.sin(a)
            cx = centroid[0] - k * (cos * g[0] - sin * g[1])
            cy = centroid[1] - k * (sin * g[0] + cos * g[1])
            dx, dy = px - cx, py - cy
            inside = shape_inside(c, (cos * dx + sin * dy) / k, (-sin * dx + cos * dy) / k)
            iou = (inside & patch).sum() / max((inside | patch).sum(), 1)
            if iou > best[1]:
                best = (c, float(iou))
    return best


class ColourShapeDetector:
    """Pixels whose saturation (max − min channel) exceeds `min_saturation` (the textured grey background stays
    under 25 grey levels, the shapes over 75) are given the world colour of closest hue; each colour's
    components of at least `min_area` px form one detection (the world draws every colour once per video), named
    "<colour> <shape>" by classify_shape. Score: the shape fit's IoU."""

    def __init__(self, min_saturation: float = 45.0, min_area: int = 6) -> None:
        self.min_saturation, self.min_area = min_saturation, min_area

    def __call__(self, frame: np.ndarray) -> list[Detection]:
        rgb = frame.astype(np.float32)
        chroma = rgb.max(-1) - rgb.min(-1) > self.min_saturation
        unit = rgb / np.maximum(np.linalg.norm(rgb, axis=-1, keepdims=True), 1e-6)
        names = list(_UNIT)
        cos = np.stack([unit @ _UNIT[n] for n in names], -1)
        best = cos.argmax(-1)
        out = []
        for k, name in enumerate(names):
            mask = chroma & (best == k)
            labels, n = ndimage.label(mask)
            if n == 0:
                continue
            sizes = ndimage.sum(mask, labels, range(1, n + 1))
            keep = np.isin(labels, 1 + np.flatnonzero(sizes >= self.min_area))
            if not keep.any():
                continue
            ys, xs = np.nonzero(keep)
            shape, fit = classify_shape(keep)
            out.append(Detection(f"{name} {shape}", (float(xs.min()), float(ys.min()), float(xs.max() + 1),
                                                     float(ys.max() + 1)), fit))
        return out


# --- the demos: MuJoCo segmentation ------------------------------------------------------------------------------

# the task object's MuJoCo body (episodes.parquet object_name) in words; segmentation id 1 is it, 2 the gripper
DEMO_OBJECTS = {"RoundNut": "nut", "bsktball": "ball", "button": "button", "door_link": "door",
                "faucet_link2": "faucet", "hammerbody": "hammer", "handle_link": "handle", "obj": "block",
                "cmbutton": "coffee button", "windowb_a": "window"}
GRIPPER = "gripper"


def demo_category(object_name: str) -> str:
    """The task object's name in words: DEMO_OBJECTS for the evaluation tasks' bodies, else the body name without
    its MuJoCo suffixes ("drawer_link" → "drawer", "leverbody" → "lever"); a name with no letters is refused."""
    if object_name in DEMO_OBJECTS:
        return DEMO_OBJECTS[object_name]
    words = re.sub(r"(_?link\d*|_?body|_?geom|_?\d+)+$", "", object_name)
    words = re.sub(r"(?<=[a-z])(?=[A-Z])", " ", words).replace("_", " ").strip().lower()
    if not re.search(r"[a-z]", words):
        raise ArtifactError(f"demos object {object_name!r} has no category name; add it to "
                            "pipeline.boxes.detect.DEMO_OBJECTS")
    return words


def segmentation_boxes(seg: np.ndarray, object_name: str) -> list[Detection]:
    """Boxes of the task object (id 1) and the gripper (id 2) in one demo frame's segmentation (exact: score 1)."""
    out = []
    for sid, category in ((1, demo_category(object_name)), (2, GRIPPER)):
        ys, xs = np.nonzero(seg == sid)
        if len(xs):
            out.append(Detection(category, (float(xs.min()), float(ys.min()), float(xs.max() + 1),
                                            float(ys.max() + 1)), 1.0))
    return out


# --- paper scale: OWL-ViT from a local folder --------------------------------------------------------------------

class OwlViTDetector:
    """transformers' OWL-ViT (`OwlViTForObjectDetection` + `OwlViTProcessor`) read from `folder` (no network)."""

    def __init__(self, folder: str | Path, device: str = "cpu") -> None:
        from transformers import OwlViTForObjectDetection, OwlViTProcessor

        folder = Path(folder)
        if not (folder / "config.json").is_file():
            raise ArtifactError(f"{folder}: no OWL-ViT checkpoint (config.json); download google/owlvit-base-patch32 "
                                "there or set boxes.detector: colour")
        self.processor = OwlViTProcessor.from_pretrained(folder)
        self.model = OwlViTForObjectDetection.from_pretrained(folder).to(device).eval()
        self.device = device

    def __call__(self, frame: np.ndarray, categories: Sequence[str]) -> list[Detection]:
        import torch

        h, w = frame.shape[:2]
        inputs = self.processor(text=[[OWL_QUERY.format(c) for c in categories]], images=frame, return_tensors="pt",
                                padding="max_length", truncation=True)  # OWL-ViT's text tower: fixed length
        with torch.no_grad():
            outputs = self.model(**{k: v.to(self.device) for k, v in inputs.items()})
        result = self.processor.image_processor.post_process_object_detection(outputs, threshold=0.0,
                                                              target_sizes=torch.tensor([[h, w]]))[0]
        scores, labels, boxes = result["scores"].tolist(), result["labels"].tolist(), result["boxes"].tolist()
        out = []
        for q, category in enumerate(categories):
            mine = [(s, b) for s, lab, b in zip(scores, labels, boxes, strict=True) if lab == q]
            for threshold in OWL_THRESHOLDS:
                kept = [(s, b) for s, b in mine if s >= threshold]
                if kept:
                    out += [Detection(category, tuple(float(min(max(v, 0), lim)) for v, lim in zip(b, (w, h, w, h),
                                                                                                   strict=True)), s)
                            for s, b in kept]
                    break
        return out


# --- matching and the static-object filter -----------------------------------------------------------------------

def precision_recall(detections: Sequence[Sequence[Detection]], truth: Sequence[Sequence[Detection]],
                     iou: float = 0.5) -> dict[str, float]:
    """Per frame, greedy one-to-one matching by score of same-category boxes with IoU ≥ iou."""
    tp = fp = fn = 0
    for dets, gts in zip(detections, truth, strict=True):
        free = list(gts)
        for d in sorted(dets, key=lambda d: -d.score):
            match = max((g for g in free if g.category == d.category), key=lambda g: box_iou(d.box, g.box),
                        default=None)
            if match is not None and box_iou(d.box, match.box) >= iou:
                tp += 1
                free.remove(match)
            else:
                fp += 1
        fn += len(free)
    return {"precision": tp / max(tp + fp, 1), "recall": tp / max(tp + fn, 1), "true_positives": tp,
            "false_positives": fp, "false_negatives": fn}


def static_box(track: Sequence[tuple[float, float, float, float]], max_shift: float = 5.0
               ) -> tuple[float, float, float, float] | None:
    """§4.5.4: an object seen in one sampled frame, or whose box centre stays within max_shift px of its mean
    centre in every frame it is seen, is static; its box is the mean box. Otherwise None."""
    if not track:
        return None
    b = np.asarray(track, float)
    centres = np.stack([(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2], 1)
    # "within a 5 pixel range from their average": the Euclidean distance of the centre
    if len(b) > 1 and np.linalg.norm(centres - centres.mean(0), axis=1).max() > max_shift:
        return None
    x1, y1, x2, y2 = b.mean(0)
    return float(x1), float(y1), float(x2), float(y2)
