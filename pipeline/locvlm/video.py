"""LocVLM's video stage (§4.2.5, Table 4.11): Vid-B (the adapter trained on video QA) and Vid-B+ (adapter and LM,
the static-object objectives added), both from the LocVLM arm's image model; scored on held-out video QA, each
video pooled over a few frames, and on Table 4.7's absent actions (the Hal-Act analog)."""

from __future__ import annotations

import copy
import random
from collections import Counter
from pathlib import Path
from typing import Any

from pipeline.data.videos import WorldVideos
from pipeline.data.world_qa import CAPTION_VERBS
from pipeline.likelihood import Reduction
from pipeline.locvlm.data import Item, video_batch_fn, video_location_items, video_pixels, video_qa_items
from pipeline.locvlm.evaluate import qa_scores, yes_no_scores
from pipeline.locvlm.instructions import action_items
from pipeline.locvlm.modeling_locvlm import LocVLM
from pipeline.locvlm.params import LocVLMConfig
from pipeline.locvlm.training import fit_phase, set_trainable


def video_qa_accuracy(model: LocVLM, world: WorldVideos, qa: list[dict[str, Any]], frames: int,
                      prior: Counter | None = None, *, reduction: Reduction = "mean") -> dict[str, Any]:
    """Held-out video QA (the world's 5-way items, motion included), each video pooled over `frames` frames."""
    model.eval()
    index = {vid: i for i, vid in enumerate(world.ids)}
    return qa_scores(model, [video_pixels(world, [Item(index[q["video_id"]], -1, "", "", "")], frames) for q in qa],
                     qa, prior, reduction=reduction)


ACTION_VERBS = {m: CAPTION_VERBS[m] for m in ("move left", "move right", "move up", "move down", "grow", "shrink",
                                              "rotate")}  # motions one object alone shows


def absent_action_scores(model: LocVLM, world: WorldVideos, actions: list[tuple[int, str, str]], frames: int,
                         cfg: LocVLMConfig) -> dict[str, Any]:
    """Table 4.7's Hal-Act analog: "Is there an object that <verb> in the video?" for the video's motion and one
    absent from it, by generation and by likelihood (POPE's metrics)."""
    model.eval()
    items = [Item(i, -1, q, "", "action") for i, q, _ in actions]
    return yes_no_scores(model, world, items, [a for *_, a in actions], cfg, batch=16, frames=frames)[0]


def video_stage(models: dict[str, LocVLM], train_w: WorldVideos, test_w: WorldVideos, qa: list[dict[str, Any]],
                world_videos: list[dict[str, Any]], prior: Counter, cfg: LocVLMConfig, seed: int, ckpt_dir: Path,
                live: Path, dev: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """Vid-B and Vid-B+ trained from `models["locvlm"]` (each added to `models` under its name) on the training
    videos; returns the report's rows (video QA of the image model and of both, `prior` the training QA's right
    answers; the absent actions; the data's sizes) and the two phases' training rows."""
    video: dict[str, Any] = {}
    training: dict[str, Any] = {}
    n_f, test_ids = cfg.video.frames, set(test_w.ids)
    vqa = video_qa_items(train_w, qa)
    vloc = video_location_items(train_w, [v for v in world_videos if v["split"] == "train"], cfg.codec,
                                cfg.form, cfg.bins, random.Random(seed + 3), cfg.negatives)
    held_qa = [q for q in qa if q["video_id"] in test_ids]
    video["image_model"] = video_qa_accuracy(models["locvlm"], test_w, held_qa, n_f, prior, reduction=cfg.likelihood)
    for name, items, lm in (("vid_b", vqa, False), ("vid_b_plus", vqa + vloc, True)):
        m = copy.deepcopy(models["locvlm"])
        set_trainable(m, adapter=True, lm=lm)
        training[name] = fit_phase(m, video_batch_fn(train_w, items, cfg.video.train.batch_size, n_f),
                                   cfg.video.train, seed, name, ckpt_dir, live,
                                   {"video": name, "items": len(items), "frames": n_f}, dev)
        m.cpu()
        video[name] = video_qa_accuracy(m, test_w, held_qa, n_f, prior, reduction=cfg.likelihood)
        models[name] = m
    actions = action_items(test_w.motions, ACTION_VERBS, random.Random(seed + 6))
    video["absent_actions"] = {name: absent_action_scores(models[key], test_w, actions, n_f, cfg)
                               for name, key in (("image_model", "locvlm"), ("vid_b", "vid_b"),
                                                 ("vid_b_plus", "vid_b_plus"))}
    video["data"] = {"video_qa_items": len(vqa), "static_object_items": len(vloc), "frames": n_f,
                     "action_items": len(actions)}
    return video, training
