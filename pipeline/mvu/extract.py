"""MVU's vision tools and the three object-centric modalities (§5.3.1–5.3.2): the captioner lists objects on uniform
frames (GOI), the detector grounds those names on frames, the tracker links the detections into instances whose
mean (x, y, area) is OSL and whose per-frame (x, y, area) sequence is OMT."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.boxes.detect import ColourShapeDetector, Detection
from pipeline.data.videos import uniform_frames
from pipeline.io import atomic_path
from pipeline.mvu.templates import Location, omt_item, osl_item, parse_object_list
from pipeline.mvu.tracker import Track, Tracker, TrackInput, box_centre_area, mean_location

MODALITIES = pa.schema([("video_id", pa.string()), ("goi", pa.list_(pa.string())), ("osl", pa.list_(pa.string())),
                        ("omt", pa.list_(pa.string())), ("source", pa.string())])


@dataclass
class Timer:
    """Seconds and calls per tool (reports/timings/mvu.json)."""

    seconds: dict[str, float] = field(default_factory=dict)
    calls: dict[str, int] = field(default_factory=dict)

    def add(self, name: str, start: float, calls: int = 1) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start
        self.calls[name] = self.calls.get(name, 0) + calls


@dataclass(frozen=True)
class Modalities:
    """One video's modality lists as Table 5.9's strings, and the tracks they came from."""

    goi: list[str]
    osl: list[str]
    omt: list[str]
    tracks: tuple[Track, ...] = ()


def caption_texts(generate: Callable[[np.ndarray], list[str]], frames: np.ndarray, batch: int = 32) -> list[str]:
    """The captioner's answer on each frame (K, H, W, 3), each frame once."""
    texts: list[str] = []
    for i in range(0, len(frames), batch):
        texts += generate(frames[i:i + batch])
    return texts


def caption_objects(generate: Callable[[np.ndarray], list[str]], frames: np.ndarray, batch: int = 32
                    ) -> list[list[str]]:
    """The captioner on each frame once: its object names per frame."""
    return [parse_object_list(t) for t in caption_texts(generate, frames, batch)]


def colour_feature(frame: np.ndarray, box: tuple[float, float, float, float], min_saturation: float = 45.0
                   ) -> np.ndarray:
    """The tracker's appearance feature: the unit mean colour of the box's saturated (object) pixels."""
    x1, y1, x2, y2 = (int(round(v)) for v in box)
    patch = frame[max(y1, 0):max(y2, y1 + 1), max(x1, 0):max(x2, x1 + 1)].reshape(-1, 3).astype(np.float32)
    sat = patch.max(1) - patch.min(1) > min_saturation
    mean = (patch[sat] if sat.any() else patch).mean(0) if len(patch) else np.ones(3, np.float32)
    return mean / max(float(np.linalg.norm(mean)), 1e-6)


def detect_names(detector: Any, frame: np.ndarray, names: Sequence[str]) -> list[Detection]:
    """Ground GOI's names on one frame: OWL-ViT is queried with them (falling back per frame to lower thresholds);
    the closed colour / shape detector's detections are kept where their name is one of them. Names the detector
    never finds are dropped (§5.3.2)."""
    if not names:
        return []
    if isinstance(detector, ColourShapeDetector):
        return [d for d in detector(frame) if d.category in set(names)]
    return detector(frame, list(names))


def track_modalities(tracks: Sequence[Track], width: int, height: int) -> tuple[list[str], list[str]]:
    """OSL (an instance's mean centre and area over the frames it is detected in) and OMT (its (x, y, area) on
    each of those frames), one item per track in order of first appearance (§5.3.2, §5.6.1)."""
    osl, omt = [], []
    for t in sorted(tracks, key=lambda t: (t.frames[0], t.track_id)):
        points: list[Location] = [box_centre_area(b, width, height) for b in t.boxes]
        osl.append(osl_item(t.category, mean_location(t, width, height)))
        omt.append(omt_item(t.category, points))
    return osl, omt


def tool_modalities(frames: np.ndarray, caption_names: Sequence[Sequence[str]], detector: Any, tracker: Tracker,
                    detect_frames: int, timer: Timer, goi: Sequence[str] | None = None,
                    cache: dict[int, list[Detection]] | None = None) -> Modalities:
    """GOI (the distinct names over the captioned frames, or `goi` when given: detector / oracle sources), then the
    detector on `detect_frames` uniform frames and the tracker over them. `cache` (one video, one name list) keeps
    each frame's detections, so calls at several frame counts detect each frame once."""
    names = list(goi) if goi is not None else list(dict.fromkeys(n for per in caption_names for n in per))
    idx = uniform_frames(len(frames), detect_frames)
    cache = {} if cache is None else cache
    todo = [f for f in idx if f not in cache]
    start = time.perf_counter()
    for f in todo:
        cache[f] = detect_names(detector, np.asarray(frames[f]), names)
    timer.add("detector", start, len(todo))
    per_frame = [cache[f] for f in idx]
    start = time.perf_counter()
    tracks = tracker([[TrackInput(d.category, d.box, colour_feature(np.asarray(frames[f]), d.box)) for d in dets]
                      for f, dets in zip(idx, per_frame, strict=True)])
    timer.add("tracker", start)
    h, w = frames.shape[1:3]
    osl, omt = track_modalities(tracks, w, h)
    return Modalities(names, osl, omt, tuple(tracks))


def oracle_modalities(objects: Sequence[Sequence[dict[str, Any]]], frames: Sequence[int], width: int, height: int,
                      caption_frames: Sequence[int]) -> Modalities:
    """The same lists from the world's exact boxes (objects[frame] = visible objects): the oracle rows' input."""
    by_id: dict[int, Track] = {}
    for f in frames:
        for o in objects[f]:
            t = by_id.setdefault(o["object_id"], Track(o["object_id"], f"{o['color']} {o['category']}", [], []))
            t.frames.append(f)
            t.boxes.append((o["x1"], o["y1"], o["x2"], o["y2"]))
    goi = list(dict.fromkeys(f"{o['color']} {o['category']}" for f in caption_frames for o in objects[f]))
    osl, omt = track_modalities(list(by_id.values()), width, height)
    return Modalities(goi, osl, omt, tuple(by_id.values()))


def write_modalities(path: Path, rows: Sequence[tuple[str, str, Modalities]]) -> None:
    """data/mvu/modalities.parquet: (video_id, source, goi, osl, omt) per video and source (tools / oracle)."""
    table = pa.Table.from_pylist([{"video_id": v, "goi": m.goi, "osl": m.osl, "omt": m.omt, "source": s}
                                  for v, s, m in rows], schema=MODALITIES)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
