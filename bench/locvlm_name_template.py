"""Does a LocPred answer follow the object the question names, or the question's wording? A trained LocVLM folder
is asked LocPred about every single-instance object of the world's val frames that hold two or more, each in all
five §4.5.2 question templates (greedy answers). Rows:

- named IoU: the answer against the named object's box; other-object IoU: its best IoU with another object of the
  frame; "another object's box": the share of answers nearer another object than the named one (IoU > 0.3 with it).
- same template, different objects: the mean IoU between the answers for two objects of one frame. A model that
  reads the name gives their true boxes' mean IoU (beside it); one that ignores it gives the same box, IoU near 1.
- same object, different templates: the mean IoU between the answers for one object under two templates. A model
  that reads the name gives near 1.

Val frames only; the world's exact boxes ("world" source) as the truth.

    python bench/locvlm_name_template.py --model DIR/models/locvlm --world data/world --boxes data/boxes
"""

from __future__ import annotations

import argparse
import itertools
import json
from collections import Counter
from pathlib import Path

import numpy as np

from pipeline.boxes.detect import box_iou
from pipeline.data.boxes import read_boxes
from pipeline.data.videos import WorldVideos
from pipeline.locvlm.codecs import decode_box
from pipeline.locvlm.data import Item
from pipeline.locvlm.evaluate import generate_all
from pipeline.locvlm.instructions import frame_boxes
from pipeline.locvlm.modeling_locvlm import LocVLM
from pipeline.locvlm.params import LocVLMConfig
from pipeline.locvlm.templates import LOC_QUESTIONS, REPR
from pipeline.report import markdown_table

SPLIT, NEAR = "val", 0.3


def answer_box(text: str, side: int, codec: str, bins: int) -> tuple[float, ...] | None:
    try:
        return tuple(decode_box(text, side, side, codec, bins))
    except ValueError:
        return None


def pair_iou(boxes: list[tuple[float, ...] | None]) -> list[float]:
    """IoU of every pair of parsed boxes (a pair with an unparsed one is left out)."""
    return [box_iou(a, b) for a, b in itertools.combinations(boxes, 2) if a is not None and b is not None]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, required=True, help="a LocVLM folder (models/locvlm/locvlm)")
    ap.add_argument("--world", type=Path, default=Path("data/world"))
    ap.add_argument("--boxes", type=Path, default=Path("data/boxes"))
    ap.add_argument("--codec", default="ivb")
    ap.add_argument("--bins", type=int, default=None, help="the model's locvlm.bins (default: the frame side)")
    ap.add_argument("--frames", type=int, default=1, help="annotated frames a val video contributes")
    ap.add_argument("--out", type=Path, default=None, help="write the numbers as JSON here")
    args = ap.parse_args()
    model = LocVLM.from_pretrained(args.model).eval()
    rows, videos = read_boxes(args.boxes)
    boxes = frame_boxes(r for r in rows if r["source"] == "world")
    world = WorldVideos.load(args.world, (SPLIT,))
    side = int(world.frames.shape[2])
    cfg = LocVLMConfig(codec=args.codec, bins=args.bins)
    index = {vid: i for i, vid in enumerate(world.ids)}
    frames = []  # (video index, frame, [(category, box)]) with >= 2 single-instance objects
    for v in videos:
        if v["source"] != "world" or v["split"] != SPLIT or v["video_id"] not in index:
            continue
        for f in v["frames"][:args.frames]:
            here = boxes.get((v["video_id"], f), [])
            once = Counter(r["category"] for r in here)
            objs = [(r["category"], (r["x1"], r["y1"], r["x2"], r["y2"])) for r in here if once[r["category"]] == 1]
            if len(objs) >= 2:
                frames.append((index[v["video_id"]], f, objs))
    items = [Item(vi, f, t.format(category=c, repr=REPR["box"]), "", "locpred")
             for vi, f, objs in frames for c, _ in objs for t in LOC_QUESTIONS]
    answers = iter(answer_box(a, side, args.codec, cfg.bins_for(side)) for a in generate_all(model, world, items, cfg))
    named, other, nearer, same_t, truth_t, same_o = [], [], [], [], [], []
    for _vi, _f, objs in frames:
        got = [[next(answers) for _ in LOC_QUESTIONS] for _ in objs]  # [object][template]
        for k, (_, box) in enumerate(objs):
            for a in got[k]:
                if a is None:
                    named.append(0.0)
                    other.append(0.0)
                    nearer.append(False)
                    continue
                best_other = max(box_iou(a, b) for j, (_, b) in enumerate(objs) if j != k)
                named.append(box_iou(a, box))
                other.append(best_other)
                nearer.append(best_other > NEAR and best_other > named[-1])
            same_o += pair_iou(got[k])
        for t in range(len(LOC_QUESTIONS)):
            same_t += pair_iou([g[t] for g in got])
        truth_t += pair_iou([b for _, b in objs])
    result = {"frames": len(frames), "answers": len(items), "named_iou": float(np.mean(named)),
              "other_object_iou": float(np.mean(other)), "another_objects_box": float(np.mean(nearer)),
              "same_template_other_object_iou": float(np.mean(same_t)), "true_boxes_iou": float(np.mean(truth_t)),
              "same_object_other_template_iou": float(np.mean(same_o))}
    print(f"{args.model}: {len(items)} LocPred answers on {len(frames)} {SPLIT} frames with 2+ objects "
          f"(every object in all {len(LOC_QUESTIONS)} templates)\n")
    print(markdown_table(["measure", "ours", "a model that reads the name"], [
        ["IoU with the named object", result["named_iou"], "high"],
        ["best IoU with another object of the frame", result["other_object_iou"], "low"],
        [f"answers boxing another object (IoU > {NEAR}, above the named one's)", result["another_objects_box"], 0],
        ["same template, two objects of a frame: IoU between the answers", result["same_template_other_object_iou"],
         result["true_boxes_iou"]],
        ["same object, two templates: IoU between the answers", result["same_object_other_template_iou"], 1]]))
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
