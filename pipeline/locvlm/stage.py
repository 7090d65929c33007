"""Stage `locvlm`: a visual LLM on the shapes world (§4.2), the baseline arm (captions + ordinary QA) against the
LocVLM arm (the same data with LocPred / NegPred / RevLoc added, identical baseline items at every step), both from
one LM pre-training (fixture only) and one stage-1 adapter; scored on held-out videos by generation and by
likelihood over the candidate answers: LocPred parsing and IoU, NegPred, spatial reasoning direct and in context
(§4.5.5) and POPE-style hallucination under three negative settings."""

from __future__ import annotations

import copy
import random
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from pipeline.boxes.detect import box_iou
from pipeline.data.boxes import read_boxes
from pipeline.data.videos import WorldVideos, to_float
from pipeline.data.world_qa import CAPTION_VERBS
from pipeline.errors import ArtifactError
from pipeline.io import atomic_dir, check_replaceable, read_table
from pipeline.itp.modeling_itp import ImageTower
from pipeline.locvlm.codecs import decode_box, decode_point
from pipeline.locvlm.data import (
    IMAGE_QA_TYPES,
    Item,
    caption_items,
    item_batch_fn,
    pixels,
    qa_items,
    sample_items,
    text_batch_fn,
    text_corpus,
    video_batch_fn,
    video_location_items,
    video_pixels,
    video_qa_items,
)
from pipeline.locvlm.instructions import (
    POPE_QUESTION,
    Sample,
    SpatialItem,
    action_items,
    cooccurrence,
    flipped_samples,
    frame_boxes,
    keyword_correct,
    keyword_counts,
    localisation_samples,
    location_text,
    mentions,
    novel_pope_items,
    pope_items,
    pope_metrics,
    spatial_items,
    yes_or_no,
)
from pipeline.locvlm.meteor import WordNetSynonyms, load_synonyms, meteor
from pipeline.locvlm.modeling_locvlm import LocVLM
from pipeline.locvlm.params import LocVLMConfig
from pipeline.locvlm.probe import best_constant_box, box_probe, token_features
from pipeline.locvlm.report import (
    ClaimItems,
    interval95,
    locpred_claim_items,
    locvlm_claims,
    locvlm_markdown,
    locvlm_outcomes,
    qa_claim_items,
    qa_frame,
    write_examples,
)
from pipeline.locvlm.templates import PSEUDO_CAPTION_PROMPT, locpred, revloc
from pipeline.locvlm.tokenizer import train_tokenizer
from pipeline.report import write_report
from pipeline.report.outcomes import outcomes_path, write_outcomes
from pipeline.train import fit, to_device
from pipeline.train.device import resolve_device, set_deterministic

ARMS = ("baseline", "locvlm")
LOCATED = "It is located at"


def _frames(videos: list[dict[str, Any]], split: str, limit: int = 0) -> dict[str, list[int]]:
    return {v["video_id"]: (v["frames"][:limit] if limit else v["frames"]) for v in videos
            if v["source"] == "world" and v["split"] == split}


PROBE_BATCHES = 8  # a phase's fall is its loss on these fixed training batches before and after it


def _probe_loss(model: torch.nn.Module, loss_fn: Any, batches: list[Any], device: str) -> float:
    """Mean loss on fixed batches, in eval mode without gradients: a fall free of the steps' batch noise."""
    model.to(device).eval()
    with torch.no_grad():
        value = float(np.mean([float(loss_fn(model, to_device(b, torch.device(device)))["loss"]) for b in batches]))
    model.train()
    return value


def _fit(model: torch.nn.Module, batch_fn: Any, train: Any, seed: int, name: str, ckpt_dir: Path, live: Path,
         fingerprint: Any, device: str, lm_only: bool = False) -> dict[str, Any]:
    loss_fn = (lambda m, b: {"loss": m(**b).loss}) if lm_only else \
        (lambda m, b: {"loss": m(b["pixels"], b["questions"], b["answers"])})
    # the batches of steps past the last (fresh draws of the training items, the LocVLM arm's extra items too)
    probe = [batch_fn(train.steps + i, torch.Generator().manual_seed(10_000 + i)) for i in range(PROBE_BATCHES)]
    before = _probe_loss(model, loss_fn, probe, device)
    result = fit(model, batch_fn, loss_fn, train, seed=seed, ckpt_dir=ckpt_dir / name, live_dir=live / name,
                 desc=f"locvlm {name}", fingerprint=fingerprint, device=device)
    after = _probe_loss(result.model, loss_fn, probe, device)
    first, last = float(np.mean(result.losses[:5])), float(np.mean(result.losses[-5:]))
    return {"first_loss": first, "last_loss": last, "probe_before": before, "probe_after": after,
            "fall": 1 - after / before, "seconds": round(result.seconds, 1)}


def _trainable(model: LocVLM, adapter: bool, lm: bool) -> None:
    """In this order, since a LLaVA checkpoint's LM module holds its projector and vision tower too."""
    for p in model.lm.parameters():
        p.requires_grad_(lm)
    for p in model.adapter.parameters():
        p.requires_grad_(adapter)
    for p in model.vision.parameters():
        p.requires_grad_(False)  # the vision tower stays frozen in every stage (§4.2.1)


def stage2_batch_fn(cfg: LocVLMConfig, world: WorldVideos, base: list[Item], extra: list[Item]) -> Any:
    """Stage 2's batches: `stage2.batch_size` base items a step, and beside them (the LocVLM arm's) `extra`
    localisation items, `localisation_batch` of them (null: as many as the base items)."""
    size = (cfg.localisation_batch or cfg.stage2.batch_size) if extra else 0
    return item_batch_fn(world, base, cfg.stage2.batch_size, extra, size)


def generate_all(model: LocVLM, world: WorldVideos, items: list[Item], cfg: LocVLMConfig, batch: int = 32,
                 frames: int = 0, temperature: float = 0.0, seed: int = 0) -> list[str]:
    """The answers to `items`, about their frames, or with frames > 0 their videos pooled over that many frames;
    greedy, or sampled at `temperature` (each batch seeded `seed`, so a fixed seed gives the same answers)."""
    out = []
    for i in range(0, len(items), batch):
        chunk = items[i:i + batch]
        seen = video_pixels(world, chunk, frames) if frames else pixels(world, chunk)
        out += model.generate(seen, [it.question for it in chunk], cfg.max_new_tokens, temperature, seed)
    return out


def yes_no_scores(model: LocVLM, world: WorldVideos, items: list[Item], truth: list[str], cfg: LocVLMConfig,
                  batch: int = 32, frames: int = 0) -> tuple[dict[str, Any], list[float]]:
    """POPE's metrics (§4.3.4) of yes / no questions, by generation and by likelihood over "Yes." and "No.", and
    each question's outcome by generation (1 / 0: the measure the claims judge)."""
    gen = generate_all(model, world, items, cfg, batch, frames)
    lik = []
    for it in items:
        seen = video_pixels(world, [it], frames) if frames else pixels(world, [it])
        lik.append(["Yes.", "No."][int(model.candidate_nll(seen, it.question, ["Yes.", "No."]).argmin())])
    # the trivial predictors on the same items: a model that always says yes, or always no
    return ({"items": len(items), "generation": pope_metrics(gen, truth), "likelihood": pope_metrics(lik, truth),
             "always_yes": pope_metrics(["yes"] * len(truth), truth),
             "always_no": pope_metrics(["no"] * len(truth), truth)},
            [float(yes_or_no(a) == t) for a, t in zip(gen, truth, strict=True)])


SIDES = {"left": "right", "right": "left", "above": "below", "below": "above"}  # a target and the other side


def spatial_scores(model: LocVLM, world: WorldVideos, items: list[tuple[Item, Any]], cfg: LocVLMConfig
                   ) -> tuple[dict[str, Any], dict[str, list[float]]]:
    """§4.5.5 / §4.3.1: `accuracy` the keyword rule on cfg.spatial_samples answers sampled at cfg.temperature (the
    mean over items and samples, sample j seeded j); beside it greedy answers, the likelihood of "left." against
    "right.", and the majority class of the targets. Per question: `keyword`, the rule's mean over its samples,
    and `named`, the share of its samples naming either side (none at all: no usable answer)."""
    if not items:
        return {"items": 0}, {"keyword": [], "named": []}
    targets = [s.target for _, s in items]
    questions = [it for it, _ in items]
    sampled = [generate_all(model, world, questions, cfg, temperature=cfg.temperature, seed=j)
               for j in range(cfg.spatial_samples)]
    greedy = generate_all(model, world, questions, cfg)
    picks = [likelihood_pick(model, world, it, ["left.", "right."]).rstrip(".") for it in questions]

    def keyword(answers: list[str]) -> float:
        return float(np.mean([keyword_correct(a, t) for a, t in zip(answers, targets, strict=True)]))

    per_item = {"keyword": np.mean([[keyword_correct(a, t) for a, t in zip(answers, targets, strict=True)]
                                    for answers in sampled], axis=0).tolist(),
                "named": np.mean([[keyword_correct(a, t) or keyword_correct(a, SIDES[t])
                                   for a, t in zip(answers, targets, strict=True)] for answers in sampled],
                                 axis=0).tolist()}
    return {"items": len(items), "majority": max(targets.count(t) for t in set(targets)) / len(targets),
            "accuracy": float(np.mean([keyword(answers) for answers in sampled])), "samples": cfg.spatial_samples,
            "temperature": cfg.temperature, "greedy_accuracy": keyword(greedy),
            "likelihood_accuracy": float(np.mean([p == t for p, t in zip(picks, targets, strict=True)]))}, per_item


def likelihood_pick(model: LocVLM, world: WorldVideos, item: Item, candidates: list[str]) -> str:
    """The candidate answer of lowest mean token cross-entropy (§5.2's scoring, used for every closed question)."""
    nll = model.candidate_nll(pixels(world, [item]), item.question, candidates)
    return candidates[int(nll.argmin())]


def locpred_scores(model: LocVLM, world: WorldVideos, items: list[Item], boxes: list[Any], mean_box: list[float],
                   cfg: LocVLMConfig, best_box: list[float] | None = None
                   ) -> tuple[dict[str, Any], list[str], dict[str, list[float] | None]]:
    """LocPred by generation on `items` (their true `boxes`): parsed and templated shares, mean IoU (an unparsable
    answer scores 0) or, in the point form, the decoded centre's distance to the box's; beside it the trivial
    predictor, `mean_box` (the mean box of the training objects) for every question; and both boxes' best IoU with
    any object of the item's frame (`any_object_iou`: the items of a frame are its objects); with `best_box` (the
    constant box of highest mean IoU on the training objects, probe.best_constant_box) the same rows for it. Returns
    (scores, answers, per-object IoU of the answers — None in the point form —, of `mean_box` and of `best_box`)."""
    size = world.frames.shape[2]
    answers = generate_all(model, world, items, cfg)
    ious, errors, parsed, templated, anyone = [], [], 0, 0, []
    # the items of one frame are its single-instance objects: the best IoU with any of them tells a box of the
    # wrong object (the question's object not found) from a box of none
    on_frame: dict[tuple[int, int], list[Any]] = {}
    for it, box in zip(items, boxes, strict=True):
        on_frame.setdefault((it.video, it.frame), []).append(box)
    for a, box, it in zip(answers, boxes, items, strict=True):
        templated += a.startswith(LOCATED)
        try:
            got = decode_box(a, size, size, cfg.codec, cfg.bins) if cfg.form == "box" else \
                decode_point(a, size, size, cfg.codec, cfg.bins)
        except ValueError:
            ious.append(0.0)  # an unparsable answer locates nothing
            anyone.append(0.0)
            continue
        parsed += 1
        if cfg.form == "box":
            ious.append(box_iou(got, box))
            anyone.append(max(box_iou(got, b) for b in on_frame[(it.video, it.frame)]))
        else:  # the point form: distance of the decoded centre to the box's
            errors.append(float(np.hypot(got[0] - (box[0] + box[2]) / 2, got[1] - (box[1] + box[3]) / 2)))

    def constant(name: str, box: list[float]) -> dict[str, Any]:  # a constant answer's rows, `name`_iou and so on
        fixed = [box_iou(box, b) for b in boxes]
        anywhere = [max(box_iou(box, b) for b in on_frame[(it.video, it.frame)]) for it in items]
        per_object[name] = fixed
        return {f"{name}_iou": float(np.mean(fixed)) if fixed else None,
                f"{name}_any_object_iou": float(np.mean(anywhere)) if anywhere else None}

    per_object: dict[str, Any] = {"iou": [float(x) for x in ious] if cfg.form == "box" else None, "parsed": parsed}
    best = {} if best_box is None else {"best_box": best_box, **constant("best_box", best_box)}
    return {"items": len(items), "parse_rate": parsed / max(len(items), 1),
            "template_rate": templated / max(len(items), 1),
            "mean_iou": float(np.mean(ious)) if ious and cfg.form == "box" else None,
            "any_object_iou": float(np.mean(anyone)) if anyone and cfg.form == "box" else None,
            "mean_centre_error_px": float(np.mean(errors)) if errors else None,
            **constant("mean_box", mean_box), **best}, answers, per_object


def readable_position(model: LocVLM, worlds: dict[str, WorldVideos | None], objects: dict[str, list[Sample]],
                      cfg: LocVLMConfig, train_items: int) -> dict[str, Any]:
    """What the LM could read, for one arm: the ridge probe from its visual tokens to each object's box (fit on
    train, lam chosen on val, test once: pipeline/locvlm/probe.py), and LocPred by generation on `train_items`
    evenly spaced training objects (near the mean box there too: the model never learnt to localise)."""
    feats, cats, boxes = {}, {}, {}
    for split, samples in objects.items():
        world = worlds.get(split)
        ids = set(world.ids) if world is not None else set()
        samples = [s for s in samples if s.video_id in ids]
        if not samples:  # a world without val videos: the probe keeps its middle strength (val_iou null)
            feats[split], cats[split], boxes[split] = np.zeros((0, 1)), [], np.zeros((0, 4))
            continue
        size = float(world.frames.shape[2])
        items = sample_items(world, samples)
        frames = sorted({(it.video, it.frame) for it in items})
        row = {key: i for i, key in enumerate(frames)}
        tokens = token_features(model, to_float(np.stack([world.frames[v, f] for v, f in frames])))
        feats[split] = tokens[[row[(it.video, it.frame)] for it in items]]
        cats[split] = [s.category for s in samples]
        boxes[split] = np.asarray([s.box for s in samples], float) / size
    probe = box_probe(feats, cats, boxes)
    probe.pop("test_iou_over_mean_box")
    train = objects["train"]
    picked = [train[int(i)] for i in np.unique(np.linspace(0, len(train) - 1, min(train_items, len(train))).round())]
    mean_box = np.mean([s.box for s in train], axis=0).tolist()
    seen, _, _ = locpred_scores(model, worlds["train"], sample_items(worlds["train"], picked),
                                [s.box for s in picked], mean_box, cfg)
    return {"probe": probe, "locpred_train": seen}


def evaluate(model: LocVLM, world: WorldVideos, test: dict[str, Any], cfg: LocVLMConfig,
             wordnet: WordNetSynonyms | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Held-out scores of one arm, by generation and by likelihood, and the per-item outcomes of the claims
    (pipeline/locvlm/report.py): `spatial_direct` / `spatial_in_context` (thesis phrasing: keyword and named per
    question), `vqa` (1 / 0), `pope_<setting>` (1 / 0 by generation), `locpred` (per-object IoU of the answers and
    of the constant boxes)."""
    model.eval()
    described = generate_all(model, world, test["revloc"], cfg)  # region description (§4.3.6): RevLoc's answers
    region = {"items": len(described), "wordnet": wordnet is not None,
              "meteor": meteor([it.answer for it in test["revloc"]], described, wordnet) if described else None}
    loc = test["locpred"]
    locpred, answers, per_object = locpred_scores(model, world, loc, test["locpred_boxes"], test["mean_train_box"],
                                                  cfg, test["best_train_box"])
    neg = generate_all(model, world, test["negpred"], cfg)
    spatial, outcomes = {}, {"locpred": per_object}
    for kind in ("direct", "in_context"):
        for phrasing in ("thesis", "training"):
            key = kind if phrasing == "thesis" else f"{kind}_training_phrasing"
            spatial[key], per_item = spatial_scores(model, world, spatial_subset(test["spatial"], kind, phrasing), cfg)
            if phrasing == "thesis":  # the claims' questions (Table 4.3)
                outcomes[f"spatial_{kind}"] = per_item
    pope = {}
    for setting, items in test["pope"].items():
        pope[setting], outcomes[f"pope_{setting}"] = yes_no_scores(model, world, [it for it, _ in items],
                                                                   [t for _, t in items], cfg)
    vqa_correct = qa_correct(model, [pixels(world, [it]) for it, _ in test["vqa"]], [q for _, q in test["vqa"]])
    outcomes["vqa"] = [float(c) for c in vqa_correct]
    return {"locpred": locpred,
            "negpred": {"items": len(neg), "rejects": float(np.mean([a.startswith("There is no such object")
                                                                     for a in neg])) if neg else None},
            "spatial": spatial, "pope": pope, "region_description": region,
            "vqa": qa_summary([q for _, q in test["vqa"]], vqa_correct, test["answer_prior"]),
            "examples": [{"question": it.question, "answer": a, "video": world.ids[it.video], "frame": it.frame}
                         for it, a in list(zip(loc, answers, strict=True))[:8]]}, outcomes


def spatial_subset(items: list[tuple[Item, Any]], kind: str, phrasing: str) -> list[tuple[Item, Any]]:
    """The spatial questions of one setting ("direct" | "in_context") and phrasing ("thesis" | "training")."""
    return [s for s in items if s[1].in_context == (kind == "in_context") and s[1].phrasing == phrasing]


def prior_accuracy(qa: list[dict[str, Any]], prior: Counter) -> float | None:
    """The training prior, a trivial predictor of multiple-choice QA: each question's candidate that was most
    often the right answer in training (`prior`: right answers counted over the training QA; ties: the first)."""
    picks = [max(range(len(q["candidates"])), key=lambda j: (prior[q["candidates"][j]], -j)) for q in qa]
    return float(np.mean([p == q["answer_idx"] for p, q in zip(picks, qa, strict=True)])) if qa else None


def qa_correct(model: LocVLM, seen: list[torch.Tensor], qa: list[dict[str, Any]]) -> list[bool]:
    """Each 5-way world question answered by likelihood over its candidates: right or not; `seen[i]` is what item
    i is asked about (a frame, or a pooled video)."""
    return [int(model.candidate_nll(pix, q["question"], [c + "." for c in q["candidates"]]).argmin())
            == q["answer_idx"] for pix, q in zip(seen, qa, strict=True)]


def qa_scores(model: LocVLM, seen: list[torch.Tensor], qa: list[dict[str, Any]], prior: Counter | None = None
              ) -> dict[str, Any]:
    """5-way world QA by likelihood over the candidates (qa_correct), summarised by qa_summary."""
    return qa_summary(qa, qa_correct(model, seen, qa), prior)


def qa_summary(qa: list[dict[str, Any]], correct: list[bool], prior: Counter | None = None) -> dict[str, Any]:
    """Accuracy overall and per question type of `correct` (one per question of `qa`). Beside it the trivial
    predictors on the same items: chance over the candidates and, with `prior`, the training prior
    (prior_accuracy); `trivial` the better of them."""
    right: dict[str, list[bool]] = {}
    for q, r in zip(qa, correct, strict=True):
        right.setdefault(q["qtype"], []).append(r)
    every = [r for rs in right.values() for r in rs]
    chance = float(np.mean([1 / len(q["candidates"]) for q in qa])) if qa else None
    trained = prior_accuracy(qa, prior) if prior is not None else None
    trivial = max([("chance", chance), ("training prior", trained)], key=lambda t: -1 if t[1] is None else t[1])
    return {"items": len(every), "accuracy": float(np.mean(every)) if every else None, "chance": chance,
            "training_prior": trained, "trivial": {"name": trivial[0], "value": trivial[1]},
            "by_type": {k: float(np.mean(v)) for k, v in sorted(right.items())}}


def video_qa_accuracy(model: LocVLM, world: WorldVideos, qa: list[dict[str, Any]], frames: int,
                      prior: Counter | None = None) -> dict[str, Any]:
    """Held-out video QA (the world's 5-way items, motion included), each video pooled over `frames` frames."""
    model.eval()
    index = {vid: i for i, vid in enumerate(world.ids)}
    return qa_scores(model, [video_pixels(world, [Item(index[q["video_id"]], -1, "", "", "")], frames) for q in qa],
                     qa, prior)


ACTION_VERBS = {m: CAPTION_VERBS[m] for m in ("move left", "move right", "move up", "move down", "grow", "shrink",
                                              "rotate")}  # motions one object alone shows


def absent_action_scores(model: LocVLM, world: WorldVideos, actions: list[tuple[int, str, str]], frames: int,
                         cfg: LocVLMConfig) -> dict[str, Any]:
    """Table 4.7's Hal-Act analog: "Is there an object that <verb> in the video?" for the video's motion and one
    absent from it, by generation and by likelihood (POPE's metrics)."""
    model.eval()
    items = [Item(i, -1, q, "", "action") for i, q, _ in actions]
    return yes_no_scores(model, world, items, [a for *_, a in actions], cfg, batch=16, frames=frames)[0]


def over_seeds(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """The claims of Tables 4.3 / 4.8 over stage-2 seeds: LocVLM − baseline spatial accuracy (direct, in context),
    LocPred IoU, POPE accuracy and F1 and held-out VQA accuracy per arm, each as mean ± 95 % interval."""
    def get(scores: dict[str, Any], *path: str) -> float | None:
        for p in path:
            scores = scores.get(p) if isinstance(scores, dict) else None
        return scores  # type: ignore[return-value]

    out: dict[str, Any] = {"seeds": len(per_seed)}
    for kind in ("direct", "in_context"):
        diffs = [get(s, "locvlm", "spatial", kind, "accuracy") - get(s, "baseline", "spatial", kind, "accuracy")
                 for s in per_seed if get(s, "locvlm", "spatial", kind, "accuracy") is not None]
        out[f"spatial_{kind}_difference"] = interval95(diffs) if diffs else None
        for arm in ARMS:
            acc = [get(s, arm, "spatial", kind, "accuracy") for s in per_seed]
            out[f"{arm}_spatial_{kind}_accuracy"] = interval95(acc) if None not in acc else None
    for arm in ARMS:
        ious = [get(s, arm, "locpred", "mean_iou") for s in per_seed]
        out[f"{arm}_locpred_iou"] = interval95(ious) if None not in ious else None
        for setting in ("random", "popular", "adversarial", "novel"):
            f1 = [get(s, arm, "pope", setting, "generation", "f1") for s in per_seed]
            out[f"{arm}_pope_{setting}_f1"] = interval95(f1) if None not in f1 else None
            acc = [get(s, arm, "pope", setting, "generation", "accuracy") for s in per_seed]
            out[f"{arm}_pope_{setting}_accuracy"] = interval95(acc) if None not in acc else None
        vqa = [get(s, arm, "vqa", "accuracy") for s in per_seed]
        out[f"{arm}_vqa_accuracy"] = interval95(vqa) if None not in vqa else None
    return out


def pope_object(question: str) -> str:
    """The object a POPE question names ("Is there a {category} in the image?")."""
    head, tail = POPE_QUESTION.split("{category}")
    if not (question.startswith(head) and question.endswith(tail)):
        raise ValueError(f"not a POPE question: {question!r}")
    return question[len(head):len(question) - len(tail)]


def _by_seed(outcomes: dict[tuple[str, int], dict[str, Any]], arm: str, key: str, part: str | None = None
             ) -> dict[int, Any]:
    """One arm's per-item outcomes of `key` (and `part`) at each stage-2 seed."""
    return {seed: o[key] if part is None else o[key][part] for (a, seed), o in outcomes.items() if a == arm}


def claim_items(test: dict[str, Any], world: WorldVideos, outcomes: dict[tuple[str, int], dict[str, Any]],
                train_spatial: list[SpatialItem], train_items: list[Item], qa: list[dict[str, Any]],
                train_world: WorldVideos) -> dict[str, ClaimItems]:
    """Every claim's items on the test split (ids "<video>/<frame>/<question or object>", clustered by video),
    both arms' outcomes by stage-2 seed (`outcomes[(arm, seed)]`, evaluate's) and the trivial predictors of its
    family learnt from the training split: the spatial questions of the same generator on the training videos
    (Table 4.3), the training VQA items (Table 4.4), the training presence questions (Tables 4.7, 4.8: POPE's yes /
    no with the object prior), and the constant boxes for LocPred."""
    out: dict[str, ClaimItems] = {}
    for kind in ("direct", "in_context"):  # Table 4.3: left / right, thesis phrasing, 1 / 0 by the keyword rule
        items = [s for _, s in spatial_subset(test["spatial"], kind, "thesis")]
        train = [s for s in train_spatial if s.in_context == (kind == "in_context") and s.phrasing == "thesis"]
        named = {arm: sum(sum(v) for v in _by_seed(outcomes, arm, f"spatial_{kind}", "named").values())
                 for arm in ARMS}
        out[f"locvlm_spatial_{kind}"] = qa_claim_items(
            [f"{s.video_id}/{s.frame}/{s.prompt}" for s in items], [s.video_id for s in items],
            _spatial_frame(items, kind), _spatial_frame(train, kind),
            _by_seed(outcomes, "locvlm", f"spatial_{kind}", "keyword"),
            _by_seed(outcomes, "baseline", f"spatial_{kind}", "keyword"),
            unusable="; ".join(f"{arm}: no answer names a side" for arm in ARMS if items and not named[arm]))
    vqa = [q for _, q in test["vqa"]]  # Table 4.4: the 5-way image questions of each evaluated frame
    train_ids = set(train_world.ids)
    train_vqa = [q for q in qa if q["qtype"] in IMAGE_QA_TYPES and q["video_id"] in train_ids]
    out["locvlm_image_vqa"] = qa_claim_items(
        [f"{q['video_id']}/{it.frame}/{q['question']}" for it, q in test["vqa"]], [q["video_id"] for q in vqa],
        qa_frame(*_qa_columns(vqa)), qa_frame(*_qa_columns(train_vqa)),
        _by_seed(outcomes, "locvlm", "vqa"), _by_seed(outcomes, "baseline", "vqa"))
    presence = [it for it in train_items if it.task == "qa" and it.answer in ("Yes.", "No.")]
    train_pope = qa_frame([it.question for it in presence], [["yes", "no"]] * len(presence),
                          [it.answer.rstrip(".").lower() for it in presence], "presence",
                          object=[pope_object(it.question) for it in presence])
    for setting, pairs in test["pope"].items():  # Tables 4.7 / 4.8: 1 / 0 by generation, POPE's accuracy
        cid = "locvlm_hallucination_novel" if setting == "novel" else f"locvlm_pope_{setting}"
        objects = [pope_object(it.question) for it, _ in pairs]
        videos = [world.ids[it.video] for it, _ in pairs]
        out[cid] = qa_claim_items(
            [f"{v}/{it.frame}/{o}" for v, (it, _a), o in zip(videos, pairs, objects, strict=True)], videos,
            qa_frame([it.question for it, _ in pairs], [["yes", "no"]] * len(pairs), [a for _, a in pairs],
                     "presence", object=objects), train_pope,
            _by_seed(outcomes, "locvlm", f"pope_{setting}"), _by_seed(outcomes, "baseline", f"pope_{setting}"),
            prior_key="object")
    ids = test["locpred_ids"]  # LocPred: per-object IoU against the constant boxes
    first = next(iter(_by_seed(outcomes, "locvlm", "locpred").values()))
    parsed = sum(_by_seed(outcomes, "locvlm", "locpred", "parsed").values())
    out["locvlm_locpred"] = locpred_claim_items(
        [f"{v}/{f}/{c}" for v, f, c in ids], [v for v, _, _ in ids], _by_seed(outcomes, "locvlm", "locpred", "iou"),
        first["mean_box"], first.get("best_box"),
        unusable="" if parsed or not ids else "locvlm: no LocPred answer parses as a box")
    return out


def _spatial_frame(rows: list[SpatialItem], kind: str) -> pd.DataFrame:
    """Spatial questions as two-way QA (their side and the other) for the trivial predictors."""
    return qa_frame([s.prompt for s in rows], [sorted((s.target, SIDES[s.target])) for s in rows],
                    [s.target for s in rows], f"spatial_{kind}")


def _qa_columns(qa: list[dict[str, Any]]) -> tuple[list[str], list[list[str]], list[str], list[str]]:
    """The world's QA rows as qa_frame's columns: questions, candidates, answers, question types."""
    return ([q["question"] for q in qa], [list(q["candidates"]) for q in qa],
            [q["candidates"][q["answer_idx"]] for q in qa], [q["qtype"] for q in qa])


def run_locvlm(cfg: LocVLMConfig, seed: int, world_dir: Path, boxes_dir: Path, tower_dir: Path, model_dir: Path,
               reports_dir: Path, ckpt_dir: Path, *, device: str = "auto", deterministic: bool = True
               ) -> dict[str, Any]:
    """Stage entry point: models/locvlm/{baseline, locvlm, vid_b, vid_b_plus}, reports/locvlm.{json,md} and the
    claims' per-item outcomes, reports/outcomes/locvlm.parquet."""
    start = time.perf_counter()
    set_deterministic(deterministic)
    check_replaceable(model_dir, "locvlm")
    dev = str(resolve_device(device))
    rng = random.Random(seed)
    rows, videos = read_boxes(boxes_dir)
    boxes = frame_boxes(r for r in rows if r["source"] == "world")
    world_videos = [v for v in videos if v["source"] == "world"]
    train_w, test_w = WorldVideos.load(world_dir, ("train",)), WorldVideos.load(world_dir, (cfg.eval_split,))
    # the probe's selection split (a small world may have none: pipeline/locvlm/probe.py then keeps its middle lam)
    val_w = WorldVideos.load(world_dir, ("val",)) if any(v["split"] == "val" for v in world_videos) else None
    cfg = cfg.model_copy(update={"bins": cfg.bins_for(int(train_w.frames.shape[3]))})  # null: the frame side
    qa = read_table(Path(world_dir) / "qa.parquet", "qa").to_pylist()
    absent = {v["video_id"]: v["absent"] for v in world_videos}
    train_frames = _frames(world_videos, "train")
    base_items = caption_items(train_w, train_frames) + qa_items(train_w, qa, train_frames, absent, rng)
    loc_samples = localisation_samples([v for v in world_videos if v["split"] == "train"], boxes, cfg.codec,
                                       cfg.form, cfg.bins, rng, cfg.negatives, shared_question=cfg.shared_question)
    loc_train = [s for s in loc_samples if s.task in cfg.objectives]
    if cfg.flips:
        loc_train += flipped_samples(loc_train, int(train_w.frames.shape[3]), int(train_w.frames.shape[2]),
                                     cfg.codec, cfg.form, cfg.bins, random.Random(seed + 8), cfg.shared_question)
    loc_items = sample_items(train_w, loc_train)
    if not loc_items:
        raise ArtifactError(f"{boxes_dir}: no localisation samples on training videos; rerun `dvc repro boxes`")
    live, training = reports_dir / "train" / "locvlm", {}
    torch.manual_seed(seed)
    if cfg.pretrained:  # paper scale: a LLaVA checkpoint brings its LLM, tokenizer, projector and vision tower
        model = LocVLM.from_llava(cfg.pretrained)
        tokenizer = model.tokenizer
    else:  # fixture: no pretrained LLM exists here, so a small Llama learns the corpus first
        texts = text_corpus(base_items + loc_items, train_w)
        tokenizer = train_tokenizer(texts, cfg.vocab_size)
        model = LocVLM.build(ImageTower.from_pretrained(tower_dir), tokenizer, cfg.adapter, cfg.lm.model_dump(),
                             cfg.vision_layer, cfg.grid_positions, cfg.image_position)
        if not cfg.lm_pretrain_localisation:
            texts = text_corpus(base_items, train_w)
        training["lm_pretrain"] = _fit(model.lm, text_batch_fn(texts, tokenizer, cfg.lm_pretrain.batch_size,
                                                               cfg.lm.max_position_embeddings),
                                       cfg.lm_pretrain, seed, "lm_pretrain", ckpt_dir, live, {"texts": len(texts)},
                                       dev, lm_only=True) | {"texts": len(texts)}
    _trainable(model, adapter=True, lm=False)
    captions = [it for it in base_items if it.task == "caption"]
    training["stage1"] = _fit(model, item_batch_fn(train_w, captions, cfg.stage1.batch_size), cfg.stage1, seed,
                              "stage1", ckpt_dir, live, {"items": len(captions)}, dev)
    pseudo: dict[str, Any] = {}
    if cfg.pseudo_captions:  # §4.2.4: the stage-1 model describes each single-instance object (§4.5.3's prompt)
        model.cpu().eval()
        objects = [s for s in loc_samples if s.task == "locpred"][:cfg.pseudo_captions]
        prompts = [Item(it.video, it.frame, PSEUDO_CAPTION_PROMPT.format(category=s.category), "", "pseudo")
                   for it, s in zip(sample_items(train_w, objects), objects, strict=True)]
        said = generate_all(model, train_w, prompts, cfg)
        # a description must read as one: words only, no coordinates (a babbling stage-1 model gives none)
        described = [(s, d.strip().rstrip(".")) for s, d in zip(objects, said, strict=True)
                     if d.strip() and not any(ch.isdigit() or ch in "[]" for ch in d)]
        prd = random.Random(seed + 4)
        extra = []
        for s, d in described:  # the objectives with the description in place of the category label
            loc = location_text(s.box, train_w.frames.shape[3], train_w.frames.shape[2], cfg.codec, cfg.form, cfg.bins)
            extra += [Sample(s.video_id, s.frame, "locpred", *locpred(d, loc, cfg.form, prd), s.box, d),
                      Sample(s.video_id, s.frame, "revloc", *revloc(d, loc, prd), s.box, d)]
        loc_items += sample_items(train_w, [x for x in extra if x.task in cfg.objectives])
        pseudo = {"objects": len(objects), "described": len(described),
                  "examples": [{"category": s.category, "description": d} for s, d in described[:5]]}
    test_frames = _frames(world_videos, cfg.eval_split, cfg.eval_frames)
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
    val_videos = [v for v in world_videos if v["split"] == "val"]
    objects = {"train": [s for s in loc_samples if s.task == "locpred"],
               "val": [s for s in localisation_samples(val_videos, boxes, cfg.codec, cfg.form, cfg.bins,
                                                       random.Random(seed + 7), 0) if s.task == "locpred"],
               "test": [s for s in held if s.task == "locpred"]}
    # instruction tuning never mentions the novel shapes (Hal-ADE analog); the LM corpus and stage 1 do
    novel = list(cfg.novel_shapes)
    ift_base = [it for it in base_items if not mentions(f"{it.question} {it.answer}", novel)]
    ift_loc = [it for it in loc_items if not mentions(f"{it.question} {it.answer}", novel)]
    arms, models, wordnet, per_seed, outcomes = {}, {}, load_synonyms(), [], {}
    for k in range(cfg.seeds):  # stage 2 of both arms per seed, from the one pre-trained LM and stage-1 adapter
        scores: dict[str, Any] = {}
        for arm in ARMS:
            m = copy.deepcopy(model)
            _trainable(m, adapter=True, lm=True)
            extra = ift_loc if arm == "locvlm" else []
            batch_fn = stage2_batch_fn(cfg, train_w, ift_base, extra)
            name = f"stage2_{arm}" + (f"_seed{k}" if k else "")
            fitted = _fit(m, batch_fn, cfg.stage2, seed + k, name, ckpt_dir, live,
                          {"arm": arm, "base": len(ift_base), "extra": len(extra)}, dev)
            m.cpu()
            scores[arm], outcomes[(arm, seed + k)] = evaluate(m, test_w, test, cfg, wordnet)
            if k == 0:  # what the LM could read: the probe and LocPred on training images
                scores[arm]["readable"] = readable_position(m, {"train": train_w, "val": val_w, "test": test_w},
                                                            objects, cfg, len(test["locpred"]))
            if k == 0:
                training[name], arms[arm], models[arm] = fitted, scores[arm], m
        per_seed.append(scores)
    video: dict[str, Any] = {}
    if cfg.video.train.steps:  # §4.2.5: Vid-B (adapter on video QA), Vid-B+ (adapter + LM, + static-object IFT)
        n_f, test_ids = cfg.video.frames, set(test_w.ids)
        vqa = video_qa_items(train_w, qa)
        vloc = video_location_items(train_w, [v for v in world_videos if v["split"] == "train"], cfg.codec,
                                    cfg.form, cfg.bins, random.Random(seed + 3), cfg.negatives)
        held_qa = [q for q in qa if q["video_id"] in test_ids]
        video["image_model"] = video_qa_accuracy(models["locvlm"], test_w, held_qa, n_f, test["answer_prior"])
        for name, items, lm in (("vid_b", vqa, False), ("vid_b_plus", vqa + vloc, True)):
            m = copy.deepcopy(models["locvlm"])
            _trainable(m, adapter=True, lm=lm)
            training[name] = _fit(m, video_batch_fn(train_w, items, cfg.video.train.batch_size, n_f), cfg.video.train,
                                  seed, name, ckpt_dir, live, {"video": name, "items": len(items), "frames": n_f}, dev)
            m.cpu()
            video[name] = video_qa_accuracy(m, test_w, held_qa, n_f, test["answer_prior"])
            models[name] = m
        actions = action_items(test_w.motions, ACTION_VERBS, random.Random(seed + 6))
        video["absent_actions"] = {name: absent_action_scores(models[key], test_w, actions, n_f, cfg)
                                   for name, key in (("image_model", "locvlm"), ("vid_b", "vid_b"),
                                                     ("vid_b_plus", "vid_b_plus"))}
        video["data"] = {"video_qa_items": len(vqa), "static_object_items": len(vloc), "frames": n_f,
                         "action_items": len(actions)}
    probe = test["locpred"][:4]
    again = [models["locvlm"].generate(pixels(test_w, probe), [it.question for it in probe], cfg.max_new_tokens,
                                       cfg.temperature, seed) for _ in range(2)]
    with atomic_dir(model_dir, "locvlm") as tmp:
        for arm, m in models.items():
            m.save_pretrained(tmp / arm)
    seconds = {k: v.pop("seconds") for k, v in training.items()}
    metrics = {"codec": cfg.codec, "form": cfg.form, "adapter": cfg.adapter, "bins": cfg.bins,
               "vision_layer": cfg.vision_layer, "grid_positions": cfg.grid_positions,
               "image_position": cfg.image_position, "shared_question": cfg.shared_question,
               "lm_pretrain_localisation": cfg.lm_pretrain_localisation,
               "localisation_batch": cfg.localisation_batch or cfg.stage2.batch_size,
               "objectives": list(cfg.objectives),
               "data": {"baseline_items": len(base_items), "localisation_items": len(loc_items),
                        "stage2_baseline_items": len(ift_base), "stage2_localisation_items": len(ift_loc),
                        "novel_shapes": novel,
                        "train_videos": len(train_w), "test_videos": len(test_w), "vocab": len(tokenizer),
                        "model": model.config["kind"]},
               "training": training, "arms": arms, "video": video, "pseudo_captions": pseudo,
               "over_seeds": over_seeds(per_seed),
               "keywords": {arm: keyword_counts([f"{it.question} {it.answer}" for it in items])
                            for arm, items in (("baseline", base_items), ("locvlm", base_items + loc_items))},
               "mechanics": {"min_loss_fall": min(v["fall"] for v in training.values()), "probe_batches": PROBE_BATCHES,
                             "locpred_parse_rate": arms["locvlm"]["locpred"]["parse_rate"],
                             "sampling_reproducible": again[0] == again[1], "temperature": cfg.temperature}}
    metrics["eval_split"] = cfg.eval_split
    train_videos = [v for v in world_videos if v["split"] == "train"]
    scored = claim_items(test, test_w, outcomes, spatial_items(train_videos, boxes), base_items, qa, train_w)
    table = locvlm_outcomes(scored)
    metrics["claims"] = locvlm_claims(metrics, table, cfg.eval_split, {k: c.unusable for k, c in scored.items()})
    write_outcomes(outcomes_path(reports_dir, "locvlm"), table)
    write_examples(reports_dir / "plots" / "locvlm" / "examples.png", test_w, test, arms["locvlm"], cfg)
    total = time.perf_counter() - start
    write_report(reports_dir, "locvlm", metrics, locvlm_markdown(metrics),
                 timings={"seconds": round(total, 2), "train_seconds": seconds})
    mech = metrics["mechanics"]
    print(f"locvlm: LocPred parse {mech['locpred_parse_rate']:.2f}, smallest loss fall {mech['min_loss_fall']:.2f}, "
          f"reproducible {mech['sampling_reproducible']}; {total:.0f} s -> {model_dir}")
    return metrics
