"""LocVLM's inputs beyond the instruction data: each split's frames, and the test split's items of every held-out
scoring (LocPred, NegPred and RevLoc on single-instance objects, the spatial questions, POPE's three negative
settings and the novel shapes, the world's image QA) with the training split's constant boxes and answer prior."""

from __future__ import annotations

import random
from collections import Counter
from typing import Any

import numpy as np

from pipeline.data.videos import WorldVideos
from pipeline.locvlm.data import IMAGE_QA_TYPES, Item, sample_items
from pipeline.locvlm.instructions import (
    Sample,
    cooccurrence,
    localisation_samples,
    novel_pope_items,
    pope_items,
    spatial_items,
)
from pipeline.locvlm.params import LocVLMConfig
from pipeline.locvlm.probe import best_constant_box


def split_frames(videos: list[dict[str, Any]], split: str, limit: int = 0) -> dict[str, list[int]]:
    """Each world video of `split`: its frames (the first `limit`; 0: all), by video id."""
    return {v["video_id"]: (v["frames"][:limit] if limit else v["frames"]) for v in videos
            if v["source"] == "world" and v["split"] == split}


def held_out_items(world_videos: list[dict[str, Any]], boxes: dict[tuple[str, int], list[dict[str, Any]]],
                   test_w: WorldVideos, train_w: WorldVideos, loc_samples: list[Sample], qa: list[dict[str, Any]],
                   cfg: LocVLMConfig, seed: int) -> tuple[dict[str, Any], list[Sample]]:
    """The items of every held-out scoring on cfg.eval_split, its videos cut to their first cfg.eval_frames frames
    (in `world_videos` too), beside them the training objects' mean and best constant boxes (`loc_samples`) and the
    training QA's right answers; and the split's LocPred objects (the probe's test set)."""
    test_frames = split_frames(world_videos, cfg.eval_split, cfg.eval_frames)
    test_videos = [v for v in world_videos if v["split"] == cfg.eval_split]
    for v in test_videos:
        v["frames"] = test_frames[v["video_id"]]
    held = localisation_samples(test_videos, boxes, cfg.codec, cfg.form, cfg.bins, random.Random(seed + 1), 1)
    co = cooccurrence(boxes)
    index = {vid: i for i, vid in enumerate(test_w.ids)}
    test = {"locpred": sample_items(test_w, [s for s in held if s.task == "locpred"]),
            "locpred_boxes": [s.box for s in held if s.task == "locpred"],
            "locpred_ids": [(s.video_id, s.frame, s.category) for s in held if s.task == "locpred"],
            "mean_train_box": np.mean([s.box for s in loc_samples if s.task == "locpred"], axis=0).tolist(),
            "best_train_box": best_constant_box(np.array([s.box for s in loc_samples if s.task == "locpred"])),
            "negpred": sample_items(test_w, [s for s in held if s.task == "negpred"]),
            "revloc": sample_items(test_w, [s for s in held if s.task == "revloc"]),
            "spatial": [(Item(index[s.video_id], s.frame, s.prompt, "", "spatial"), s)
                        for s in spatial_items(test_videos, boxes)],
            "pope": {setting: [(Item(index[v], f, q, "", "pope"), a) for v, f, q, a in
                               pope_items(test_videos, boxes, setting, random.Random(seed + 2), co)]
                     for setting in ("random", "popular", "adversarial")}}
    train_ids = set(train_w.ids)  # the training QA's right answers: the training-prior predictor of the QA scores
    test["answer_prior"] = Counter(q["candidates"][q["answer_idx"]] for q in qa if q["video_id"] in train_ids)
    test["vqa"] = [(Item(index[q["video_id"]], f, q["question"], "", q["qtype"]), q) for q in qa
                   if q["qtype"] in IMAGE_QA_TYPES and q["video_id"] in index for f in test_frames[q["video_id"]]]
    if cfg.novel_shapes:
        test["pope"]["novel"] = [(Item(index[v], f, q, "", "pope"), a) for v, f, q, a in
                                 novel_pope_items(test_videos, boxes, cfg.novel_shapes, random.Random(seed + 5))]
    return test, [s for s in held if s.task == "locpred"]
