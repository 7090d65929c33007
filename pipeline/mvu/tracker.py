"""MVU's object tracker (thesis §5.3.1-5.3.2, §5.6.1): per-frame detections become object instance tracks, from
which MVU reads each instance's spatial location (mean box centre and area, x_OSL) and its motion trajectory (the
sequence of per-frame locations in the frames where it was detected, x_OMT).

The thesis uses SiamMask [260], a single-object tracker, fed with the detector's boxes and features. Ours replaces
it with a multi-object tracking-by-detection tracker (SORT / DeepSORT style): SiamMask follows one object from a
template crop, while MVU needs every detected instance of every category at once, so each frame's detections are
assigned to the live tracks by the Hungarian algorithm on an appearance + predicted-overlap cost, within a category.
Identity quality is scored by IDF1 (motmetrics) against exact tracks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import motmetrics as mm
import numpy as np
from scipy.optimize import linear_sum_assignment

from pipeline.boxes.detect import box_ious
from pipeline.errors import ArtifactError

Box = tuple[float, float, float, float]  # x1, y1, x2, y2 pixel edges
_FORBIDDEN = 1e6  # finite stand-in for an infinite cost: keeps every assignment problem feasible
_METRICS = ["idf1", "idp", "idr", "num_switches", "idtp", "idfp", "idfn"]
_COUNTS = {"num_switches", "idtp", "idfp", "idfn"}


def check_box(box: Sequence[float], what: str) -> None:
    """Refuse a box that is not (x1, y1, x2, y2) with x2 >= x1 and y2 >= y1 (NaN included): box_ious takes an
    inverted box's negative width at its word, so none may reach it."""
    if len(box) != 4 or not (box[2] >= box[0] and box[3] >= box[1]):
        raise ArtifactError(f"{what}: box {tuple(float(v) for v in box)} is not (x1, y1, x2, y2) with x2 >= x1 "
                            "and y2 >= y1")


@dataclass(frozen=True)
class TrackInput:
    category: str  # detector's name for it, e.g. "red circle"
    box: Box
    feature: np.ndarray  # appearance feature (1-D), e.g. mean colour or the detector's embedding

    def __post_init__(self) -> None:
        check_box(self.box, f"tracker input {self.category!r}")


@dataclass
class Track:
    track_id: int
    category: str
    frames: list[int]  # frame indices where it was detected (ascending)
    boxes: list[Box]


@dataclass
class _Live:
    track: Track
    feature: np.ndarray  # running mean of the matched detections' features
    count: int

    def add(self, t: int, det: TrackInput) -> None:
        self.track.frames.append(t)
        self.track.boxes.append(tuple(float(v) for v in det.box))
        self.count += 1
        # track feature = running mean of its matched detections' features (not an exponential mean: an instance's
        # appearance is meant to be fixed, a mean weighs every frame alike, and it needs no momentum parameter)
        self.feature = self.feature + (np.asarray(det.feature, float) - self.feature) / self.count


def _cosine_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cosine similarity of every row of `a` with every row of `b`; 0 against a zero vector."""
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    b = b / np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-12)
    return a @ b.T


class Tracker:
    """Frame-by-frame assignment of detections to tracks; see the module docstring."""

    def __init__(self, feature_weight: float = 1.0, iou_weight: float = 1.0, max_cost: float = 1.5, max_age: int = 3,
                 predict: bool = True) -> None:
        self.feature_weight, self.iou_weight, self.max_cost = feature_weight, iou_weight, max_cost
        self.max_age, self.predict = max_age, predict

    def __call__(self, detections: Sequence[Sequence[TrackInput]]) -> list[Track]:
        """detections[t] = the detections of frame t (frames in order, possibly empty lists)."""
        tracks: list[Track] = []
        live: list[_Live] = []
        for t, frame in enumerate(detections):
            # a track unmatched for more than max_age frames ends
            live = [s for s in live if t - s.track.frames[-1] - 1 <= self.max_age]
            matches = self._assign(live, frame, t) if live and frame else []
            for k, d in matches:
                live[k].add(t, frame[d])
            # unmatched detections start new tracks, ids in order of creation
            matched = {d for _, d in matches}
            for d, det in enumerate(frame):
                if d not in matched:
                    state = _Live(Track(len(tracks), det.category, [], []), np.zeros(len(det.feature)), 0)
                    state.add(t, det)
                    tracks.append(state.track)
                    live.append(state)
        return tracks

    def _predicted_box(self, s: _Live, t: int) -> np.ndarray:
        """Constant velocity: last box + per-frame (last - previous) box change times the gap to frame t; a
        one-detection track (or predict=False) predicts its last box."""
        frames, boxes = s.track.frames, np.asarray(s.track.boxes, float)
        if not self.predict or len(frames) < 2:
            return boxes[-1]
        box = boxes[-1] + (boxes[-1] - boxes[-2]) / (frames[-1] - frames[-2]) * (t - frames[-1])
        # a box shrinking faster than the gap allows extrapolates inverted: held empty (x2 = x1, y2 = y1), whose
        # IoU with any box is 0, as the inverted one's empty intersection gave
        box[2:] = np.maximum(box[2:], box[:2])
        return box

    def _assign(self, live: list[_Live], frame: Sequence[TrackInput], t: int) -> list[tuple[int, int]]:
        """(live track index, detection index) pairs matched in frame t."""
        # predict each live track's box in this frame
        predicted = np.stack([self._predicted_box(s, t) for s in live])
        boxes = np.asarray([d.box for d in frame], float)
        features = np.stack([np.asarray(d.feature, float) for d in frame])
        # cost = feature_weight (1 - cosine) + iou_weight (1 - IoU(predicted box, detection box))
        cost = (self.feature_weight * (1 - _cosine_matrix(np.stack([s.feature for s in live]), features))
                + self.iou_weight * (1 - box_ious(predicted, boxes)))
        # only the same category may pair, and no pair dearer than max_cost
        same = np.array([[s.track.category == d.category for d in frame] for s in live])
        cost = np.where(same & (cost <= self.max_cost), cost, _FORBIDDEN)
        # Hungarian assignment: a forbidden entry dominates any sum of allowed ones, so it maximises the number of
        # allowed pairs first; forbidden pairs it was forced into are dropped
        rows, cols = linear_sum_assignment(cost)
        return [(int(k), int(d)) for k, d in zip(rows, cols, strict=True) if cost[k, d] < _FORBIDDEN]


def box_centre_area(box: Sequence[float], width: int, height: int) -> tuple[float, float, float]:
    """(x, y, area) normalised: centre x / width, centre y / height, box area / (width*height) — the thesis's
    (x, y, area) (§5.3.2: 'area of minimal object bounding box as a ratio to image size')."""
    x1, y1, x2, y2 = (float(v) for v in box)
    return (x1 + x2) / 2 / width, (y1 + y2) / 2 / height, (x2 - x1) * (y2 - y1) / (width * height)


def mean_location(track: Track, width: int, height: int) -> tuple[float, float, float]:
    """The instance's spatial location q_k (§5.3.2, following [206]), OSL's: box_centre_area averaged over its
    frames."""
    x, y, a = np.mean([box_centre_area(b, width, height) for b in track.boxes], axis=0)
    return float(x), float(y), float(a)


def _accumulator(tracks: Sequence[Track], truth: dict[int, dict[int, Box]], iou_threshold: float) -> mm.MOTAccumulator:
    """One motmetrics accumulator over the union of the frames of `truth` and `tracks`; distance 1 - IoU, NaN
    (not matchable) where IoU < iou_threshold. box_ious, not motmetrics 1.4's iou_matrix: that calls np.asfarray,
    which NumPy 2 removed (same semantics: motmetrics forbids distance > max_iou = 1 - iou_threshold)."""
    hyp = {tr.track_id: dict(zip(tr.frames, tr.boxes, strict=True)) for tr in tracks}
    for kind, boxes in (("truth object", truth), ("track", hyp)):
        for key, by_frame in boxes.items():
            for f, box in by_frame.items():
                check_box(box, f"idf1 {kind} {key} frame {f}")
    frames = sorted({f for boxes in (*truth.values(), *hyp.values()) for f in boxes})
    acc = mm.MOTAccumulator(auto_id=False)
    for f in frames:
        oids, hids = [o for o in truth if f in truth[o]], [h for h in hyp if f in hyp[h]]
        dist = np.empty((len(oids), len(hids)))
        if oids and hids:
            objs, hyps = np.asarray([truth[o][f] for o in oids], float), np.asarray([hyp[h][f] for h in hids], float)
            iou = box_ious(objs, hyps)
            dist = np.where(iou >= iou_threshold, 1 - iou, np.nan)
        acc.update(oids, hids, dist, frameid=f)
    return acc


def _row(row) -> dict[str, float]:
    return {k: int(row[k]) if k in _COUNTS else float(row[k]) for k in _METRICS}


def idf1(tracks: Sequence[Track], truth: dict[int, dict[int, Box]], iou_threshold: float = 0.5) -> dict[str, float]:
    """Identity F1 (motmetrics) of `tracks` against exact tracks truth[object_id][frame] = box: {"idf1", "idp", "idr"}
    as floats (NaN when there is nothing to score) and {"num_switches", "idtp", "idfp", "idfn"} as ints."""
    acc = _accumulator(tracks, truth, iou_threshold)
    return _row(mm.metrics.create().compute(acc, metrics=_METRICS, name="video").iloc[0])


def idf1_many(pairs: Sequence[tuple[Sequence[Track], dict]], iou_threshold: float = 0.5) -> dict[str, float]:
    """idf1 over many videos, one accumulator each: motmetrics' OVERALL row, which sums the identity counts over
    videos (IDF1 = 2 IDTP / (2 IDTP + IDFP + IDFN) of the sums, not a mean of per-video IDF1)."""
    accs = [_accumulator(tracks, truth, iou_threshold) for tracks, truth in pairs]
    summary = mm.metrics.create().compute_many(accs, metrics=_METRICS, names=[str(i) for i in range(len(accs))],
                                               generate_overall=True)
    return _row(summary.loc["OVERALL"])
