"""Does each visual token say which object covers it? A per-token probe of a trained LocVLM folder. Every token
of the world's annotated frames is labelled with the category (colour and shape) of the one object whose box holds
the token's centre, or "background". A logistic regression is fitted on the training frames' tokens and scored on
the val tokens an object covers (the category, and its colour word alone), for the tower's tokens (what the adapter
reads) and the LM's (after the adapter), beside the majority category. LocPred names an object by colour and
shape: if the tokens carry them, a LocPred answer that ignores the question (one box for every object of a frame)
is the LM failing to bind the words to the tokens, not the tokens lacking the content. Val frames only.

    python bench/locvlm_binding.py --model DIR/models/locvlm --world data/world --boxes data/boxes
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from sklearn.linear_model import LogisticRegression

from pipeline.data.boxes import read_boxes
from pipeline.data.videos import WorldVideos, to_float
from pipeline.locvlm.instructions import frame_boxes
from pipeline.locvlm.modeling_locvlm import LocVLM
from pipeline.report import markdown_table

BACKGROUND = "background"


def token_labels(rows: list[dict], side: int, grid: int) -> list[str]:
    """Raster-order labels of a grid × grid token map on a side-px frame: the category ("red circle") of the one
    box holding the token's centre, else background (none, or two overlapping boxes)."""
    cell = side / grid
    out = []
    for r in range(grid):
        for c in range(grid):
            x, y = (c + 0.5) * cell, (r + 0.5) * cell
            hit = [b["category"] for b in rows if b["x1"] <= x < b["x2"] and b["y1"] <= y < b["y2"]]
            out.append(hit[0] if len(hit) == 1 else BACKGROUND)
    return out


@torch.no_grad()
def tokens(model: LocVLM, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B, H, W, 3) frames -> (tower tokens (B·N, d_v), LM tokens after the adapter (B·N, d_lm))."""
    tower, lm = [], []
    for i in range(0, len(frames), 32):
        x = to_float(frames[i:i + 32])
        v = model.vision(x)
        tower.append(v.flatten(0, 1).numpy())
        lm.append(model.adapter(v).flatten(0, 1).numpy())
    return np.concatenate(tower), np.concatenate(lm)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, required=True, help="a LocVLM folder (models/locvlm/locvlm)")
    ap.add_argument("--world", type=Path, default=Path("data/world"))
    ap.add_argument("--boxes", type=Path, default=Path("data/boxes"))
    ap.add_argument("--out", type=Path, default=None, help="write the table's numbers as JSON here")
    args = ap.parse_args()
    model = LocVLM.from_pretrained(args.model).eval()
    rows, videos = read_boxes(args.boxes)
    boxes = frame_boxes(r for r in rows if r["source"] == "world")
    data = {}
    for split in ("train", "val"):
        world = WorldVideos.load(args.world, (split,))
        index = {vid: i for i, vid in enumerate(world.ids)}
        keys = [(v["video_id"], f) for v in videos if v["source"] == "world" and v["split"] == split
                for f in v["frames"] if v["video_id"] in index]
        frames = np.stack([world.frames[index[v], f] for v, f in keys])
        side = int(frames.shape[1])
        tower, lm = tokens(model, frames)
        grid = int(round((tower.shape[0] / len(keys)) ** 0.5))
        labels = [lab for v, f in keys for lab in token_labels(boxes.get((v, f), []), side, grid)]
        data[split] = (tower, lm, np.asarray(labels))
    train_y, val_y = data["train"][2], data["val"][2]
    on_object = val_y != BACKGROUND
    values, counts = np.unique(train_y[train_y != BACKGROUND], return_counts=True)
    majority = values[counts.argmax()]

    def scores(pred: np.ndarray) -> list[float]:
        truth = val_y[on_object]
        return [float(np.mean(pred == truth)),
                float(np.mean([p.split()[0] == t.split()[0] for p, t in zip(pred, truth, strict=True)]))]

    result: dict = {"val_tokens": int(len(val_y)), "val_object_tokens": int(on_object.sum()),
                    "majority_category": str(majority)}
    table = []
    for name, j in (("tower tokens (the adapter's input)", 0), ("LM tokens (after the adapter)", 1)):
        clf = LogisticRegression(max_iter=300).fit(data["train"][j], train_y)
        cat, col = scores(clf.predict(data["val"][j][on_object]))
        result[name] = {"category_accuracy": cat, "colour_accuracy": col}
        table.append([name, cat, col])
    cat, col = scores(np.full(int(on_object.sum()), majority))
    result["majority"] = {"category_accuracy": cat, "colour_accuracy": col}
    table.append([f"majority category ({majority})", cat, col])
    print(f"{args.model}: per-token probe, fitted on train frames' tokens, scored on the {int(on_object.sum())} of "
          f"{len(val_y)} val tokens an object covers\n")
    print(markdown_table(["tokens", "category accuracy", "colour accuracy"], table))
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
