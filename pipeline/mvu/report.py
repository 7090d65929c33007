"""reports/mvu.md (shaped like Tables 5.1, 5.5, 5.6, 5.10, 5.17, the thesis's figures in their own column) and the
`claims` of stage mvu (pipeline/report/claims.py's schema)."""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.report import markdown_table
from pipeline.report.claims import claims_markdown, interval95, make_claim, verdict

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
EQUIVALENCE_MARGIN = 0.10  # ours: "near chance" = Just-LLM's accuracy within 10 points of 1/5


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.1f}"


def _ci(r: dict[str, Any]) -> str:
    return "—" if r.get("ci95") is None else f"[{_pct(r['ci95'][0])}, {_pct(r['ci95'][1])}]"


def ablation_accuracy(m: dict[str, Any], row: str) -> float | None:
    """A row's accuracy on the ablation questions (a main row's from its share of them), over the seeds."""
    if row in m["correct"]:
        return float(np.mean(m["correct"][row]))
    return m["rows"][row]["accuracy"]


def _paired_questions(m: dict[str, Any], treatment: str, control: str, qtype: str | None = None) -> list[float]:
    """Per-question differences treatment − control on the ablation questions (of `qtype` only when given), each
    averaged over the fine-tune seeds."""
    keep = [i for i, q in enumerate(m["ablation_question_qtypes"]) if qtype is None or q == qtype]
    t = np.mean(np.asarray(m["correct"][treatment], float), 0)[keep]
    c = np.mean(np.asarray(m["correct"][control], float), 0)[keep]
    return list(t - c)


def _near_chance(mw: dict[str, Any]) -> dict[str, Any]:
    """Table 5.10's claim that Just-LLM is at chance on robotics QA, as an equivalence: diff = margin − |acc − 1/5|
    (positive inside the margin), its interval from the accuracy's."""
    r, chance = mw["rows"]["just_llm"], mw["chance"]
    acc, ci = r["accuracy"], r["ci95"]
    claim = make_claim("mvu_just_llm_metaworld_chance", "Table 5.10",
                       f"Just-LLM is at chance on the MetaWorld instruction QA (ours: within ±{EQUIVALENCE_MARGIN:g} "
                       "of 1/5)", "accuracy", acc, chance, n=r["n"], trivial=("random choice", chance),
                       thesis_figure="Just-LLM 21.9 % vs random 22.1 %",
                       note="an equivalence claim: diff = margin − |accuracy − chance|")
    if acc is not None:
        claim["diff"] = EQUIVALENCE_MARGIN - abs(acc - chance)
        if ci is not None:
            far = max(abs(ci[0] - chance), abs(ci[1] - chance))
            near = 0.0 if ci[0] <= chance <= ci[1] else min(abs(ci[0] - chance), abs(ci[1] - chance))
            claim["ci95"], claim["interval_over"] = [EQUIVALENCE_MARGIN - far, EQUIVALENCE_MARGIN - near], "items"
        claim["verdict"] = verdict(claim["ci95"], None if ci is None else acc, None, "higher")
    return claim


def mvu_claims(m: dict[str, Any]) -> list[dict[str, Any]]:
    """+OMT against SF-VLM on motion questions (Tables 5.5 / 5.15), LS against generation-and-match (Table 5.6),
    paired per question (averaged over seeds); Just-LLM at chance on MetaWorld (Table 5.10)."""
    rows, triv = m["rows"], m["trivial_ablation"]
    best = max(triv["majority_answer"] or 0.0, triv["best_position"])
    common = {"n": m["questions"]["ablation"], "seeds": m["seeds"], "over": "questions", "split": m["split"],
              "trivial": ("best of majority answer / constant position", best)}
    omt_diffs = _paired_questions(m, "omt", "sf_vlm", "motion")
    motion_n = len(omt_diffs)
    claims = [
        make_claim("mvu_omt_motion", "Tables 5.5 / 5.15", "+OMT answers the world's motion questions better than "
                   "SF-VLM (the same model, the centre frame alone)", "accuracy",
                   rows["omt"]["per_qtype"].get("motion", {}).get("accuracy"),
                   rows["sf_vlm"]["per_qtype"].get("motion", {}).get("accuracy"),
                   diffs=omt_diffs, thesis_figure="+OMT 60.3 vs SF-VLM 55.8 (ES-S); 7.2 vs 3.6 (SSv2)",
                   **{**common, "n": motion_n}),
        make_claim("mvu_ls_vs_generation", "Table 5.6", "likelihood selection beats generation-and-match on the same "
                   "inputs", "accuracy", ablation_accuracy(m, "omt"), ablation_accuracy(m, "generation"),
                   diffs=_paired_questions(m, "omt", "generation"),
                   thesis_figure="LS 60.3 vs generation 56.4 (ES-S); 2.42 s vs 12.7 s",
                   note=f"forward passes a question: LS 1, generation {m['forward_passes']['generation']:.1f}",
                   **common),
    ]
    if m.get("metaworld"):
        claims.append(_near_chance(m["metaworld"]))
    return claims


def _row_table(m: dict[str, Any], names: list[str], qtypes: list[str], ablation: bool = False) -> str:
    """Rows with accuracy, interval and n; `ablation`: every row on the ablation questions alone (a main row's share
    of them read from its per-question correctness)."""
    rows = []
    for r in names:
        v = m["rows"][r]
        if ablation and r in m["correct"]:
            flat = [float(c) for seed in m["correct"][r] for c in seed]
            mean, ci = interval95(flat)
            v = {**v, "accuracy": mean, "ci95": ci, "n": len(flat)}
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
    md += ["\n## Context length (Table 5.17; thesis: LLoVi 1940, MVU 1124 tokens on ES-F)\n",
           markdown_table(["row", "mean tokens (text + visual)"], [[label(r), f"{tok[r]:.0f}"] for r in tok])]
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
    md += ["\n## Claims\n", claims_markdown(m["claims"])]
    return "\n".join(md)

