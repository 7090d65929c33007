"""LocVLM's fixture data on the shapes world: the LM pre-training corpus, stage 1's frame captions, the ordinary
image QA both arms share, and the batches (frames from data/world, texts built here)."""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from pipeline.data.videos import WorldVideos, scene_caption, to_float
from pipeline.locvlm.instructions import FLIP_LR, FLIP_UD, POPE_QUESTION, Sample
from pipeline.locvlm.modeling_locvlm import CAPTION_QUESTION, prompt_text


@dataclass(frozen=True)
class Item:
    """One training or evaluation text pair on one frame: world video index, frame, question, answer."""

    video: int
    frame: int
    question: str
    answer: str
    task: str
    flip: int = 0  # pipeline.locvlm.instructions.FLIP_LR | FLIP_UD: the frame as the model sees it


def caption_items(world: WorldVideos, frames: dict[str, list[int]]) -> list[Item]:
    """Stage 1: every annotated frame described by the objects visible in it (the world's exact objects)."""
    return [Item(i, f, CAPTION_QUESTION, scene_caption(world.objects[i][f]) + ".", "caption")
            for i, vid in enumerate(world.ids) for f in frames.get(vid, [])]


IMAGE_QA_TYPES = ("static", "spatial", "presence")  # the world's questions one frame can answer (not motion)


def qa_items(world: WorldVideos, qa: Sequence[dict[str, Any]], frames: dict[str, list[int]],
             absent: dict[str, list[str]], rng: random.Random) -> list[Item]:
    """Ordinary image QA, the baseline instruction data of both arms: the world's static, spatial and presence
    questions on each annotated frame whose objects all stay visible, answered with the right candidate; and a
    yes / no presence question per frame (one present object, one absent), as VQA data carries."""
    index = {vid: i for i, vid in enumerate(world.ids)}
    by_video: dict[str, list[dict[str, Any]]] = {}
    for q in qa:
        if q["qtype"] in IMAGE_QA_TYPES and q["video_id"] in index:
            by_video.setdefault(q["video_id"], []).append(q)
    out = []
    for vid, fs in frames.items():
        if vid not in index:
            continue
        i = index[vid]
        for f in fs:
            for q in by_video.get(vid, []):
                out.append(Item(i, f, q["question"], q["candidates"][q["answer_idx"]] + ".", "qa"))
            names = [f"{o['color']} {o['category']}" for o in world.objects[i][f]]
            if names:
                out.append(Item(i, f, POPE_QUESTION.format(category=rng.choice(names)), "Yes.", "qa"))
            if absent.get(vid):
                out.append(Item(i, f, POPE_QUESTION.format(category=rng.choice(absent[vid])), "No.", "qa"))
    return out


def sample_items(world: WorldVideos, samples: Sequence[Sample]) -> list[Item]:
    index = {vid: i for i, vid in enumerate(world.ids)}
    return [Item(index[s.video_id], s.frame, s.question, s.answer, s.task, s.flip) for s in samples
            if s.video_id in index]


def text_corpus(items: Sequence[Item], world: WorldVideos) -> list[str]:
    """LM pre-training text (fixture only): every training question and answer as one conversation, and the
    videos' captions."""
    return [f"{prompt_text(it.question)} {it.answer}" for it in items] + [c + "." for c in world.captions]


def frame(world: WorldVideos, item: Item) -> np.ndarray:
    """The item's frame (H, W, 3) as the model sees it: flipped left-right and / or upside down by `item.flip`."""
    f = world.frames[item.video, item.frame]
    return f[::-1 if item.flip & FLIP_UD else 1, ::-1 if item.flip & FLIP_LR else 1]


def pixels(world: WorldVideos, items: Sequence[Item]) -> torch.Tensor:
    """(B, 3, H, W) in [0, 1]."""
    return to_float(np.stack([frame(world, it) for it in items]))


def item_batch_fn(world: WorldVideos, items: Sequence[Item], batch_size: int,
                  extra: Sequence[Item] = (), extra_size: int = 0) -> Callable[[int, torch.Generator], dict]:
    """Random items from the step's generator; `extra` (the localisation arm's objectives) are drawn from a
    second generator seeded by the step, so both arms see identical baseline items at every step."""

    def batch(step: int, g: torch.Generator) -> dict[str, Any]:
        picked = [items[i] for i in torch.randint(0, len(items), (batch_size,), generator=g).tolist()]
        if extra and extra_size:
            g2 = torch.Generator().manual_seed(1_000_003 * (step + 1))
            picked += [extra[i] for i in torch.randint(0, len(extra), (extra_size,), generator=g2).tolist()]
        return {"pixels": pixels(world, picked), "questions": [it.question for it in picked],
                "answers": [it.answer for it in picked]}

    return batch


def text_batch_fn(texts: Sequence[str], tokenizer: Any, batch_size: int, max_length: int
                  ) -> Callable[[int, torch.Generator], dict]:
    """LM pre-training batches: padded token ids with the pads out of the loss."""

    def batch(step: int, g: torch.Generator) -> dict[str, torch.Tensor]:
        picked = [texts[i] for i in torch.randint(0, len(texts), (batch_size,), generator=g).tolist()]
        enc = tokenizer([t + tokenizer.eos_token for t in picked], padding=True, truncation=True,
                        max_length=max_length, return_tensors="pt")
        labels = enc["input_ids"].masked_fill(enc["attention_mask"] == 0, -100)
        return {"input_ids": enc["input_ids"], "attention_mask": enc["attention_mask"], "labels": labels}

    return batch


# --- videos (§4.5.4) ----------------------------------------------------------------------------------------------

def video_qa_items(world: WorldVideos, qa: Sequence[dict[str, Any]]) -> list[Item]:
    """Every world QA item of these videos (motion included) with its answer; frame −1: the whole video."""
    index = {vid: i for i, vid in enumerate(world.ids)}
    return [Item(index[q["video_id"]], -1, q["question"], q["candidates"][q["answer_idx"]] + ".", q["qtype"])
            for q in qa if q["video_id"] in index]


def video_location_items(world: WorldVideos, videos: Sequence[dict[str, Any]], codec: str, form: str, bins: int,
                         rng: random.Random, negatives: int = 1) -> list[Item]:
    """LocPred and RevLoc of each video's static objects at their mean box, NegPred of absent categories (§4.5.4)."""
    from pipeline.locvlm.instructions import location_text
    from pipeline.locvlm.templates import locpred, negpred, revloc

    index = {vid: i for i, vid in enumerate(world.ids)}
    out = []
    for v in videos:
        if v["video_id"] not in index:
            continue
        i = index[v["video_id"]]
        for category, box in zip(v["static"], v["static_boxes"], strict=True):
            loc = location_text(box, v["width"], v["height"], codec, form, bins)
            out.append(Item(i, -1, *locpred(category, loc, form, rng), "locpred"))
            out.append(Item(i, -1, *revloc(category, loc, rng), "revloc"))
        for category in rng.sample(list(v["absent"]), min(negatives, len(v["absent"]))):
            out.append(Item(i, -1, *negpred(category, form, rng), "negpred"))
    return out


def video_pixels(world: WorldVideos, items: Sequence[Item], frames: int) -> torch.Tensor:
    """(B, n_f, 3, H, W) in [0, 1]: n_f uniformly spaced frames of each item's video."""
    t = world.frames.shape[1]
    idx = np.unique(np.round(np.linspace(0, t - 1, min(frames, t))).astype(int))
    return to_float(np.stack([world.frames[it.video][idx] for it in items]))


def video_batch_fn(world: WorldVideos, items: Sequence[Item], batch_size: int, frames: int
                   ) -> Callable[[int, torch.Generator], dict]:
    def batch(step: int, g: torch.Generator) -> dict[str, Any]:
        picked = [items[i] for i in torch.randint(0, len(items), (batch_size,), generator=g).tolist()]
        return {"pixels": video_pixels(world, picked, frames), "questions": [it.question for it in picked],
                "answers": [it.answer for it in picked]}

    return batch
