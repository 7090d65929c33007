"""reports/mvu.md (shaped like Tables 5.1, 5.5, 5.6, 5.10, 5.17, the thesis's figures in their own column) and the
`claims` of stage mvu (pipeline/report/claims.py's schema)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from pipeline.report import markdown_table
from pipeline.report.claims import claim_from_outcomes, claims_markdown, t_half_width
from pipeline.report.outcomes import CONTROL, TREATMENT, concat_outcomes, outcome_rows
from pipeline.report.trivial import qa_trivials

THESIS = {  # the thesis's figures (ES-S accuracy %, Tables 5.1 / 5.5 / 5.6 / 5.12), for their own column
    "just_llm": "45.8", "sf_vlm": "55.8", "goi": "56.4", "osl": "58.6", "omt": "60.3", "ls_naive": "58.2",
    "generation": "56.4",
}
LABELS = {
    "just_llm": "Just-LLM (no image)", "sf_vlm": "SF-VLM (centre frame)", "goi": "+GOI", "osl": "+OSL",
    "omt": "+OMT (MVU, LS)", "ls_naive": "MVU, LS-Naive (candidates not in the prompt)",
    "omt_other_video": "control: OMT of another video", "frame_other_video": "control: another video's frame",
    "oracle_osl": "oracle OSL (the world's exact boxes)", "oracle_omt": "oracle OMT (the world's exact boxes)",
    "generation": "MVU, generation-and-match (MiniLM)", "zero_shot": "thesis protocol, zero-shot (untuned model)",
    "just_llm_text": "Just-LLM, the text LLM (mvu.text_llm)", "nway_sf_vlm": "N-way, SF-VLM (11 motion labels)",
    "nway_omt": "N-way, +OMT (11 motion labels)",
}


def label(row: str) -> str:
    """A row's name in the tables, the parametrised rows included."""
    if row in LABELS:
        return LABELS[row]
    kind, n = row.rsplit("_", 1)
    n = n.removesuffix("f")
    return {"omt": f"+OMT on {n} frames", "llovi": f"LLoVi-style descriptions of {n} frames",
            "multi_frame": f"multi-frame V-LLM, {n} frame(s) pooled, untuned"}[kind]


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.1f}"


def _ci(r: dict[str, Any]) -> str:
    return "—" if r.get("ci95") is None else f"[{_pct(r['ci95'][0])}, {_pct(r['ci95'][1])}]"


def seed_mean_accuracy(per_seed: Sequence[Sequence[float]]) -> dict[str, Any]:
    """A row's accuracy over seeds × questions and its descriptive 95 % interval over questions, each question's
    answers averaged over the seeds (the seeds' answers to one question are not independent); n: answers scored."""
    a = np.asarray(per_seed, float)
    if a.size == 0:
        return {"accuracy": None, "ci95": None, "n": 0}
    mean, half = float(np.mean(a.ravel())), t_half_width(a.reshape(len(a), -1).mean(0))
    return {"accuracy": mean, "ci95": None if half is None else [mean - half, mean + half], "n": int(a.size)}


def ablation_accuracy(m: dict[str, Any], row: str) -> float | None:
    """A row's accuracy on the ablation questions (a main row's from its share of them), over the seeds."""
    if row in m["correct"]:
        return float(np.mean(m["correct"][row]))
    return m["rows"][row]["accuracy"]


# --- the claims' outcome table (reports/outcomes/mvu.parquet) ------------------------------------------------------

OMT_MOTION, LS_GENERATION, METAWORLD = "mvu_omt_motion", "mvu_ls_vs_generation", "mvu_vs_just_llm_metaworld"


def qa_frame(questions: Sequence[Any]) -> pd.DataFrame:
    """Questions (questions.Question: video_id, question, candidates, answer_idx, qtype) as qa_trivials' frame."""
    return pd.DataFrame({"video_id": [q.video_id for q in questions], "question": [q.question for q in questions],
                         "candidates": [list(q.candidates) for q in questions],
                         "answer_idx": [int(q.answer_idx) for q in questions],
                         "qtype": [q.qtype for q in questions]})


def question_ids(questions: Sequence[Any]) -> list[str]:
    """Stable item ids "<video_id>/<question>"; a question string its video asks twice also gets its index among
    that video's questions (as listed), "<video_id>/<question>/<k>"."""
    ids = [f"{q.video_id}/{q.question}" for q in questions]
    repeated = {i for i, n in Counter(ids).items() if n > 1}
    index: Counter[str] = Counter()
    out = []
    for q, i in zip(questions, ids, strict=True):
        out.append(f"{i}/{index[q.video_id]}" if i in repeated else i)
        index[q.video_id] += 1
    return out


def claim_rows(claim: str, items: Sequence[str], clusters: Sequence[str], seeds: Sequence[int],
               treatment: np.ndarray, control: np.ndarray, trivials: dict[str, np.ndarray],
               strata: Sequence[str] | str = "") -> pd.DataFrame:
    """One claim's outcome rows: treatment and control (seeds × items, the row k from the model of seeds[k]) and
    every trivial predictor (seed -1) on the same items."""
    if not len(items):
        return concat_outcomes([])
    frames = [outcome_rows(claim, arm, items, values[k], seed=s, clusters=clusters, strata=strata)
              for arm, values in ((TREATMENT, treatment), (CONTROL, control)) for k, s in enumerate(seeds)]
    frames += [outcome_rows(claim, name, items, v, clusters=clusters, strata=strata) for name, v in trivials.items()]
    return concat_outcomes(frames)


def _world_rows(m: dict[str, Any], claim: str, treatment: str, control: str, ablation: Sequence[Any],
                train: pd.DataFrame, keep: np.ndarray) -> pd.DataFrame:
    """A world-QA claim's rows on the ablation questions where `keep`: item = video/question, cluster = the video;
    the trivial predictors (the question-text prior included) scored on exactly these items."""
    ids = np.asarray(question_ids(ablation), dtype=object)[keep]
    items = qa_frame(ablation)[keep].reset_index(drop=True)
    t, c = (np.asarray(m["correct"][r], float)[:, keep] for r in (treatment, control))
    return claim_rows(claim, list(ids), list(items["video_id"]), m["finetune_seeds"], t, c,
                      qa_trivials(items, train) if len(items) else {})


def metaworld_item_id(it: dict[str, Any]) -> tuple[str, str]:
    """(item, cluster) of one MetaWorld demo: "<task>/<camera>/<seed>" in its start "<task>/<seed>"."""
    return f"{it['task']}/{it['camera']}/{it['seed']}", f"{it['task']}/{it['seed']}"


def _metaworld_rows(mw: dict[str, Any], items: Sequence[dict[str, Any]]) -> pd.DataFrame:
    """MVU (OMT) against Just-LLM on the test demos' instruction QA (Table 5.10), a start's cameras in one cluster,
    the task its stratum. The QA is evaluation only, so it has no training questions: the trivials learn from the
    other demos' questions (every split but test, as the stage asks them; pre-training tasks included)."""
    if len(items) != len(mw["correct"]["omt"]):
        raise ValueError(f"{len(items)} MetaWorld items for {len(mw['correct']['omt'])} scored episodes")
    test = np.array([it["split"] == "test" for it in items], bool)
    if not test.any():
        return concat_outcomes([])
    frame = qa_frame([it["question"] for it in items])
    scored = [it for it, k in zip(items, test, strict=True) if k]
    ids, clusters = (list(x) for x in zip(*map(metaworld_item_id, scored), strict=True))
    t, c = (np.asarray(mw["correct"][r], float)[None, test] for r in ("omt", "just_llm"))
    trivials = qa_trivials(frame[test].reset_index(drop=True), frame[~test].reset_index(drop=True))
    return claim_rows(METAWORLD, ids, clusters, [mw["model_seed"]], t, c, trivials,
                      strata=[it["task"] for it in scored])


def mvu_outcomes(m: dict[str, Any], ablation: Sequence[Any], train: Sequence[Any],
                 metaworld_items: Sequence[dict[str, Any]] | None = None) -> pd.DataFrame:
    """The claims' per-item outcome table from the metrics' per-question correctness (m["correct"], seeds ×
    ablation questions in `ablation`'s order, the seeds m["finetune_seeds"]) and, for MetaWorld, the per-episode
    answers of m["metaworld"] in `metaworld_items`' order (dicts with task, camera, seed, split, question)."""
    qtypes = [q.qtype for q in ablation]
    if qtypes != list(m["ablation_question_qtypes"]):
        raise ValueError("the ablation questions given are not the ones the metrics scored (question types differ)")
    train_frame = qa_frame(train)
    frames = [_world_rows(m, OMT_MOTION, "omt", "sf_vlm", ablation, train_frame,
                          np.array([q == "motion" for q in qtypes], bool)),
              _world_rows(m, LS_GENERATION, "omt", "generation", ablation, train_frame, np.ones(len(qtypes), bool))]
    if m.get("metaworld"):
        frames.append(_metaworld_rows(m["metaworld"], metaworld_items or []))
    return concat_outcomes(frames)


def mvu_claims(m: dict[str, Any], outcomes: pd.DataFrame, note: str = "") -> list[dict[str, Any]]:
    """+OMT against SF-VLM on the motion questions (Tables 5.5 / 5.15), likelihood selection against
    generation-and-match (Table 5.6), MVU against Just-LLM on the MetaWorld test demos (Table 5.10): every row the
    same fine-tuned model a seed, so the seeds are drawn jointly; `note` is added to every claim's."""
    world = {"interval_over": "videos", "interval_seeds": "joint"}
    claims = [
        claim_from_outcomes(outcomes, OMT_MOTION, "Tables 5.5 / 5.15", "+OMT answers the world's motion questions "
                            "better than SF-VLM (the same model, the centre frame alone)", "accuracy",
                            split=f"world {m['split']} videos, motion questions",
                            thesis_figure="+OMT 60.3 vs SF-VLM 55.8 (ES-S); 7.2 vs 3.6 (SSv2)",
                            thesis_gap=0.045, note=note, **world),  # Table 5.5: 60.3 − 55.8
        claim_from_outcomes(outcomes, LS_GENERATION, "Table 5.6", "likelihood selection beats generation-and-match "
                            "on the same inputs", "accuracy",
                            split=f"world {m['split']} videos, {', '.join(m['ablation_qtypes'])} questions",
                            thesis_figure="LS 60.3 vs generation 56.4 (ES-S); 2.42 s vs 12.7 s", thesis_gap=0.039,
                            note="; ".join(x for x in (f"forward passes a question: LS 1, generation "
                                                       f"{m['forward_passes']['generation']:.1f}", note) if x),
                            **world),  # Table 5.6: 60.3 − 56.4
    ]
    if m.get("metaworld"):
        claims.append(claim_from_outcomes(
            outcomes, METAWORLD, "Table 5.10", "MVU (OMT of the segmentation tracks) answers the MetaWorld "
            "instruction QA better than Just-LLM (the same model, no image)", "accuracy",
            split="test demos (one question an episode, its instruction among 5)",
            interval_over="starts (task, seed)", interval_seeds="joint",
            thesis_figure="MVU 30.4 vs Just-LLM 21.9 % (OpenX)", thesis_gap=0.085,  # Table 5.10: 30.4 − 21.9
            note="; ".join(x for x in ("evaluation only: one fine-tune seed's model, never trained on MetaWorld",
                                       note) if x)))
    return claims


def _row_table(m: dict[str, Any], names: list[str], qtypes: list[str], ablation: bool = False) -> str:
    """Rows with accuracy, interval and n; `ablation`: every row on the ablation questions alone (a main row's share
    of them read from its per-question correctness)."""
    rows = []
    for r in names:
        v = m["rows"][r]
        if ablation and r in m["correct"]:
            v = {**v, **seed_mean_accuracy(m["correct"][r])}
        rows.append([label(r), THESIS.get(r, "—"), _pct(v["accuracy"]), _ci(v), v["n"],
                     *[_pct(m["rows"][r]["per_qtype"].get(q, {}).get("accuracy")) for q in qtypes]])
    return markdown_table(["row", "thesis ES-S %", "ours %", "95 % interval", "n", *qtypes], rows)


def _open_section(oe: dict[str, Any] | None) -> list[str]:
    """Table 5.13's shape: open-ended answers judged correct, beside the majority answer and the thesis's rows."""
    if not oe:
        return []
    names = {"sf_vlm": "SF-VLM, generated", "omt": "MVU (+OMT), generated"}
    thesis = {"omt": "42.2"}
    rows = [[names[r], thesis.get(r, "—"), _pct(v["accuracy"]), _ci(v), f"{v['score']:.2f}", v["n"]]
            for r, v in oe["rows"].items()]
    t = oe["trivial"]["majority_answer"]
    rows.append(["trivial: the majority training answer of the question's type", "—", _pct(t["accuracy"]), _ci(t),
                 f"{t['score']:.2f}", t["n"]])
    ex = [[e["row"], e["question"], e["answer"], e["prediction"].replace("|", "\\|"), "yes" if e["correct"] else "no"]
          for e in oe["examples"]]
    return [f"\n## Open-ended QA (Table 5.13; thesis ActivityNet-QA: MVU 42.2, LLoVi 41.8, Video-ChatGPT 35.2 %), "
            f"{oe['n']} ablation questions, no candidates, judged by the {oe['judge']}\n",
            markdown_table(["row", "thesis A-QA %", "ours % judged correct", "95 % interval", "mean score 0–5", "n"],
                           rows),
            "\nExamples (first seed):\n", markdown_table(["row", "question", "answer", "generated", "correct"], ex)]


CLAIMS_HEADING = "\n## Claims\n"


def claims_section(claims: list[dict[str, Any]]) -> str:
    """The last section of reports/mvu.md: the claims table under its heading."""
    return "\n".join([CLAIMS_HEADING, claims_markdown(claims)])


def mvu_markdown(m: dict[str, Any]) -> str:
    qtypes = list(m["qtypes"])
    t, ta = m["trivial"], m["trivial_ablation"]
    counts = ", ".join(f"{k} {v}" for k, v in m["qtypes"].items())
    md = ["# Stage mvu: object-centric modalities as text, likelihood selection (thesis chapter 5)\n",
          f"World QA, {m['split']} split: {m['questions']['all']} questions ({counts}); the controls and ablations "
          f"on the {', '.join(m['ablation_qtypes'])} questions ({m['questions']['ablation']}). " + (
              f"Every row is the same V-LLM, fine-tuned once ({m['seeds']} seed(s)) on {m['questions']['train']} "
              "training questions with inputs drawn uniformly over the row configurations — a deviation: the thesis "
              "injects the modalities into a pretrained VLM with no training (§5.4), and no pretrained VLM exists at "
              "this tier." if m.get("finetune", True) else
              "Every row is the same pretrained V-LLM, untrained, as the thesis (§5.4).") +
          " The thesis column is EgoSchema-S (natural videos), beside ours on the shapes world: read them side by "
          "side, not as the same benchmark.\n",
          f"Trivial predictors, all questions: chance {_pct(t['chance'])} %, majority answer "
          f"{_pct(t['majority_answer'])} %, best constant position {_pct(t['best_position'])} %; on the "
          f"ablation questions {_pct(ta['chance'])} / {_pct(ta['majority_answer'])} / {_pct(ta['best_position'])} %.\n",
          "## Modality-constrained variants and the modalities (Tables 5.1, 5.5)\n",
          _row_table(m, ["just_llm", *(["just_llm_text"] if "just_llm_text" in m["rows"] else []), "sf_vlm", "goi",
                         "osl", "omt"], qtypes),
          "\n## Controls, oracles, prompt forms and generation (Tables 5.6, 5.12), "
          f"{', '.join(m['ablation_qtypes'])} questions\n",
          _row_table(m, ["sf_vlm", "omt", "ls_naive", "omt_other_video", "frame_other_video", "oracle_osl",
                         "oracle_omt", "generation", "zero_shot"], m["ablation_qtypes"], ablation=True),
          f"\nForward passes a question: likelihood selection 1 (the M candidates batched), generation "
          f"{m['forward_passes']['generation']:.1f} (one a generated token); wall times and questions / s in "
          "reports/timings/mvu.json.\n"]
    rows = m["rows"]
    frames = [f"omt_{n}f" for n in m["frame_counts"]["others"]]
    counts = sorted([(m["frame_counts"]["omt"], "omt"), *[(int(r[4:-1]), r) for r in frames]])
    llovi = sorted((r for r in rows if r.startswith("llovi_")), key=lambda r: int(r.split("_")[1]))
    multi = sorted((r for r in rows if r.startswith("multi_frame_")), key=lambda r: int(r.split("_")[2]))
    md += ["\n## Frame counts (Table 5.16; thesis MVU 60.3 / 60.4 / 60.4 / 61.2 % at 16 / 32 / 64 / 128 frames), "
           f"{', '.join(m['ablation_qtypes'])} questions\n",
           markdown_table(["frames", "+OMT %"], [[n, _pct(ablation_accuracy(m, r))] for n, r in counts]),
           "\n## LLoVi-style frame descriptions in place of the modality list (Table 5.7; thesis 55.8 / 56.2 % at "
           "8 / 16 frames against MVU's 60.3)\n",
           _row_table(m, ["omt", *llovi], m["ablation_qtypes"], ablation=True),
           "\n## N-way: every motion label a candidate, a generic question (Table 5.15; chance 1/11)\n",
           _row_table(m, ["nway_sf_vlm", "nway_omt"], ["motion"]),
           "\n## The multi-frame V-LLM, untuned (Table 5.18; thesis LLaVA 55.8 / 53.4 / 46.2 % at 1 / 8 / 16 frames)\n",
           _row_table(m, multi, m["ablation_qtypes"])]
    tok = m["tokens"]
    past = m.get("past_trained", {})
    trained = next((p["trained"] for p in past.values() if p["trained"]), None)
    md += ["\n## Context length (Table 5.17; thesis: LLoVi 1940, MVU 1124 tokens on ES-F)\n",
           f"Past the trained length: questions whose longest candidate sequence (BOS and visual tokens included) "
           f"runs past the {trained} positions the answering LM was built for; `mvu.max_positions` widens its RoPE "
           "context untrained (the fine-tune then trains on its rows' own lengths).\n" if trained else "",
           markdown_table(["row", "mean tokens (text + visual)", "longest", "past trained", "most over"],
                          [[label(r), f"{tok[r]:.0f}", past[r]["longest"] if r in past else "—",
                            f"{past[r]['over']} / {past[r]['questions']}" if r in past else "—",
                            past[r]["max_over"] if r in past else "—"] for r in tok])]
    tools = m["tools"]
    goi = tools["goi"]
    tr = tools["tracker"]
    md += ["\n## Tools (§5.3.1)\n",
           f"GOI names from `{tools['goi_source']}`. GOI against the world's objects on the captioned frames: "
           f"captioner precision {goi['captioner']['precision']:.3f} / recall {goi['captioner']['recall']:.3f}; "
           f"detector categories {goi['detector']['precision']:.3f} / {goi['detector']['recall']:.3f}. "
           f"Tracker (ours: Hungarian assignment of detections to tracks by appearance and 1 − IoU against a "
           f"constant-velocity prediction, in place of the single-object SiamMask [260]) against the world's exact "
           f"tracks: IDF1 {tr['idf1']:.3f}, {tr['num_switches']} identity switches.\n"]
    md += _open_section(m.get("open_ended"))
    mw = m.get("metaworld")
    if mw:
        names = ["just_llm", "sf_vlm", "omt", "omt_anonymous"]
        labels = {"just_llm": "Just-LLM", "sf_vlm": "SF-VLM", "omt": "MVU (OMT, segmentation tracks)",
                  "omt_anonymous": "MVU, object named \"object\" (no name leak)"}
        thesis = {"just_llm": "21.9", "sf_vlm": "23.5", "omt": "30.4"}
        rows = [[labels[r], thesis.get(r, "—"), _pct(mw["rows"][r]["accuracy"]), _ci(mw["rows"][r]),
                 mw["rows"][r]["n"], *[_pct(mw["per_camera"][c][r]["accuracy"]) for c in mw["per_camera"]]]
                for r in names]
        md += [f"\n## MetaWorld instruction QA (Tables 5.4 / 5.10; {mw['episodes']} demo episodes, 5 options, "
               f"chance {_pct(mw['chance'])} %, evaluation only)\n",
               markdown_table(["row", "thesis OpenX %", "ours %", "95 % interval", "n", *mw["per_camera"]], rows)]
    return "\n".join([*md, claims_section(m["claims"])])

