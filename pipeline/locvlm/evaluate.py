"""LocVLM's held-out scorings of one model (§4.3, §4.5): answers by generation (greedy, or sampled at a seeded
temperature) and by likelihood over the candidate answers (§5.2's scoring); LocPred parsed and scored by IoU beside
the constant boxes, NegPred, region description (METEOR), spatial reasoning direct and in context (§4.5.5's keyword
rule), POPE's presence questions and the world's 5-way QA beside their trivial predictors; what the LM could read
(the probe); and `evaluate`, one arm's scores with the claims' per-item outcomes."""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np
import torch

from pipeline.boxes.detect import box_iou
from pipeline.data.videos import WorldVideos, to_float
from pipeline.likelihood import Reduction, likelihood_select_vlm
from pipeline.locvlm.codecs import decode_box, decode_point
from pipeline.locvlm.data import Item, pixels, sample_items, video_pixels
from pipeline.locvlm.instructions import Sample, keyword_correct, pope_metrics, yes_or_no
from pipeline.locvlm.meteor import WordNetSynonyms, meteor
from pipeline.locvlm.modeling_locvlm import LocVLM
from pipeline.locvlm.params import LocVLMConfig
from pipeline.locvlm.probe import box_probe, token_features

LOCATED = "It is located at"  # how a LocPred answer in the training template begins (`template_rate`)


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
        lik.append(["Yes.", "No."][likelihood_select_vlm(model, seen, it.question, ["Yes.", "No."],
                                                         reduction=cfg.likelihood)[0]])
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
    picks = [likelihood_pick(model, world, it, ["left.", "right."], reduction=cfg.likelihood).rstrip(".")
             for it in questions]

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


def likelihood_pick(model: LocVLM, world: WorldVideos, item: Item, candidates: list[str], *,
                    reduction: Reduction = "mean") -> str:
    """The candidate answer of lowest token cross-entropy (§5.2's scoring, used for every closed question)."""
    return candidates[likelihood_select_vlm(model, pixels(world, [item]), item.question, candidates,
                                            reduction=reduction)[0]]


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
    vqa_correct = qa_correct(model, [pixels(world, [it]) for it, _ in test["vqa"]], [q for _, q in test["vqa"]],
                             reduction=cfg.likelihood)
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


def qa_correct(model: LocVLM, seen: list[torch.Tensor], qa: list[dict[str, Any]], *,
               reduction: Reduction = "mean") -> list[bool]:
    """Each 5-way world question answered by likelihood over its candidates: right or not; `seen[i]` is what item
    i is asked about (a frame, or a pooled video)."""
    return [likelihood_select_vlm(model, pix, q["question"], [c + "." for c in q["candidates"]],
                                  reduction=reduction)[0] == q["answer_idx"] for pix, q in zip(seen, qa, strict=True)]


def qa_scores(model: LocVLM, seen: list[torch.Tensor], qa: list[dict[str, Any]], prior: Counter | None = None, *,
              reduction: Reduction = "mean") -> dict[str, Any]:
    """5-way world QA by likelihood over the candidates (qa_correct), summarised by qa_summary."""
    return qa_summary(qa, qa_correct(model, seen, qa, reduction=reduction), prior)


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
