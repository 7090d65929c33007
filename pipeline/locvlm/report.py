"""reports/locvlm.md (the two arms side by side, the thesis's rows in labelled columns) and the page of
localisation examples drawn on held-out frames."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.io import atomic_path
from pipeline.report import markdown_table
from pipeline.report.claims import claim_from_outcomes, claims_markdown, t_half_width
from pipeline.report.outcomes import CONTROL, NO_SEED, TREATMENT, concat_outcomes, outcome_rows
from pipeline.report.trivial import keyed_prior, qa_trivials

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
POPE_KEYS = ("accuracy", "precision", "recall", "f1", "yes_ratio")
# Table 4.7 (accuracy %): Hal-ADE (categories unseen in instruction tuning) and Hal-Act (absent actions)
THESIS_HAL_ADE = {"LLaVA": 53.8, "LocVLM-B": 75.2}
THESIS_HAL_ACT = {"image_model": None, "vid_b": 68.7, "vid_b_plus": 72.4, "Video-ChatGPT": 50.6}


def interval95(values: list[float]) -> dict[str, Any]:
    """Mean and 95 % t-interval half-width (None for one value): a descriptive row of the over-seeds table."""
    v = np.asarray(values, float)
    return {"mean": float(v.mean()), "ci95": t_half_width(v), "values": v.tolist()}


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


def _pct(v: float | None) -> Any:
    return "" if v is None else 100 * v


def locvlm_markdown(m: dict[str, Any]) -> str:
    arms, d = m["arms"], m["data"]
    train = [[k, v["first_loss"], v["last_loss"], v.get("probe_before", ""), v.get("probe_after", ""), 100 * v["fall"]]
             for k, v in m["training"].items()]
    loc = [[arm, a["locpred"]["items"], _pct(a["locpred"]["parse_rate"]), _pct(a["locpred"]["template_rate"]),
            a["locpred"]["mean_iou"], a["locpred"].get("mean_box_iou", ""), a["locpred"].get("any_object_iou", ""),
            a["locpred"].get("mean_box_any_object_iou", ""), a["locpred"].get("best_box_iou", ""),
            a["locpred"].get("best_box_any_object_iou", ""), _pct(a["negpred"]["rejects"]),
            _pct(a["region_description"]["meteor"])]
           for arm, a in arms.items()]
    synonyms = any(a["region_description"]["wordnet"] for a in arms.values())
    spatial = []
    for kind in ("direct", "in_context"):
        for phrasing in ("thesis", "training"):
            key = kind if phrasing == "thesis" else f"{kind}_training_phrasing"
            for arm, a in arms.items():
                s = a["spatial"].get(key, {})
                thesis = THESIS_TABLE_4_3[kind]["LLaVA" if arm == "baseline" else "LocVLM-B"][0]
                spatial.append([kind, phrasing, arm, s.get("items", 0), _pct(s.get("accuracy")),
                                _pct(s.get("greedy_accuracy")), _pct(s.get("likelihood_accuracy")),
                                _pct(s.get("majority")), thesis if phrasing == "thesis" else ""])
    pope = []
    for setting in ("random", "popular", "adversarial", "novel"):
        for arm, a in arms.items():
            if setting not in a["pope"]:
                continue
            p = a["pope"][setting]
            who = "LLaVA" if arm == "baseline" else "LocVLM-B"
            thesis = THESIS_HAL_ADE[who] if setting == "novel" else THESIS_TABLE_4_8[setting][who][3]
            pope.append([setting, arm, p["items"], *[_pct(p["generation"][k]) for k in POPE_KEYS],
                         _pct(p["likelihood"]["accuracy"]), _pct(p["likelihood"]["f1"]), thesis])
    mech = m["mechanics"]
    return "\n".join([
        "# locvlm: localisation instruction tuning of a visual LLM (thesis chapter 4)\n",
        (f"Vision tower (stage itp, frozen) → {m['adapter']} adapter → a small Llama with a digit-splitting "
         f"BPE ({d['vocab']} tokens). " if d.get("model") != "llava" else
         "A LLaVA checkpoint (locvlm.pretrained): its vision tower (frozen), projector and LLM. ")
        + f"Coordinates as `{m['codec']}` {m['form']}es ({m['bins']} bins). Both arms share "
        "the LM pre-training (fixture only) and stage 1 (adapter on captions); in stage 2 the baseline arm trains "
        "on captions and ordinary QA, the LocVLM arm on the same items at every step plus "
        f"{', '.join(m['objectives'])} ({d['localisation_items']} items, {m.get('localisation_batch', '—')} a step). "
        f"Held-out: {d['test_videos']} test "
        "videos of the shapes world. The thesis's figures come from COCO at paper scale: they are in their own "
        "columns and are not this run's.\n",
        "## The thesis's claims on this run\n",
        "The LocVLM arm against the baseline arm on the same test items (both trained per stage-2 seed), from the "
        "per-item outcomes of `reports/outcomes/locvlm.parquet`; intervals a bootstrap over test videos, seeds a "
        "second level drawn per arm; POPE and Hal-ADE judged on accuracy (Tables 4.7, 4.8), F1 in the note; the best "
        "trivial predictor on the same items beside each (QA: chance, majority answer, constant position, shortest / "
        "longest candidate, question prior, POPE's object prior; LocPred: the mean and the best constant box).\n",
        claims_markdown(m["claims"]),
        "## Mechanics (fixture acceptance)\n",
        f"Smallest training-loss fall: {100 * mech['min_loss_fall']:.1f} % "
        + (f"(the loss on {mech['probe_batches']} fixed training batches before and after the phase, in eval mode; "
           "the first and last 5 steps' batch losses are beside it); " if "probe_batches" in mech else
           "(first / last 5 steps); ")
        + "LocPred answers "
        f"parsed by `decode_box`: {100 * mech['locpred_parse_rate']:.1f} %; sampling at temperature "
        f"{mech['temperature']} reproducible with a seed: {'yes' if mech['sampling_reproducible'] else 'NO'}.\n",
        markdown_table(["phase", "first 5 steps", "last 5 steps", "fixed batches before", "after", "fall %"], train),
        "## Localisation (LocPred, NegPred)\n",
        "Region description (§4.3.6): RevLoc's answers on held-out objects against \"There is a {label}.\", "
        "METEOR ×100 "
        + ("(nltk, with WordNet 3.0 synonyms from /usr/share/wordnet)" if synonyms else
           "(nltk, exact and stem matching only: no WordNet database here)")
        + "; thesis Table 4.9: LocVLM-B 11.0–26.2 on the RefCOCO splits, LLaVA 4.2–13.5. \"Any object\": the "
        "answer's best IoU with any of its frame's single-instance objects (far above the mean IoU: a box of the wrong "
        "object, the question's object not found), beside the mean box's.\n",
        markdown_table(["arm", "LocPred items", "parsed %", "templated %", "mean IoU", "mean training box IoU",
                        "any-object IoU", "mean box, any object", "best constant box IoU",
                        "best constant box, any object", "NegPred rejected %",
                        "region METEOR"], loc),
        *(["## What the LM could read\n",
           "A ridge probe from each arm's visual tokens (after the adapter, flattened in raster order) to each "
           "single-instance object's box, one per category: fitted on the training frames, its strength chosen on "
           "the world's val frames, scored once on the test objects of LocPred; and LocPred by generation on "
           "training objects. Beside both, the mean training box (the trivial predictor) on the same objects. A "
           "probe at the mean box means the tokens do not carry the position; LocPred near the mean box on "
           "training images means the model did not learn to read it.\n",
           markdown_table(["arm", "probe test IoU", "probe val IoU", "probe train IoU", "mean box (test)",
                           "LocPred test IoU", "LocPred train IoU", "mean box (train items)", "train items"],
                          [[arm, r["probe"]["test_iou"], r["probe"]["val_iou"], r["probe"]["train_iou"],
                            r["probe"]["mean_box_test_iou"], a["locpred"]["mean_iou"], r["locpred_train"]["mean_iou"],
                            r["locpred_train"]["mean_box_iou"], r["locpred_train"]["items"]]
                           for arm, a in arms.items() for r in [a["readable"]]])]
          if all("readable" in a for a in arms.values()) else []),
        "## Spatial reasoning, left / right (§4.5.5)\n",
        "Accuracy %: §4.5.5's keyword rule (the target word in the answer) on answers sampled at the temperature "
        "of §4.3.1 (the mean over the samples; the claims' measure), on greedy answers, and the likelihood of "
        "`left.` against `right.`; the majority class of the test targets beside them (the claims judge against "
        "the best of the QA family of trivial predictors on the same questions). The target is the side of the "
        "question's second object relative to its first, in the question, the in-context examples and the answer. "
        "Phrasing: the thesis's \"Which side of A is B located?\", or the training QA's \"Is the B to "
        "the left or to the right of the A?\". Thesis: Table 4.3 (LLaVA for the baseline arm, LocVLM-B for ours).\n",
        markdown_table(["setting", "phrasing", "arm", "items", "sampled", "greedy", "likelihood", "majority",
                        "thesis"], spatial),
        "## Object hallucination, POPE-style\n",
        "\"Is there a {object} in the image?\" for present objects and as many absent ones (random, the most frequent "
        "absent — popular —, the most co-occurring — adversarial); `novel`: only objects of the shapes kept out of "
        f"stage 2 ({', '.join(d.get('novel_shapes', [])) or 'none'}; the Hal-ADE analog). Generation's metrics, "
        "likelihood's accuracy and F1; thesis: F1 of Table 4.8 for POPE's settings, Hal-ADE accuracy of Table 4.7 "
        "for novel.\n",
        markdown_table(["negatives", "arm", "items", "accuracy", "precision", "recall", "F1", "yes %",
                        "likelihood acc.", "likelihood F1", "thesis"], pope),
        *(["## Image VQA (Table 4.4 analog)\n",
           "Held-out 5-way static / spatial / presence questions of the shapes world, asked about each evaluated "
           "frame, by likelihood over the candidates (the novel shapes are among the answers of both arms); thesis "
           "Table 4.4, zero-shot GQA top-1: LLaVA-v1 44.7, LocVLM-B 47.3.\n",
           markdown_table(["arm", "items", "accuracy", *sorted(arms["baseline"]["vqa"]["by_type"])],
                          [[arm, a["vqa"]["items"], _pct(a["vqa"]["accuracy"]),
                            *[_pct(x) for _, x in sorted(a["vqa"]["by_type"].items())]] for arm, a in arms.items()]
                          + [[f"trivial: {name}", arms["locvlm"]["vqa"]["items"], _pct(value),
                              *[""] * len(arms["baseline"]["vqa"]["by_type"])]
                             for name, value in [tuple(arms["locvlm"]["vqa"]["trivial"].values())]])]
          if all("vqa" in a for a in arms.values()) else []),
        *(["## Video stage (Table 4.11 analog)\n",
           f"The LocVLM arm on {m['video']['data']['frames']} uniform frames a video (spatio-temporal pooling, "
           "§4.5.4): as trained on images, Vid-B (adapter on the world's video QA), Vid-B+ (adapter + LM on video QA "
           f"plus LocPred / NegPred / RevLoc of static objects, {m['video']['data']['static_object_items']} items). "
           "Held-out 5-way video QA accuracy % by likelihood; thesis: ActivityNet-QA top-1 (Table 4.11, "
           "37.4 without the video objectives, 38.2 with all three).\n",
           markdown_table(["model", "items", "accuracy", *sorted(m["video"]["image_model"]["by_type"])],
                          [[name, v["items"], _pct(v["accuracy"]), *[_pct(x) for _, x in sorted(v["by_type"].items())]]
                           for name, v in m["video"].items() if name not in ("data", "absent_actions")]),
           "Absent actions (the Hal-Act analog): \"Is there an object that <verb> in the video?\" for the video's "
           "motion and one it lacks; thesis: Hal-Act accuracy of Table 4.7 (Video-ChatGPT 50.6).\n",
           markdown_table(["model", "items", "accuracy", "yes %", "likelihood acc.", "thesis"],
                          [[name, v["items"], _pct(v["generation"]["accuracy"]), _pct(v["generation"]["yes_ratio"]),
                            _pct(v["likelihood"]["accuracy"]), THESIS_HAL_ACT.get(name) or ""]
                           for name, v in m["video"]["absent_actions"].items()])] if m.get("video") else []),
        *(["## Pseudo-captions (self-training, §4.2.4)\n",
           f"The stage-1 model described {m['pseudo_captions']['described']} of "
           f"{m['pseudo_captions']['objects']} single-instance training objects with §4.5.3's prompt (an answer "
           "holding digits or brackets is no description and is dropped); each "
           "description joins LocPred / RevLoc in place of the label (Table 4.10's PD; `-S locvlm.pseudo_captions=0` "
           "turns it off). First examples:\n",
           markdown_table(["object", "description"], [[e["category"], e["description"]]
                                                      for e in m["pseudo_captions"]["examples"]])]
          if m.get("pseudo_captions") else []),
        *(["## Over stage-2 seeds (the claims, mean ± 95 % interval)\n",
           markdown_table(["quantity", "mean", "± 95 %", "per seed"],
                          [[k, v["mean"], "" if v["ci95"] is None else v["ci95"],
                            ", ".join(f"{x:.3f}" for x in v["values"])]
                           for k, v in m["over_seeds"].items() if isinstance(v, dict)]),
           ] if m.get("over_seeds", {}).get("seeds", 1) > 1 else []),
        "## Left / right in the training corpus (Table 4.13)\n",
        "Training items (question and answer) holding the word, and each phrase's count, per arm; the thesis counts "
        "LLaVA-Instruct-80K: `the {}` 171 left / 1314 right, `{} side` 75 / 110, `to the {}` 80 / 93.\n",
        markdown_table(["arm", "word", "items with it", "the {}", "{} side", "to the {}"],
                       [[arm, w, c["texts"], c["the {} "], c["{} side"], c["to the {}"]]
                        for arm, k in m["keywords"].items() for w, c in k.items()]),
        "Examples: `plots/locvlm/examples.png`.\n",
    ])


def write_examples(path: Path, world: Any, test: dict[str, Any], arm: dict[str, Any], cfg: Any) -> Path:
    """LocPred examples on held-out frames: the true box (green) and the decoded answer (red), question below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipeline.locvlm.codecs import decode_box

    size = world.frames.shape[2]
    items = list(zip(test["locpred"], test["locpred_boxes"], strict=True))[:8]
    answers = [e["answer"] for e in arm["examples"]]
    fig, axes = plt.subplots(2, 4, figsize=(10, 5.6), squeeze=False)
    for ax, (it, box), answer in zip(axes.flat, items, answers, strict=False):
        ax.imshow(world.frames[it.video, it.frame])
        ax.add_patch(plt.Rectangle(box[:2], box[2] - box[0], box[3] - box[1], fill=False, color="lime", lw=1.5))
        try:
            x1, y1, x2, y2 = decode_box(answer, size, size, cfg.codec, cfg.bins)
            ax.add_patch(plt.Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, color="red", lw=1.5, ls="--"))
        except ValueError:
            pass
        ax.set_title(it.question.split(" in terms")[0].replace("Where is the object described ", "")[:38],
                     fontsize=7)
        ax.set_xlabel(answer[:40], fontsize=6)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in list(axes.flat)[len(items):]:
        ax.axis("off")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    return path
