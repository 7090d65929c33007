"""The claims of reports/locvlm.json (Tables 4.3, 4.4, 4.7 and 4.8, and LocPred against the constant boxes): the
thesis's figures they cite, each claim's scored test items with both arms' outcomes by seed and its trivial
predictors learnt from the training split (ClaimItems), the outcome table they are computed from and the judged
claims (pipeline/report/claims.py)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import pandas as pd

from pipeline.data.videos import WorldVideos
from pipeline.locvlm.data import IMAGE_QA_TYPES, Item
from pipeline.locvlm.evaluate import SIDES, spatial_subset
from pipeline.locvlm.instructions import POPE_QUESTION, SpatialItem
from pipeline.report.claims import claim_from_outcomes
from pipeline.report.outcomes import CONTROL, NO_SEED, TREATMENT, concat_outcomes, outcome_rows
from pipeline.report.trivial import keyed_prior, qa_trivials

ARMS = ("baseline", "locvlm")  # the control arm and the treatment arm, on identical baseline items at every step

# Table 4.3 (left / right and above / below accuracy %, LLaVA against LocVLM-B, COCO-Spatial-27K)
THESIS_TABLE_4_3 = {"direct": {"LLaVA": (55.1, 58.9), "LocVLM-B": (69.5, 65.4)},
                    "in_context": {"LLaVA": (55.1, 58.2), "LocVLM-B": (76.5, 74.1)}}
# Table 4.4 (zero-shot GQA top-1 %)
THESIS_TABLE_4_4 = {"LLaVA": 44.7, "LocVLM-B": 47.3}
# Table 4.8 (POPE on COCO): accuracy, precision, recall, F1, yes % of LLaVA and LocVLM-B
THESIS_TABLE_4_8 = {"random": {"LLaVA": (50.4, 50.2, 99.1, 66.6, 98.8), "LocVLM-B": (87.9, 83.6, 93.9, 88.5, 56.2)},
                    "popular": {"LLaVA": (49.9, 49.9, 99.3, 66.4, 99.4), "LocVLM-B": (86.0, 79.7, 93.9, 86.3, 58.9)},
                    "adversarial": {"LLaVA": (49.7, 49.9, 99.1, 66.3, 99.4),
                                    "LocVLM-B": (78.8, 76.6, 93.7, 84.3, 61.7)}}
# Table 4.7 (accuracy %): Hal-ADE (categories unseen in instruction tuning)
THESIS_HAL_ADE = {"LLaVA": 53.8, "LocVLM-B": 75.2}


def _gap(locvlm: float, llava: float) -> float:
    """The thesis's LocVLM-B − LLaVA gap in accuracy units (percentage points / 100)."""
    return round((locvlm - llava) / 100, 4)


POPE_FIGURE = {k: "LocVLM-B {} % vs LLaVA {} % accuracy".format(v["LocVLM-B"][0], v["LLaVA"][0])
               for k, v in THESIS_TABLE_4_8.items()}


@dataclass(frozen=True)
class QAClaim:
    """One of the QA claims: id, where, statement, the block of the arms' scores it reads (for the note), what it
    scored (its split, after the split's name), the thesis's figure and gap."""

    id: str
    where: str
    statement: str
    block: tuple[str, ...]
    scored: str
    figure: str
    gap: float


QA_CLAIMS = [
    *[QAClaim(f"locvlm_spatial_{kind}", "Table 4.3", f"{kind.replace('_', '-')} left/right accuracy of the LocVLM "
              "arm above the baseline arm's", ("spatial", kind),
              f"{kind.replace('_', '-')} left/right questions (thesis phrasing), keyword rule on sampled answers",
              "LocVLM-B {} % vs LLaVA {} % (left/right)".format(THESIS_TABLE_4_3[kind]["LocVLM-B"][0],
                                                               THESIS_TABLE_4_3[kind]["LLaVA"][0]),
              _gap(THESIS_TABLE_4_3[kind]["LocVLM-B"][0], THESIS_TABLE_4_3[kind]["LLaVA"][0]))
      for kind in ("direct", "in_context")],
    QAClaim("locvlm_image_vqa", "Table 4.4", "held-out image VQA accuracy (likelihood over the candidates) of the "
            "LocVLM arm above the baseline arm's", ("vqa",), "5-way static / spatial / presence questions of each "
            "evaluated frame", "LocVLM-B {} % vs LLaVA {} % (GQA)".format(THESIS_TABLE_4_4["LocVLM-B"],
                                                                         THESIS_TABLE_4_4["LLaVA"]),
            _gap(THESIS_TABLE_4_4["LocVLM-B"], THESIS_TABLE_4_4["LLaVA"])),
    *[QAClaim(f"locvlm_pope_{k}", "Table 4.8", f"POPE {k} accuracy of the LocVLM arm above the baseline arm's",
              ("pope", k), f"POPE {k} presence questions, by generation", POPE_FIGURE[k],
              _gap(THESIS_TABLE_4_8[k]["LocVLM-B"][0], THESIS_TABLE_4_8[k]["LLaVA"][0]))
      for k in ("random", "popular", "adversarial")],
    QAClaim("locvlm_hallucination_novel", "Table 4.7", "accuracy on presence questions about shapes kept out of "
            "instruction tuning (the Hal-ADE analog) of the LocVLM arm above the baseline arm's", ("pope", "novel"),
            "presence questions about the novel shapes, by generation",
            "LocVLM-B {} % vs LLaVA {} % (Hal-ADE)".format(THESIS_HAL_ADE["LocVLM-B"], THESIS_HAL_ADE["LLaVA"]),
            _gap(THESIS_HAL_ADE["LocVLM-B"], THESIS_HAL_ADE["LLaVA"])),
]
LOCPRED_CLAIM = "locvlm_locpred"
INTERVAL_OVER = "videos"  # the questions and objects of one video are not independent


@dataclass(frozen=True)
class ClaimItems:
    """One claim's scored items (stable ids, each in its video's cluster) and each arm's per-item values by seed:
    "treatment" and "control" by stage-2 seed (or -1), every trivial predictor at seed -1. `unusable`: why an arm
    gave no usable answer ("" when both did)."""

    items: list[str]
    clusters: list[str]
    arms: dict[str, dict[int, Sequence[float]]]
    unusable: str = ""


def qa_frame(questions: Sequence[str], candidates: Sequence[Sequence[str]], answers: Sequence[str],
             qtype: Sequence[str] | str, **columns: Sequence[str]) -> pd.DataFrame:
    """Items (or training items) as pipeline/report/trivial.py reads them: question, candidates, answer_idx, qtype,
    and any further key columns (e.g. POPE's object)."""
    qtypes = [qtype] * len(questions) if isinstance(qtype, str) else list(qtype)
    return pd.DataFrame({"question": list(questions), "candidates": [list(c) for c in candidates],
                         "answer_idx": [list(c).index(a) for c, a in zip(candidates, answers, strict=True)],
                         "qtype": qtypes, **{k: list(v) for k, v in columns.items()}})


def qa_claim_items(items: list[str], clusters: list[str], frame: pd.DataFrame, train: pd.DataFrame,
                   treatment: dict[int, Sequence[float]], control: dict[int, Sequence[float]],
                   prior_key: str | None = None, unusable: str = "") -> ClaimItems:
    """A QA claim's items with the QA family of trivial predictors scored on them (learnt from `train`); with
    `prior_key` also the prior keyed on that column, "<key>_prior" (POPE's object name: the training yes rate)."""
    trivials = qa_trivials(frame, train)
    if prior_key is not None:
        trivials[f"{prior_key}_prior"] = keyed_prior(frame, train, prior_key, "qtype")
    return ClaimItems(items, clusters, {TREATMENT: treatment, CONTROL: control,
                                        **{k: {NO_SEED: v} for k, v in trivials.items()}}, unusable)


def locpred_claim_items(items: list[str], clusters: list[str], treatment: dict[int, Sequence[float] | None],
                        mean_box: Sequence[float], best_box: Sequence[float] | None, unusable: str = "") -> ClaimItems:
    """LocPred: the LocVLM arm's per-object IoU by seed (none in the point form) against the mean training box's
    (the control, seed -1); trivial predictors the mean and the best constant box on the same objects; `unusable`
    when no answer of any seed parses as a box."""
    arms: dict[str, dict[int, Sequence[float]]] = {CONTROL: {NO_SEED: mean_box}, "mean_box": {NO_SEED: mean_box}}
    if all(v is not None for v in treatment.values()):
        arms[TREATMENT] = {k: v for k, v in treatment.items() if v is not None}
    if best_box is not None:
        arms["best_box"] = {NO_SEED: best_box}
    return ClaimItems(items, clusters, arms, unusable)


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


def locvlm_outcomes(scored: dict[str, ClaimItems]) -> pd.DataFrame:
    """The stage's outcome table (reports/outcomes/locvlm.parquet): every claim's arms, seeds and items."""
    return concat_outcomes(outcome_rows(cid, arm, c.items, values, seed=seed, clusters=c.clusters)
                           for cid, c in scored.items() for arm, by_seed in c.arms.items()
                           for seed, values in by_seed.items())


def _get(d: Any, path: tuple[str, ...]) -> Any:
    for p in path:
        d = d.get(p) if isinstance(d, dict) else None
    return d


def locvlm_claims(m: dict[str, Any], outcomes: pd.DataFrame, split: str = "test",
                  unusable: dict[str, str] | None = None) -> list[dict[str, Any]]:
    """Tables 4.3, 4.4, 4.7 and 4.8's claims (pipeline/report/claims.py) from the per-item `outcomes`: the LocVLM
    arm against the baseline arm on the same test items, each trained per stage-2 seed (seeds independent), the
    intervals over test videos; POPE judged on accuracy with F1 in the note. And LocPred against the mean training
    box (a control of ours), the mean and the best constant box its trivial predictors. `unusable`: claim id ->
    why an arm gave no usable answer."""
    arms, unusable = m["arms"], unusable or {}
    out = []
    for c in QA_CLAIMS:
        note = ""
        if c.block[0] == "pope" and _get(arms["locvlm"], (*c.block, "generation")) is not None:
            f1 = {arm: _get(arms[arm], (*c.block, "generation", "f1")) for arm in arms}
            note = (f"F1 {f1['locvlm']:.3f} vs {f1['baseline']:.3f} (seed 0), always-yes F1 "
                    f"{_get(arms['locvlm'], (*c.block, 'always_yes', 'f1')):.3f}")
        if c.block[0] == "spatial":
            note = "each question's value: the keyword rule's mean over its sampled answers"
        out.append(claim_from_outcomes(outcomes, c.id, c.where, c.statement, "accuracy", split=f"{split}: {c.scored}",
                                       interval_over=INTERVAL_OVER, interval_seeds="independent",
                                       thesis_figure=c.figure, thesis_gap=c.gap, unusable=unusable.get(c.id, ""),
                                       note=note))
    loc = claim_from_outcomes(outcomes, LOCPRED_CLAIM, "ours (control)", "LocPred's IoU on held-out objects above "
                              "a constant answer's: the mean box of the training objects (the control) and the box of "
                              "highest mean IoU on them (the best constant box)", "mean IoU",
                              split=f"{split}: LocPred questions about single-instance objects",
                              interval_over=INTERVAL_OVER, interval_seeds="independent",
                              unusable=unusable.get(LOCPRED_CLAIM, ""))
    out.append(_with_note(loc, _locpred_ratios(loc)))
    return out


def _locpred_ratios(claim: dict[str, Any]) -> str:
    """The LocVLM arm's mean IoU as a multiple of the mean box's and of the best constant box's."""
    iou, boxes = claim["treatment"], claim["trivial"]["candidates"]
    if iou is None:
        return "point form: no IoU" if boxes else ""
    return "; ".join(f"{iou / boxes[k]:.2f}x the {name}" for k, name in (("mean_box", "mean box"),
                                                                          ("best_box", "best constant box"))
                     if boxes.get(k))


def _with_note(claim: dict[str, Any], note: str) -> dict[str, Any]:
    """The claim with `note` first in its note (notes are not audited: pipeline/report/claims.py AUDITED)."""
    if note:
        claim["note"] = "; ".join(n for n in (note, claim.get("note", "")) if n)
    return claim
