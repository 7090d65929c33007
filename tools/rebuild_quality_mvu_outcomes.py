"""Rebuild the claims of the kept quality MVU run (results/quality/mvu.json) from its stored per-question
correctness, with no rerun: its models were not kept, but every row's answers are (m["correct"]: seeds × ablation
questions in the stage's order; m["metaworld"]["correct"]: one answer a demo episode, by episode id).

The items those answers belong to are regenerated: the quality shapes world (stage world's generator at
params.yaml + configs/quality.yaml's `world`, as `make quality` applies it; numpy only, about a minute, into a
temporary folder) gives the question ids, the training questions and the ablation order exactly as the stage
ordered them (pipeline.mvu.questions.split_questions); the quality demos' episode list
(pipeline.data.demos.episode_specs at the tier's `demos`, no rendering) gives the MetaWorld episodes, their splits
and questions (pipeline.mvu.metaworld_qa.metaworld_questions). Both are checked against what mvu.json records before
anything is written.
Then, through the stage's own functions (pipeline.mvu.report.mvu_outcomes / mvu_claims):

    results/quality/outcomes/mvu.parquet     the claims' per-item outcome table
    results/quality/mvu.json                 `claims` rewritten (plus finetune_seeds, metaworld.model_seed)
    results/quality/mvu.json                 the rows' descriptive intervals over questions (intervals_over_questions)
    results/quality/mvu.md                   re-rendered from the updated JSON

    python tools/rebuild_quality_mvu_outcomes.py
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.config import merge, parse_params, read_yaml
from pipeline.io import read_table, write_json, write_text
from pipeline.mvu.metaworld_qa import metaworld_questions
from pipeline.mvu.questions import read_questions, split_questions
from pipeline.mvu.report import mvu_claims, mvu_markdown, mvu_outcomes, seed_mean_accuracy
from pipeline.mvu.scoring import accuracy, trivial_accuracy
from pipeline.params import Params
from pipeline.report.outcomes import NO_SEED, outcomes_path, write_outcomes

TIER_SECTIONS = ("world", "demos", "mvu")  # `make quality STAGES="world demos mvu"`: the sections it applied


def tier_params(params: Path, tier: Path) -> Params:
    """params.yaml with the tier file's sections of the stages the kept run applied (pipeline.tiers.tier_args)."""
    extra = read_yaml(tier)
    return parse_params(merge(read_yaml(params), {k: extra[k] for k in TIER_SECTIONS if k in extra}), Params,
                        f"{params} + {tier}")


def check(what: str, ours: Any, kept: Any) -> None:
    if ours != kept:
        raise SystemExit(f"regenerated {what} {ours!r} differ from the kept mvu.json's {kept!r}: not rebuilt")


def world_questions(p: Params, m: dict[str, Any]) -> tuple[list, list]:
    """(ablation questions, training questions) of the regenerated quality world, checked against the kept run."""
    from pipeline.data.world import run_world

    with tempfile.TemporaryDirectory() as tmp:
        run_world(p.world, p.seed, Path(tmp) / "world", Path(tmp) / "reports")
        questions = read_questions(Path(tmp) / "world" / "qa.parquet")
        splits = {v["video_id"]: v["split"] for v in read_table(Path(tmp) / "world" / "videos.parquet",
                                                                   "videos").to_pylist()}
    train, items, abl_idx = split_questions(questions, splits, p.mvu.eval_split, p.mvu.ablation_qtypes)
    ablation = [items[i] for i in abl_idx]
    check("question counts", {"all": len(items), "ablation": len(ablation), "train": len(train)}, m["questions"])
    check("question types", dict(sorted(Counter(q.qtype for q in items).items())), m["qtypes"])
    check("ablation question order", [q.qtype for q in ablation], m["ablation_question_qtypes"])
    # the trivials the stage stored, from the candidates and answers: the questions themselves match
    check("trivial accuracies", trivial_accuracy(train, items), m["trivial"])
    check("ablation trivial accuracies", trivial_accuracy(train, ablation), m["trivial_ablation"])
    return ablation, train


def metaworld_episodes(p: Params, mw: dict[str, Any], demos_report: dict[str, Any]) -> list[dict[str, Any]]:
    """The quality demos' episodes as the stage's MetaWorld items (no frames), by episode id, with their questions;
    checked against the kept demos report and the kept per-camera accuracies."""
    from pipeline.data import metaworld as mwenv
    from pipeline.data.demos import episode_id, episode_specs

    specs = episode_specs(p.demos)
    check("demo episodes", len(specs), demos_report["episodes_kept"])  # every attempted episode was kept
    check("demo episodes by split", dict(sorted(Counter(s.split for s in specs).items())),
          dict(sorted(demos_report["episodes_kept_by_split"].items())))
    episodes = sorted(({"episode_id": episode_id(s.task, s.camera, s.seed), "task": s.task, "camera": s.camera,
                        "seed": s.seed, "split": s.split, "instruction": mwenv.INSTRUCTIONS[s.task]} for s in specs),
                      key=lambda e: e["episode_id"])
    check("MetaWorld episodes", len(episodes), mw["episodes"])
    for e, q in zip(episodes, metaworld_questions(episodes, p.seed), strict=True):
        e["question"] = q
    for camera, kept in mw["per_camera"].items():  # the episode order: each camera's answers give its accuracy
        for row, answers in mw["correct"].items():
            ours = accuracy([bool(c) for c, e in zip(answers, episodes, strict=True) if e["camera"] == camera])
            check(f"MetaWorld {row} accuracy on {camera}", (ours["accuracy"], ours["n"]),
                  (kept[row]["accuracy"], kept[row]["n"]))
    return episodes


def intervals_over_questions(m: dict[str, Any]) -> list[str]:
    """Each fine-tuned row's descriptive interval (overall and per question type) over questions with each question's
    seeds averaged, as the stage now computes it (pipeline.mvu.report.seed_mean_accuracy), from the kept per-question
    answers: possible where those answers cover every question (the ablation questions are all of them). Rows
    answered once (untuned, n = the questions) are over questions already; the N-way and open-ended rows kept no
    per-question answers and keep theirs. Returns the rows changed; the accuracies and counts are checked first."""
    if m["questions"]["ablation"] != m["questions"]["all"]:
        return []
    qtypes, changed = m["ablation_question_qtypes"], []
    for row, per_seed in m["correct"].items():
        kept = m["rows"][row]
        if kept["n"] == len(per_seed[0]):
            continue
        parts = {None: per_seed, **{q: [[c for c, t in zip(s, qtypes, strict=True) if t == q] for s in per_seed]
                                    for q in kept["per_qtype"]}}
        for q, answers in parts.items():
            new, old = seed_mean_accuracy(answers), kept if q is None else kept["per_qtype"][q]
            check(f"{row} {q or 'all'} accuracy and n", (round(new["accuracy"], 12), new["n"]),
                  (round(old["accuracy"], 12), old["n"]))
            old["ci95"] = new["ci95"]
        changed.append(row)
    return changed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--folder", type=Path, default=Path("results/quality"))
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--tier", type=Path, default=Path("configs/quality.yaml"))
    args = ap.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            check=True).stdout.strip()
    path = args.folder / "mvu.json"
    m = json.loads(path.read_text())
    p = tier_params(args.params, args.tier)
    check("fine-tune seeds", m["seeds"], p.mvu.seeds if p.mvu.finetune else 1)
    ablation, train = world_questions(p, m)
    m["finetune_seeds"] = [p.seed + k for k in range(m["seeds"])] if m["finetune"] else [NO_SEED]
    episodes = None
    if m.get("metaworld"):
        m["metaworld"]["model_seed"] = m["finetune_seeds"][-1]  # the stage scores MetaWorld with the last model
        episodes = metaworld_episodes(p, m["metaworld"], json.loads((args.folder / "demos.json").read_text()))
    outcomes = mvu_outcomes(m, ablation, train, episodes)
    write_outcomes(outcomes_path(args.folder, "mvu"), outcomes)
    m["claims"] = mvu_claims(m, outcomes, note=f"rebuilt at {commit} from the kept per-question answers of "
                                               "mvu.json (tools/rebuild_quality_mvu_outcomes.py, no rerun)")
    rows = intervals_over_questions(m)
    write_json(path, m)
    # the whole page re-rendered from the kept JSON (its tables in the JSON's key order)
    write_text(args.folder / "mvu.md", mvu_markdown(m))
    print(f"row intervals over questions (seeds averaged): {', '.join(rows) or 'none'}")
    for c in m["claims"]:
        t = c["trivial"]
        print(f"{c['id']}: diff {c['diff']:.4f} {np.round(c['ci95'], 4).tolist()}, trivial {t['name']} "
              f"{t['value']:.4f} {np.round(c['ci95_trivial'], 4).tolist()}, {c['verdict']}")


if __name__ == "__main__":
    main()
