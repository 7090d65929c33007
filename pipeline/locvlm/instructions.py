"""LocVLM's instruction data from the boxes stage's tables (§4.2.3, §4.5.2): LocPred for objects present once,
NegPred for absent categories with the same five questions, RevLoc, and the evaluation items of §4.3 — POPE-style
presence questions under random / popular / adversarial negatives, and the spatial-reasoning triplets of §4.5.5."""

from __future__ import annotations

import random
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from pipeline.locvlm.codecs import encode_box, encode_point
from pipeline.locvlm.templates import LOC_QUESTIONS, locpred, negpred, revloc, spatial_direct, spatial_in_context

POPE_QUESTION = "Is there a {category} in the image?"  # POPE's question (Li et al., 2023)


@dataclass(frozen=True)
class Sample:
    video_id: str
    frame: int
    task: str  # locpred | negpred | revloc
    question: str
    answer: str
    box: tuple[float, float, float, float] | None = None  # the object's, for LocPred IoU
    category: str = ""  # the object's label (LocPred / RevLoc) or the absent one (NegPred)
    flip: int = 0  # the frame as seen: FLIP_LR (mirrored left-right) | FLIP_UD (upside down), 0 as recorded


def location_text(box: Sequence[float], width: int, height: int, codec: str, form: str, bins: int) -> str:
    """A box, or its centre (the point form of §4.5.1), as the codec's text."""
    if form == "point":
        return encode_point(((box[0] + box[2]) / 2, (box[1] + box[3]) / 2), width, height, codec, bins)
    return encode_box(box, width, height, codec, bins)


def frame_boxes(rows: Iterable[dict[str, Any]]) -> dict[tuple[str, int], list[dict[str, Any]]]:
    out: dict[tuple[str, int], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        out[(r["video_id"], r["frame"])].append(r)
    return out


FLIP_LR, FLIP_UD = 1, 2


def flip_box(box: Sequence[float], width: float, height: float, flip: int) -> tuple[float, float, float, float]:
    """(x1, y1, x2, y2) in pixel edges on the frame mirrored left-right (FLIP_LR) and / or upside down (FLIP_UD)."""
    x1, y1, x2, y2 = (float(v) for v in box)
    if flip & FLIP_LR:
        x1, x2 = width - x2, width - x1
    if flip & FLIP_UD:
        y1, y2 = height - y2, height - y1
    return x1, y1, x2, y2


def flipped_samples(samples: Sequence[Sample], width: int, height: int, codec: str, form: str, bins: int,
                    rng: random.Random, shared_question: bool = False) -> list[Sample]:
    """Each localisation sample again on its frame mirrored, upside down and both, its box flipped with the frame
    and its question re-drawn (with `shared_question`, one LocPred / NegPred wording per flipped frame): 4x the
    object positions of the same training videos. Not in the thesis, which has COCO's 118k images where this world
    has a few hundred videos; it is `locvlm.flips`."""
    out, wording = [], {}
    for s in samples:
        for flip in (FLIP_LR, FLIP_UD, FLIP_LR | FLIP_UD):
            question = None
            if shared_question and s.task != "revloc":
                question = wording.setdefault((s.video_id, s.frame, flip), rng.choice(LOC_QUESTIONS))
            if s.box is None:  # NegPred: nothing to move, the same question on the new view
                out.append(Sample(s.video_id, s.frame, s.task, *negpred(s.category, form, rng, question), None,
                                  s.category, flip))
                continue
            box = flip_box(s.box, width, height, flip)
            loc = location_text(box, width, height, codec, form, bins)
            qa = locpred(s.category, loc, form, rng, question) if s.task == "locpred" else \
                revloc(s.category, loc, rng)
            out.append(Sample(s.video_id, s.frame, s.task, *qa, box, s.category, flip))
    return out


def localisation_samples(videos: Sequence[dict[str, Any]], boxes: dict[tuple[str, int], list[dict[str, Any]]],
                         codec: str, form: str, bins: int, rng: random.Random, negatives: int = 1,
                         revloc_on: bool = True, shared_question: bool = False) -> list[Sample]:
    """Per annotated frame: LocPred and RevLoc for each category boxed exactly once on it (§4.2: single-instance
    only, as the thesis filters COCO), NegPred for `negatives` categories drawn from the video's absent ones. Each
    LocPred / NegPred sample draws one of the five questions (§4.5.2), or with `shared_question` every sample of a
    frame is asked in one drawn wording, so the wording never tells a frame's objects apart
    (`locvlm.shared_question`)."""
    out = []
    for v in videos:
        for f in v["frames"]:
            rows = boxes.get((v["video_id"], f), [])
            counts = Counter(r["category"] for r in rows)
            question = rng.choice(LOC_QUESTIONS) if shared_question else None
            for r in sorted(rows, key=lambda r: r["category"]):
                if counts[r["category"]] != 1:
                    continue
                box = (r["x1"], r["y1"], r["x2"], r["y2"])
                loc = location_text(box, v["width"], v["height"], codec, form, bins)
                q, a = locpred(r["category"], loc, form, rng, question)
                out.append(Sample(v["video_id"], f, "locpred", q, a, box, r["category"]))
                if revloc_on:
                    q, a = revloc(r["category"], loc, rng)
                    out.append(Sample(v["video_id"], f, "revloc", q, a, box, r["category"]))
            for category in rng.sample(list(v["absent"]), min(negatives, len(v["absent"]))):
                q, a = negpred(category, form, rng, question)
                out.append(Sample(v["video_id"], f, "negpred", q, a, None, category))
    return out


def pope_items(videos: Sequence[dict[str, Any]], boxes: dict[tuple[str, int], list[dict[str, Any]]],
               setting: str, rng: random.Random, cooccur: dict[str, Counter] | None = None,
               per_frame: int = 1) -> list[tuple[str, int, str, str]]:
    """(video_id, frame, question, "yes" | "no"): per annotated frame `per_frame` present objects and as many
    absent ones — drawn uniformly ("random"), the most frequent absent objects of the corpus ("popular"), or those
    most often seen with the frame's objects ("adversarial", from `cooccur`), POPE's three settings."""
    frequency = Counter(r["category"] for rows in boxes.values() for r in rows)
    out = []
    for v in videos:
        for f in v["frames"]:
            present = sorted({r["category"] for r in boxes.get((v["video_id"], f), [])})
            absent = list(v["absent"])
            if not present or not absent:
                continue
            if setting == "random":
                negatives = rng.sample(absent, min(per_frame, len(absent)))
            elif setting == "popular":
                negatives = sorted(absent, key=lambda c: (-frequency[c], c))[:per_frame]
            elif setting == "adversarial":
                score = Counter()
                for p in present:
                    score.update((cooccur or {}).get(p, Counter()))
                negatives = sorted(absent, key=lambda c: (-score[c], -frequency[c], c))[:per_frame]
            else:
                raise ValueError(f"unknown POPE setting {setting!r}; use random, popular or adversarial")
            for c in rng.sample(present, min(per_frame, len(present))):
                out.append((v["video_id"], f, POPE_QUESTION.format(category=c), "yes"))
            out += [(v["video_id"], f, POPE_QUESTION.format(category=c), "no") for c in negatives]
    return out


def cooccurrence(boxes: dict[tuple[str, int], list[dict[str, Any]]]) -> dict[str, Counter]:
    """How often each pair of categories is boxed on the same frame (POPE's adversarial negatives)."""
    out: dict[str, Counter] = defaultdict(Counter)
    for rows in boxes.values():
        cats = sorted({r["category"] for r in rows})
        for a in cats:
            out[a].update(c for c in cats if c != a)
    return out


def yes_or_no(answer: str) -> str:
    """POPE's reading of an answer: "yes" when it starts with yes, else "no"."""
    return "yes" if answer.strip().lower().startswith("yes") else "no"


def pope_metrics(answers: Sequence[str], truth: Sequence[str]) -> dict[str, float]:
    """POPE's accuracy, precision, recall, F1 and yes-ratio; an answer counts as "yes" when it starts with yes."""
    said = [yes_or_no(a) for a in answers]
    tp = sum(s == t == "yes" for s, t in zip(said, truth, strict=True))
    fp = sum(s == "yes" and t == "no" for s, t in zip(said, truth, strict=True))
    fn = sum(s == "no" and t == "yes" for s, t in zip(said, truth, strict=True))
    precision, recall = tp / max(tp + fp, 1), tp / max(tp + fn, 1)
    return {"accuracy": sum(s == t for s, t in zip(said, truth, strict=True)) / max(len(truth), 1),
            "precision": precision, "recall": recall,
            "f1": 2 * precision * recall / max(precision + recall, 1e-12), "yes_ratio": said.count("yes") / max(
                len(said), 1)}


@dataclass(frozen=True)
class SpatialItem:
    video_id: str
    frame: int
    prompt: str
    target: str  # the keyword a correct answer contains: left | right (or above | below)
    in_context: bool
    phrasing: str = "thesis"  # thesis | training (templates.SPATIAL_PHRASINGS)


def spatial_items(videos: Sequence[dict[str, Any]], boxes: dict[tuple[str, int], list[dict[str, Any]]],
                  axis: str = "x", centre_band: float = 0.2) -> list[SpatialItem]:
    """§4.5.5 on annotated frames with exactly three distinct single-instance objects, every centre outside the
    central `centre_band` of the frame along `axis`, and the objects on both sides: a direct question per
    opposite-side pair and one in-context question per frame, each in the thesis's phrasing and in the training
    QA's. The target is always the side of the question's second object relative to its first ("Which side of A
    is B located?": B's side), in the in-context examples too."""
    lo_word, hi_word = ("left", "right") if axis == "x" else ("above", "below")
    out = []
    for v in videos:
        size = v["width"] if axis == "x" else v["height"]
        for f in v["frames"]:
            rows = boxes.get((v["video_id"], f), [])
            counts = Counter(r["category"] for r in rows)
            if len(rows) != 3 or any(n != 1 for n in counts.values()):
                continue
            centre = {r["category"]: ((r["x1"] + r["x2"]) / 2 if axis == "x" else (r["y1"] + r["y2"]) / 2)
                      for r in rows}
            if any(abs(c / size - 0.5) < centre_band / 2 for c in centre.values()):
                continue
            side = {k: lo_word if c < size / 2 else hi_word for k, c in centre.items()}
            if len(set(side.values())) < 2:
                continue
            names = sorted(centre)
            obj1 = next(n for n in names if list(side.values()).count(side[n]) == 1)  # alone on its side
            obj2, obj3 = [n for n in names if n != obj1]
            for phrasing in ("thesis", "training"):
                for a in names:
                    for b in names:
                        if a != b and side[a] != side[b]:
                            out.append(SpatialItem(v["video_id"], f, spatial_direct(a, b, phrasing), side[b], False,
                                                   phrasing))
                out.append(SpatialItem(v["video_id"], f, spatial_in_context(obj1, obj2, obj3, side[obj1], phrasing),
                                       side[obj1], True, phrasing))
    return out


def keyword_correct(answer: str, target: str) -> bool:
    """§4.5.5: "we simply query if the terms left or right are present in the generated outputs, and rate it a
    success if the target term is present" — the target as a word of the answer, whatever else it says."""
    return target in answer.lower().replace(".", " ").replace(",", " ").replace("?", " ").split()


KEYWORD_TEMPLATES = ("the {} ", "{} side", "to the {}")  # Table 4.13's phrases


def keyword_counts(texts: Sequence[str]) -> dict[str, dict[str, int]]:
    """Table 4.13 / §4.5.6: texts containing `left` / `right` as words, and each phrase's occurrences, per word."""
    lowered = [" " + t.lower().replace(".", " ").replace(",", " ").replace("?", " ") + " " for t in texts]
    out: dict[str, dict[str, int]] = {}
    for word in ("left", "right"):
        row = {"texts": sum(f" {word} " in t for t in lowered)}
        for template in KEYWORD_TEMPLATES:
            phrase = template.format(word)
            row[template] = sum(t.count(" " + phrase.strip() + " ") for t in lowered)
        out[word] = row
    return out


def mentions(text: str, words: Sequence[str]) -> bool:
    """Whether `text` has any of `words` as a whole word (case-insensitive)."""
    tokens = set(text.lower().replace(".", " ").replace(",", " ").replace("?", " ").split())
    return any(w.lower() in tokens for w in words)


def novel_pope_items(videos: Sequence[dict[str, Any]], boxes: dict[tuple[str, int], list[dict[str, Any]]],
                     novel: Sequence[str], rng: random.Random) -> list[tuple[str, int, str, str]]:
    """Table 4.7's Hal-ADE analog: presence questions only about objects whose name has a novel word (a shape
    kept out of instruction tuning): the present ones "yes", as many absent ones "no"."""
    out = []
    for v in videos:
        for f in v["frames"]:
            rows = boxes.get((v["video_id"], f), [])
            present = sorted({r["category"] for r in rows if mentions(r["category"], novel)})
            absent = [c for c in v["absent"] if mentions(c, novel)]
            out += [(v["video_id"], f, POPE_QUESTION.format(category=c), "yes") for c in present]
            out += [(v["video_id"], f, POPE_QUESTION.format(category=c), "no")
                    for c in rng.sample(absent, min(len(present), len(absent)))]
    return out


ACTION_QUESTION = "Is there an object that {verb} in the video?"  # Table 4.7's Hal-Act analog


def action_items(motions: Sequence[str], verbs: dict[str, str], rng: random.Random) -> list[tuple[int, str, str]]:
    """(video index, question, "yes" | "no"): per video, its own motion and one motion absent from it, among the
    motions one object alone shows (moves, grows, shrinks, rotates: `verbs`' keys)."""
    out = []
    for i, motion in enumerate(motions):
        if motion not in verbs:
            continue
        other = rng.choice(sorted(m for m in verbs if m != motion))
        out += [(i, ACTION_QUESTION.format(verb=verbs[motion]), "yes"),
                (i, ACTION_QUESTION.format(verb=verbs[other]), "no")]
    return out
