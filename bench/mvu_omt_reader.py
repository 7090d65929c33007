"""Does MVU's OMT text carry the motion answer? A hand rule reads the asked object's trajectory from the OMT list
(data/mvu/modalities.parquet) and picks a candidate; its accuracy on the world's motion questions, per split and per
source (the tools' lists, the world's exact boxes), is an upper bound a V-LLM reading the same text could reach
without the frame. Val only, as every probe here (settings are picked from it). Run after `dvc repro mvu`:
python bench/mvu_omt_reader.py [ROOT]."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

POINT = re.compile(r"\(([-\d.]+),([-\d.]+),([-\d.]+)\)")


def trajectory(omt: list[str], name: str) -> np.ndarray | None:
    """(T, 3) points of the first trajectory of `name`, or None when the list has none."""
    for item in omt:
        if item.startswith(f"{name} trajectory: "):
            return np.array([[float(v) for v in m] for m in POINT.findall(item)])
    return None


def read_motion(points: np.ndarray | None, candidates: list[str], frames: int) -> str:
    """ours: the candidate the trajectory's net change names (displacement over 0.05 of the frame, area ratio over
    1.3), "appear" / "disappear" for a track seen on under 3/4 of the frames, else "stay"."""
    scores = {}
    if points is None or len(points) < 2:
        scores = {"appear": 1, "disappear": 1}
    else:
        (x0, y0, a0), (x1, y1, a1) = points[0], points[-1]
        dx, dy, ratio = x1 - x0, y1 - y0, a1 / max(a0, 1e-6)
        scores = {"move left": -dx, "move right": dx, "move up": -dy, "move down": dy,
                  "grow": (ratio - 1) / 3, "shrink": (1 / max(ratio, 1e-6) - 1) / 3}
        scores = {k: v for k, v in scores.items() if v > 0.05}
        if len(points) < 0.75 * frames:
            scores |= {"appear": 0.01, "disappear": 0.01}
        scores = scores or {"stay": 1, "rotate": 0.5, "swap": 0.1}
    ranked = [c for c in sorted(scores, key=lambda k: -scores[k]) if c in candidates]
    return ranked[0] if ranked else candidates[0]


def main(root: Path) -> None:
    mods = pq.read_table(root / "data/mvu/modalities.parquet").to_pylist()
    omt = {(m["source"], m["video_id"]): m["omt"] for m in mods}
    split = {v["video_id"]: v["split"] for v in pq.read_table(root / "data/world/videos.parquet").to_pylist()}
    qa = [q for q in pq.read_table(root / "data/world/qa.parquet").to_pylist() if q["qtype"] == "motion"]
    lengths = [len(POINT.findall(i)) for (s, _), items in omt.items() if s == "oracle" for i in items]
    frames = max(lengths) if lengths else 1
    print("| split | source | motion questions | asked object has a trajectory | rule reader accuracy |")
    print("|---|---|---|---|---|")
    for sp in ("val",):
        items = [q for q in qa if split[q["video_id"]] == sp]
        for source in ("tools", "oracle"):
            name = [re.match(r"What is the (.+) doing\?", q["question"]).group(1) for q in items]
            pts = [trajectory(omt[(source, q["video_id"])], n) for q, n in zip(items, name, strict=True)]
            ok = [read_motion(p, q["candidates"], frames) == q["candidates"][q["answer_idx"]]
                  for p, q in zip(pts, items, strict=True)]
            print(f"| {sp} | {source} | {len(items)} | {np.mean([p is not None for p in pts]):.3f} | "
                  f"{np.mean(ok):.3f} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("."))
