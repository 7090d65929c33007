"""reports/locvlm.md (the two arms side by side, the thesis's rows in labelled columns, the claims' table), its
over-seeds rows (mean ± 95 % interval) and the page of localisation examples drawn on held-out frames."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.io import atomic_path
from pipeline.locvlm.claims import ARMS, THESIS_HAL_ADE, THESIS_TABLE_4_3, THESIS_TABLE_4_8
from pipeline.report import markdown_table
from pipeline.report.claims import claims_markdown, t_half_width

POPE_KEYS = ("accuracy", "precision", "recall", "f1", "yes_ratio")
# Table 4.7 (accuracy %): Hal-Act (absent actions)
THESIS_HAL_ACT = {"image_model": None, "vid_b": 68.7, "vid_b_plus": 72.4, "Video-ChatGPT": 50.6}


def interval95(values: list[float]) -> dict[str, Any]:
    """Mean and 95 % t-interval half-width (None for one value): a descriptive row of the over-seeds table."""
    v = np.asarray(values, float)
    return {"mean": float(v.mean()), "ci95": t_half_width(v), "values": v.tolist()}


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


def _pct(v: float | None) -> Any:
    return "" if v is None else 100 * v


def locvlm_markdown(m: dict[str, Any]) -> str:
    """reports/locvlm.md from the stage's metrics (reports/locvlm.json)."""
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
