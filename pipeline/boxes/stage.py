"""Stage `boxes`: pseudo-boxes on uniformly sampled frames (§4.5.3: 8 a video) of the shapes world from a detector
and of the demos from MuJoCo segmentation, each video's absent categories (NegPred's negatives) and static
objects (§4.5.4), and the detector's precision / recall against the world's exact boxes."""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from pipeline.boxes.detect import (
    DEMO_OBJECTS,
    GRIPPER,
    ColourShapeDetector,
    Detection,
    OwlViTDetector,
    precision_recall,
    segmentation_boxes,
    static_box,
)
from pipeline.boxes.params import BoxesConfig
from pipeline.data.videos import uniform_frames
from pipeline.data.world_spec import CATEGORIES, COLORS
from pipeline.io import atomic_dir, check_replaceable, load_npy, read_table, write_table
from pipeline.report import markdown_table, write_report

WORLD_CATEGORIES = tuple(f"{c} {s}" for c in COLORS for s in CATEGORIES)  # every object name the world can draw
DEMO_CATEGORIES = (*sorted(set(DEMO_OBJECTS.values())), GRIPPER)


def video_summary(video_id: str, source: str, split: str, width: int, height: int, frames: list[int],
                  boxes: dict[int, list[Detection]], vocabulary: tuple[str, ...], static_px: float) -> dict[str, Any]:
    """The per-video row: present / absent categories and the static objects with their mean boxes."""
    tracks: dict[str, list] = defaultdict(list)
    for f in frames:
        for d in boxes.get(f, []):
            tracks[d.category].append(d.box)
    static = {c: b for c in sorted(tracks) if (b := static_box(tracks[c], static_px)) is not None}
    return {"video_id": video_id, "source": source, "split": split, "width": width, "height": height,
            "frames": frames, "present": sorted(tracks), "absent": [c for c in vocabulary if c not in tracks],
            "static": list(static), "static_boxes": [list(b) for b in static.values()]}


def _rows(video_id: str, source: str, split: str, boxes: dict[int, list[Detection]]) -> list[dict[str, Any]]:
    return [{"video_id": video_id, "source": source, "split": split, "frame": f, "category": d.category,
             "x1": d.box[0], "y1": d.box[1], "x2": d.box[2], "y2": d.box[3], "score": d.score}
            for f in sorted(boxes) for d in boxes[f]]


def run_boxes(cfg: BoxesConfig, world_dir: Path, demos_dir: Path | None, out_dir: Path,
              reports_dir: Path) -> dict[str, Any]:
    """Stage entry point: data/boxes/{boxes,videos}.parquet and reports/boxes.{json,md}."""
    start = time.perf_counter()
    check_replaceable(out_dir, "boxes")
    world_dir = Path(world_dir)
    videos = read_table(world_dir / "videos.parquet", "videos").to_pylist()
    truth_rows = read_table(world_dir / "objects.parquet", "objects").to_pylist()
    truth: dict[tuple[str, int], list[Detection]] = defaultdict(list)
    for r in truth_rows:
        if r["visible"]:
            truth[(r["video_id"], r["frame"])].append(
                Detection(f"{r['color']} {r['category']}", (r["x1"], r["y1"], r["x2"], r["y2"]), 1.0))
    if cfg.detector == "owlvit":
        owl = OwlViTDetector(cfg.owlvit_dir)
        detect = lambda frame: owl(frame, WORLD_CATEGORIES)  # noqa: E731
    else:
        detect = ColourShapeDetector(cfg.min_saturation, cfg.min_area)
    rows, summaries, dets, gts, by_split = [], [], [], [], defaultdict(lambda: ([], []))
    for v in tqdm(videos, desc="boxes world", unit="video"):
        frames_arr = load_npy(world_dir / "frames" / f"{v['video_id']}.npy", np.uint8, 4, mmap=True)
        frames = uniform_frames(len(frames_arr), cfg.frames)
        boxes = {f: detect(np.asarray(frames_arr[f])) for f in frames}
        for f in frames:
            dets.append(boxes[f])
            gts.append(truth[(v["video_id"], f)])
            by_split[v["split"]][0].append(boxes[f])
            by_split[v["split"]][1].append(truth[(v["video_id"], f)])
        rows += _rows(v["video_id"], "world", v["split"], boxes)
        summaries.append(video_summary(v["video_id"], "world", v["split"], v["width"], v["height"], frames, boxes,
                                       WORLD_CATEGORIES, cfg.static_px))
    demo_count = 0
    if cfg.demos and demos_dir is not None:
        for e in tqdm(read_table(Path(demos_dir) / "episodes.parquet", "episodes").to_pylist(), desc="boxes demos",
                      unit="episode"):
            seg = load_npy(Path(demos_dir) / "episodes" / e["episode_id"] / "seg.npy", np.uint8, 3, mmap=True)
            frames = uniform_frames(len(seg), cfg.frames)
            boxes = {f: segmentation_boxes(np.asarray(seg[f]), e["object_name"]) for f in frames}
            rows += _rows(e["episode_id"], "demos", e["split"], boxes)
            summaries.append(video_summary(e["episode_id"], "demos", e["split"], e["width"], e["height"], frames,
                                           boxes, DEMO_CATEGORIES, cfg.static_px))
            demo_count += 1
    with atomic_dir(out_dir, "boxes") as tmp:
        write_table(tmp / "boxes.parquet", rows, "boxes")
        write_table(tmp / "videos.parquet", summaries, "box_videos")
    world = [s for s in summaries if s["source"] == "world"]
    metrics = {
        "detector": cfg.detector, "iou": cfg.iou, "frames_per_video": cfg.frames,
        "world": {"videos": len(world), "frames": len(dets), "boxes": sum(map(len, dets)),
                  **precision_recall(dets, gts, cfg.iou),
                  "by_split": {s: precision_recall(d, g, cfg.iou) for s, (d, g) in sorted(by_split.items())},
                  "static_objects": sum(len(s["static"]) for s in world),
                  "present_objects": sum(len(s["present"]) for s in world),
                  "mean_absent": float(np.mean([len(s["absent"]) for s in world]))},
        "demos": {"episodes": demo_count, "boxes": sum(1 for r in rows if r["source"] == "demos"),
                  "static_objects": sum(len(s["static"]) for s in summaries if s["source"] == "demos")},
    }
    seconds = time.perf_counter() - start
    write_report(reports_dir, "boxes", metrics, boxes_markdown(metrics), timings={"seconds": round(seconds, 2)})
    w = metrics["world"]
    print(f"boxes: {w['boxes']} world boxes on {w['frames']} frames, precision {w['precision']:.3f} recall "
          f"{w['recall']:.3f}; {metrics['demos']['boxes']} demo boxes; {seconds:.0f} s -> {out_dir}")
    return metrics


def boxes_markdown(m: dict[str, Any]) -> str:
    w, d = m["world"], m["demos"]
    rows = [[split, v["precision"], v["recall"], v["true_positives"], v["false_positives"], v["false_negatives"]]
            for split, v in [("all", w), *w["by_split"].items()]]
    return "\n".join([
        "# boxes: pseudo-boxes for LocVLM's instruction data\n",
        f"Detector `{m['detector']}` on {m['frames_per_video']} uniformly spaced frames a video (§4.5.3) of the shapes "
        f"world, scored against the world's exact visible-extent boxes: a true positive has the same name "
        f"(\"colour shape\") and IoU ≥ {m['iou']}. The thesis's pseudo-labels (LLaVA captions, SEEM panoptic "
        "segmentation on ActivityNet) report no detector accuracy: no thesis column.\n",
        markdown_table(["split", "precision", "recall", "TP", "FP", "FN"], rows),
        f"World: {w['videos']} videos, {w['present_objects']} objects found, {w['static_objects']} of them static "
        f"(box centre within the static radius of its mean, §4.5.4); on average {w['mean_absent']:.1f} of the "
        f"{len(WORLD_CATEGORIES)} object names are absent from a video (NegPred's negatives).\n",
        f"Demos: {d['episodes']} episodes boxed from MuJoCo segmentation (task object and gripper, exact), "
        f"{d['boxes']} boxes, {d['static_objects']} static objects.\n",
    ])
