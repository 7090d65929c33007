"""Why left / right stays at chance while LocPred localises: each arm of a kept LocVLM folder on the world's
left / right questions, by the likelihood of "left." against "right.": the training QA's own spatial questions on
training frames (did stage 2 fit them?), and §4.5.5's direct questions in the training QA's phrasing on training and
val frames; beside them the side read off the arm's own LocPred boxes of the question's two objects (does the
model's localisation hold the answer?), and the majority class. Training and val frames only (no test frame).

    python bench/locvlm_spatial_reading.py --model models/locvlm --world data/locvlm_world --boxes data/boxes
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.data.boxes import read_boxes
from pipeline.data.videos import WorldVideos
from pipeline.io import read_table
from pipeline.locvlm.codecs import decode_box
from pipeline.locvlm.data import Item, pixels
from pipeline.locvlm.evaluate import likelihood_pick
from pipeline.locvlm.instructions import frame_boxes, spatial_items
from pipeline.locvlm.modeling_locvlm import LocVLM
from pipeline.locvlm.templates import LOC_QUESTIONS, REPR
from pipeline.report import markdown_table

SIDES = ["left.", "right."]


def majority(targets: list[str]) -> float | None:
    """The share of the most frequent target: the majority-class predictor's accuracy."""
    return max(targets.count(t) for t in set(targets)) / len(targets) if targets else None


def likelihood_accuracy(model: LocVLM, world: WorldVideos, items: list[Item], targets: list[str]) -> float | None:
    if not items:
        return None
    picks = [likelihood_pick(model, world, it, SIDES).rstrip(".") for it in items]
    return float(np.mean([p == t for p, t in zip(picks, targets, strict=True)]))


@torch.no_grad()
def locpred_side_accuracy(model: LocVLM, world: WorldVideos, frames: list[tuple[str, int]], boxes: dict,
                          codec: str, bins: int, max_new_tokens: int) -> dict[str, float]:
    """§4.5.5's direct pairs of each frame (objects on opposite halves), answered from the model's LocPred boxes:
    b is left of a when b's predicted centre is; an unparsable box answers nothing. With it, the pairs' mean
    horizontal centre distance, predicted and true (boxes of one frame's objects that sit together tell no side)."""
    index = {vid: i for i, vid in enumerate(world.ids)}
    size = int(world.frames.shape[3])
    question = LOC_QUESTIONS[0]  # one fixed wording of the five
    correct, apart, true_apart = [], [], []
    for vid, f in frames:
        rows = boxes[(vid, f)]
        names = sorted(r["category"] for r in rows)
        seen = pixels(world, [Item(index[vid], f, "", "", "locpred")] * len(names))
        said = model.generate(seen, [question.format(category=n, repr=REPR["box"]) for n in names], max_new_tokens)
        centre: dict[str, float | None] = {}
        for n, a in zip(names, said, strict=True):
            try:
                x1, _, x2, _ = decode_box(a, size, size, codec, bins)
                centre[n] = (x1 + x2) / 2
            except ValueError:
                centre[n] = None
        truth = {r["category"]: (r["x1"] + r["x2"]) / 2 for r in rows}
        for a in names:
            for b in names:
                if a != b and (truth[a] < size / 2) != (truth[b] < size / 2):
                    both = centre[a] is not None and centre[b] is not None
                    correct.append(both and (centre[b] < centre[a]) == (truth[b] < truth[a]))
                    true_apart.append(abs(truth[b] - truth[a]))
                    if both:
                        apart.append(abs(centre[b] - centre[a]))
    return {"direct_from_locpred": float(np.mean(correct)) if correct else float("nan"), "locpred_pairs": len(correct),
            "predicted_dx_px": float(np.mean(apart)) if apart else float("nan"),
            "true_dx_px": float(np.mean(true_apart)) if true_apart else float("nan")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=Path("models/locvlm"), help="the stage's model folder")
    ap.add_argument("--world", type=Path, default=Path("data/locvlm_world"))
    ap.add_argument("--boxes", type=Path, default=Path("data/boxes"))
    ap.add_argument("--codec", default="ivb")
    ap.add_argument("--bins", type=int, default=0, help="coordinate bins; 0: the frame side (locvlm.bins null)")
    ap.add_argument("--videos", type=int, default=300, help="at most this many videos a split (their first boxed "
                    "frame each)")
    ap.add_argument("--max-new-tokens", type=int, default=24)
    ap.add_argument("--out", type=Path, default=None, help="write the table's numbers as JSON here")
    args = ap.parse_args()
    rows, videos = read_boxes(args.boxes)
    boxes = frame_boxes(r for r in rows if r["source"] == "world")
    qa = read_table(args.world / "qa.parquet", "qa").to_pylist()
    arms = {arm: LocVLM.from_pretrained(args.model / arm).eval() for arm in ("baseline", "locvlm")}
    out: dict[str, Any] = {}
    table = []
    for split in ("train", "val"):
        world = WorldVideos.load(args.world, (split,))
        index = {vid: i for i, vid in enumerate(world.ids)}
        bins = args.bins or int(world.frames.shape[3])
        chosen = [dict(v, frames=v["frames"][:1]) for v in videos
                  if v["source"] == "world" and v["split"] == split and v["video_id"] in index][:args.videos]
        first = {v["video_id"]: v["frames"][0] for v in chosen if v["frames"]}
        # the training QA's spatial questions, on each video's first boxed frame (what stage 2 trained on)
        own = [q for q in qa if q["qtype"] == "spatial" and q["video_id"] in first]
        own_items = [Item(index[q["video_id"]], first[q["video_id"]], q["question"], "", "spatial") for q in own]
        own_targets = [q["candidates"][q["answer_idx"]] for q in own]
        direct = [s for s in spatial_items(chosen, boxes) if not s.in_context and s.phrasing == "training"]
        direct_items = [Item(index[s.video_id], s.frame, s.prompt, "", "spatial") for s in direct]
        direct_targets = [s.target for s in direct]
        frames = sorted({(s.video_id, s.frame) for s in direct})
        for arm, model in arms.items():
            row = {"training_qa_items": len(own), "direct_items": len(direct),
                   "training_qa_likelihood": likelihood_accuracy(model, world, own_items, own_targets),
                   "training_qa_majority": majority(own_targets),
                   "direct_likelihood": likelihood_accuracy(model, world, direct_items, direct_targets),
                   "direct_majority": majority(direct_targets)}
            if arm == "locvlm":
                row |= locpred_side_accuracy(model, world, frames, boxes, args.codec, bins, args.max_new_tokens)
            out[f"{split}/{arm}"] = row
            table.append([split, arm, row["training_qa_items"], row["training_qa_likelihood"],
                          row["training_qa_majority"], row["direct_items"], row["direct_likelihood"],
                          row.get("direct_from_locpred", ""), row["direct_majority"], row.get("predicted_dx_px", ""),
                          row.get("true_dx_px", "")])
    print(markdown_table(["split", "arm", "training QA items", "likelihood acc.", "majority", "direct items",
                          "likelihood acc.", "from own LocPred boxes", "majority", "LocPred |dx| px",
                          "true |dx| px"], table))
    if args.out:
        args.out.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
