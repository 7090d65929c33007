"""The constant LocPred answers on a world's held-out objects: the mean training box (the stage's first trivial
predictor) and the best constant box (`probe.best_constant_box`, the box of highest mean IoU on the training
objects), on the items the stage scores (the single-instance objects of each video's first `--eval-frames` boxed
frames). No model: a LocPred IoU below the best constant box's localises nothing a fixed answer does not.

    python bench/locvlm_constant_box.py --boxes data/boxes --split val --eval-frames 3 --out /tmp/constant.json
"""

from __future__ import annotations

import argparse
import json
import random
from pathlib import Path

import numpy as np

from pipeline.boxes.detect import box_iou
from pipeline.data.boxes import read_boxes
from pipeline.locvlm.instructions import frame_boxes, localisation_samples
from pipeline.locvlm.probe import best_constant_box
from pipeline.report import markdown_table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--boxes", type=Path, default=Path("data/boxes"))
    ap.add_argument("--split", default="val", help="the held-out split scored; a constant answer involves no "
                    "model and no choice, so it may also be a kept test run's split, beside that run's claim")
    ap.add_argument("--eval-frames", type=int, default=3, help="boxed frames a held-out video (locvlm.eval_frames)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    rows, videos = read_boxes(args.boxes)
    boxes = frame_boxes(r for r in rows if r["source"] == "world")
    world = [v for v in videos if v["source"] == "world"]

    def locpred_boxes(vs: list[dict], seed: int) -> list[list[float]]:  # the stage's draws: seed, seed + 1
        return [s.box for s in localisation_samples(vs, boxes, "ivb", "box", 64, random.Random(seed), 1)
                if s.task == "locpred"]

    train = locpred_boxes([v for v in world if v["split"] == "train"], 0)
    held = locpred_boxes([dict(v, frames=v["frames"][:args.eval_frames]) for v in world
                          if v["split"] == args.split], 1)
    if not train or not held:
        raise SystemExit(f"{args.boxes}: no LocPred objects on train or {args.split}; rerun `dvc repro boxes`")
    mean, best = np.mean(train, axis=0).tolist(), best_constant_box(np.array(train))
    out = {"boxes": str(args.boxes), "split": args.split, "eval_frames": args.eval_frames,
           "train_objects": len(train), "items": len(held), "mean_box": mean, "best_box": best,
           "mean_box_iou": float(np.mean([box_iou(mean, b) for b in held])),
           "best_box_iou": float(np.mean([box_iou(best, b) for b in held])),
           "best_box_train_iou": float(np.mean([box_iou(best, b) for b in train]))}
    print(markdown_table(["constant answer", "box (px)", f"IoU on {len(held)} {args.split} objects"],
                         [["mean training box", [round(v, 1) for v in mean], out["mean_box_iou"]],
                          ["best constant box", best, out["best_box_iou"]]]))
    if args.out:
        args.out.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
