"""Where the vision tower keeps position, layer by layer, before any LocVLM training (issue: visual tokens with
position; val selects the layer): for the tower's output of each block and its final tokens,

- token → cell: a ridge from one patch token (d numbers) to its own grid cell (row, col), fitted on training frames'
  tokens and scored on val frames' tokens as the mean error in cells (the grid's centre cell for every token: the
  trivial predictor). The LM's attention can only read a token's position from its content (rotary positions
  rotate queries and keys, not the values it reads), so this is what an attention head can copy out;
- frame → box: the per-category ridge of pipeline/locvlm/probe.py from a frame's flattened tokens to each object's
  box on the boxes stage's objects, fitted on training frames, its strength picked and scored on val frames (the
  pick makes it a little optimistic, alike for every row), beside the mean training box and the same ridge on the
  frame's pixels.

    # on the outputs of `make quality STAGES="world itp boxes"` (data/world, data/boxes, models/itp):
    python bench/locvlm_position.py
"""

from __future__ import annotations

import argparse
import json
import random
from pathlib import Path

import numpy as np
import torch

from pipeline.boxes.detect import box_iou
from pipeline.data.boxes import read_boxes
from pipeline.data.videos import WorldVideos, to_float
from pipeline.itp.modeling_itp import ImageTower
from pipeline.locvlm.instructions import frame_boxes, localisation_samples
from pipeline.locvlm.modeling_locvlm import TowerTokens
from pipeline.locvlm.probe import LAMBDAS, as_box, ridge_fit
from pipeline.report import markdown_table

SPLITS = ("train", "val")


def objects(boxes_dir: Path, world: dict[str, WorldVideos]) -> dict[str, list[tuple[int, int, str, np.ndarray]]]:
    """Per split: (video index, frame, category, box in [0, 1]) of every single-instance object (LocPred's)."""
    rows, videos = read_boxes(boxes_dir)
    boxed = frame_boxes(r for r in rows if r["source"] == "world")
    out = {}
    for split in SPLITS:
        w = world[split]
        index = {vid: i for i, vid in enumerate(w.ids)}
        side = float(w.frames.shape[2])
        picked = [v for v in videos if v["source"] == "world" and v["split"] == split]
        samples = localisation_samples(picked, boxed, "ivb", "box", int(side), random.Random(0), 0, revloc_on=False)
        out[split] = [(index[s.video_id], s.frame, s.category, np.asarray(s.box, float) / side)
                      for s in samples if s.task == "locpred"]
    return out


@torch.no_grad()
def tokens(tower: ImageTower, layer: int | None, frames: np.ndarray, batch: int = 64) -> np.ndarray:
    """(n, H, W, 3) uint8 -> (n, N, d) patch tokens of `layer` (None: the final tokens)."""
    net = TowerTokens(tower, layer).eval()
    return np.concatenate([net(to_float(frames[i:i + batch])).numpy() for i in range(0, len(frames), batch)])


def cell_error(feats: dict[str, np.ndarray], rng: np.random.Generator, per_split: int = 20_000) -> dict[str, float]:
    """Token → its own grid cell: ridge fitted on training tokens, mean |error| in cells on val tokens."""
    side = int(round(feats["train"].shape[1] ** 0.5))
    cells = np.stack(np.divmod(np.arange(side * side), side), 1).astype(float)  # (row, col) of each token

    def draw(split: str) -> tuple[np.ndarray, np.ndarray]:
        x = feats[split].reshape(-1, feats[split].shape[-1])
        y = np.tile(cells, (len(feats[split]), 1))
        keep = rng.choice(len(x), min(per_split, len(x)), replace=False)
        return x[keep], y[keep]

    (xt, yt), (xv, yv) = draw("train"), draw("val")
    xt1, xv1 = np.c_[xt, np.ones(len(xt))], np.c_[xv, np.ones(len(xv))]  # primal ridge: few features, many rows
    w = np.linalg.solve(xt1.T @ xt1 + 1e-3 * len(xt1) * np.eye(xt1.shape[1]), xt1.T @ yt)
    err = np.abs(np.clip(xv1 @ w, 0, side - 1) - yv).mean()
    return {"cell_error": float(err), "centre_cell_error": float(np.abs((side - 1) / 2 - yv).mean())}


def box_iou_val(feats: dict[str, np.ndarray], objs: dict[str, list[tuple[int, int, str, np.ndarray]]]
                ) -> float:
    """The per-category ridge frame → box (pipeline/locvlm/probe.py's), its strength picked on val; val IoU."""
    mean_box = np.mean([o[3] for o in objs["train"]], 0)
    best = 0.0
    for lam in LAMBDAS:
        ious = []
        for c in sorted({o[2] for o in objs["val"]}):
            fit_rows = [i for i, o in enumerate(objs["train"]) if o[2] == c]
            rows = [i for i, o in enumerate(objs["val"]) if o[2] == c]
            if len(fit_rows) >= 2:
                w, b = ridge_fit(feats["train"][fit_rows], np.stack([objs["train"][i][3] for i in fit_rows]), lam)
                pred = feats["val"][rows] @ w + b
            else:
                pred = np.tile(mean_box, (len(rows), 1))
            ious += [box_iou(as_box(p), objs["val"][i][3].tolist()) for p, i in zip(pred, rows, strict=True)]
        best = max(best, float(np.mean(ious)))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--world", type=Path, default=Path("data/world"))
    ap.add_argument("--boxes", type=Path, default=Path("data/boxes"))
    ap.add_argument("--tower", type=Path, default=Path("models/itp"))
    ap.add_argument("--out", type=Path, default=None, help="a JSON file for the table's numbers")
    args = ap.parse_args()
    torch.manual_seed(0)
    world = {s: WorldVideos.load(args.world, (s,)) for s in SPLITS}
    objs = objects(args.boxes, world)
    tower = ImageTower.from_pretrained(args.tower).eval()
    blocks = len(tower.visual.transformer.resblocks)
    frames = {s: world[s].frames[[o[0] for o in objs[s]], [o[1] for o in objs[s]]] for s in SPLITS}
    mean_box = np.mean([o[3] for o in objs["train"]], 0)
    prior = float(np.mean([box_iou(mean_box.tolist(), o[3].tolist()) for o in objs["val"]]))
    rng = np.random.default_rng(0)
    rows, out = [], {"objects": {s: len(objs[s]) for s in SPLITS}, "mean_box_val_iou": prior, "layers": {}}
    small = {s: frames[s][:, ::2, ::2].reshape(len(frames[s]), -1).astype(float) / 255 for s in SPLITS}
    pix = box_iou_val(small, objs)
    for layer in [*range(blocks), None]:
        name = f"block {layer} ({layer - blocks})" if layer is not None else "final (after LayerNorm)"
        feats = {s: tokens(tower, layer, frames[s]) for s in SPLITS}
        cell = cell_error(feats, rng)
        iou = box_iou_val({s: f.reshape(len(f), -1) for s, f in feats.items()}, objs)
        out["layers"][name] = {**cell, "box_probe_val_iou": iou}
        rows.append([name, cell["cell_error"], cell["centre_cell_error"], iou, prior, pix])
        print(f"{name}: cell error {cell['cell_error']:.2f}, box probe {iou:.3f}", flush=True)
    out["pixels_box_probe_val_iou"] = pix
    print(f"\nThe tower's tokens on the world's val frames ({out['objects']['val']} objects; ridges fitted on "
          f"{out['objects']['train']} training objects)\n")
    print(markdown_table(["tokens", "token → cell: error (cells)", "centre cell (trivial)", "frame → box: val IoU",
                          "mean training box", "same ridge on the pixels (32 × 32)"], rows))
    if args.out:
        args.out.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
