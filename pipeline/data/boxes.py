"""Reading stage `boxes`'s tables (data/boxes/{boxes,videos}.parquet), checked beyond their schemas."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import ArtifactError
from pipeline.io import read_table


def read_boxes(boxes_dir: Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(box rows, video rows) of a boxes folder, checked beyond the schema: finite boxes with x1 ≤ x2, y1 ≤ y2
    inside their video's frame, on one of its annotated frames."""
    boxes_dir = Path(boxes_dir)
    videos = read_table(boxes_dir / "videos.parquet", "box_videos").to_pylist()
    rows = read_table(boxes_dir / "boxes.parquet", "boxes").to_pylist()
    size = {v["video_id"]: (v["width"], v["height"], set(v["frames"])) for v in videos}
    for i, r in enumerate(rows):
        w, h, frames = size.get(r["video_id"], (None, None, set()))
        where = f"{boxes_dir / 'boxes.parquet'} row {i} ({r['video_id']} frame {r['frame']})"
        if w is None:
            raise ArtifactError(f"{where}: video not in videos.parquet; rerun `dvc repro boxes`")
        vals = [r["x1"], r["y1"], r["x2"], r["y2"]]
        if not (all(np.isfinite(vals)) and 0 <= r["x1"] <= r["x2"] <= w and 0 <= r["y1"] <= r["y2"] <= h):
            raise ArtifactError(f"{where}: box {vals} is not inside the {w}×{h} frame with x1 ≤ x2, y1 ≤ y2; "
                                "rerun `dvc repro boxes`")
        if r["frame"] not in frames:
            raise ArtifactError(f"{where}: frame is not one of the video's annotated frames; rerun `dvc repro boxes`")
    return rows, videos
