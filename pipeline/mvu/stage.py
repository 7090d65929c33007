"""Stage `mvu` (thesis chapter 5): the vision tools extract GOI / OSL / OMT from every shapes-world video
(data/mvu/modalities.parquet), one V-LLM is fine-tuned once on training-video QA drawn uniformly over the row
configurations (a deviation: no pretrained VLM exists here, §5.4 uses one untrained), and every row is that same
model given different inputs, answering by likelihood selection (eqs 5.4–5.5) on held-out videos; plus the
MetaWorld instruction QA (Tables 5.4 / 5.10), evaluation only.

The pieces, by job: questions.py (the QA items), rows.py (the rows and their inputs), world_tools.py (the tools on
the world), finetune.py, scoring.py (likelihood selection, accuracies, trivial predictors), generation.py (the
generation baseline and the open-ended rows), metaworld_qa.py; `run_mvu` below runs them in the thesis's order."""

from __future__ import annotations

import copy
import time
from collections import Counter
from pathlib import Path
from typing import Any

from pipeline.boxes.detect import ColourShapeDetector, OwlViTDetector
from pipeline.data.videos import WorldVideos
from pipeline.data.world import SPLITS
from pipeline.errors import ArtifactError
from pipeline.io import atomic_dir, check_replaceable, read_table
from pipeline.mvu.extract import Timer, write_modalities
from pipeline.mvu.finetune import fine_tune
from pipeline.mvu.generation import generate_and_match, open_ended, open_metrics
from pipeline.mvu.metaworld_qa import metaworld_items, score_metaworld
from pipeline.mvu.open_ended import Judgement, make_judge
from pipeline.mvu.params import MVUConfig
from pipeline.mvu.questions import read_questions, split_questions
from pipeline.mvu.report import mvu_claims, mvu_markdown, mvu_outcomes
from pipeline.mvu.rows import MAIN_ROWS, all_rows, row_questions
from pipeline.mvu.scoring import past_trained, prompt_tokens, row_metrics, score_row, text_llm_row, trivial_accuracy
from pipeline.mvu.tracker import Tracker
from pipeline.mvu.vlm import captioner, check_text_llm, frames_to_pixels, load_vlm
from pipeline.mvu.world_tools import world_modalities
from pipeline.report import write_report
from pipeline.report.outcomes import NO_SEED, outcomes_path, write_outcomes
from pipeline.train.device import resolve_device, set_deterministic


def run_mvu(cfg: MVUConfig, seed: int, world_dir: Path, demos_dir: Path, locvlm_dir: Path, out_dir: Path,
            model_dir: Path, reports_dir: Path, ckpt_dir: Path, *, device: str = "auto", deterministic: bool = True
            ) -> dict[str, Any]:
    """Stage entry point: data/mvu/modalities.parquet, models/mvu/seed<k> and reports/mvu.{json,md}."""
    start = time.perf_counter()
    set_deterministic(deterministic)
    check_replaceable(out_dir, "mvu")
    check_replaceable(model_dir, "mvu")
    dev = str(resolve_device(device))
    timer = Timer()
    if cfg.text_llm:
        check_text_llm(cfg.text_llm)  # a wrong folder is one error line now, not after the untuned rows
    # every row is scored on `device`: the answering V-LLM goes there once, and its fine-tunes stay there
    base = load_vlm(cfg.pretrained or Path(locvlm_dir) / cfg.vlm, cfg.max_positions, dev, llava=bool(cfg.pretrained))
    questions = read_questions(Path(world_dir) / "qa.parquet")
    world = WorldVideos.load(world_dir, SPLITS)
    splits = {v["video_id"]: v["split"] for v in read_table(Path(world_dir) / "videos.parquet", "videos").to_pylist()}

    # §5.3: the vision tools give every video its GOI / OSL / OMT lists, the rows' context
    detector = OwlViTDetector(cfg.tools.owlvit_dir, dev) if cfg.tools.detector == "owlvit" else ColourShapeDetector()
    tracker = Tracker(cfg.tools.feature_weight, cfg.tools.iou_weight, cfg.tools.max_cost, cfg.tools.max_age)
    ctx, tool_metrics = world_modalities(world, cfg, captioner(base), detector, tracker, timer)
    ids = list(world.ids)
    by_split = {s: [v for v in ids if splits[v] == s] for s in SPLITS}
    ctx.other = {v: vs[(k + 1) % len(vs)] for vs in by_split.values() for k, v in enumerate(vs)}  # same split

    # §5.6: the rows and the questions each is asked (the main rows all, the ablations the ablation types)
    rows = all_rows(cfg)
    train, items, abl_idx = split_questions(questions, splits, cfg.eval_split, cfg.ablation_qtypes)
    ablation = [items[i] for i in abl_idx]
    if not train or not ablation:
        raise ArtifactError(f"{world_dir}/qa.parquet: {len(train)} training questions and {len(ablation)} "
                            f"{cfg.eval_split} questions of types {cfg.ablation_qtypes}; make world.num_videos larger")
    asked = {r: row_questions(row, items if r in MAIN_ROWS else ablation) for r, row in rows.items()}

    from pipeline.text import load_encoder

    encoder = load_encoder()
    judge, judge_label = make_judge(cfg.open_ended.judge, cfg.open_ended.llm)
    opened: list[dict[str, list[tuple[str, Judgement]]]] = []
    per_seed: list[dict[str, list[bool]]] = []
    training, live = {}, Path(reports_dir) / "train" / "mvu"
    gen_tokens = 0
    base.eval()
    # §5.6.2: the rows scored with the untuned V-LLM (the thesis's protocol), and Just-LLM by a text LLM
    untuned = {r: score_row(base, row, asked[r], ctx, reduction=cfg.likelihood) for r, row in rows.items() if row.base}
    if cfg.text_llm:
        untuned["just_llm_text"], asked["just_llm_text"] = text_llm_row(cfg.text_llm, items, dev, cfg.likelihood), items
    with atomic_dir(model_dir, "mvu") as models_tmp:
        for k in range(cfg.seeds if cfg.finetune else 1):
            vlm = copy.deepcopy(base) if cfg.finetune else base
            if cfg.finetune:  # the one fine-tune (a deviation: §5.4 uses a pretrained V-LLM untrained)
                vlm, training[f"seed{k}"] = fine_tune(vlm, cfg, train, ctx, rows, seed=seed + k,
                                                      ckpt_dir=Path(ckpt_dir) / f"seed{k}", live_dir=live / f"seed{k}",
                                                      desc=f"mvu seed {k}", device=dev, timer=timer)
            # §5.2: the other rows by likelihood selection (eqs 5.4–5.5), then generation (Tables 5.6, 5.13)
            s = time.perf_counter()
            scored = {r: score_row(vlm, row, asked[r], ctx, reduction=cfg.likelihood) for r, row in rows.items()
                      if not row.base}
            timer.add("likelihood_selection", s, sum(len(asked[r]) for r in scored))
            s = time.perf_counter()
            scored["generation"], tokens = generate_and_match(vlm, encoder, ablation, ctx, cfg.max_new_tokens)
            timer.add("generation", s, len(ablation))
            gen_tokens += tokens
            s = time.perf_counter()
            opened.append(open_ended(vlm, cfg.open_ended.rows, ablation, ctx, judge, cfg.open_ended.max_new_tokens))
            timer.add("open_ended", s, len(ablation) * len(cfg.open_ended.rows))
            per_seed.append({**scored, **untuned})
            if cfg.finetune:  # an untuned model is its own folder already
                vlm.save_pretrained(models_tmp / f"seed{k}")
        finetune_seeds = [seed + k for k in range(len(per_seed))] if cfg.finetune else [NO_SEED]
        # §5.6.4: the MetaWorld instruction QA (Tables 5.4 / 5.10)
        metaworld, mw_items = None, None
        if cfg.metaworld:  # scored by the last fine-tune's model
            mw_items = metaworld_items(Path(demos_dir), cfg.metaworld_frames, seed)
            metaworld = score_metaworld(vlm, mw_items, finetune_seeds[-1], reduction=cfg.likelihood)
        # the report: every row's accuracy, the trivial predictors, the tools, context lengths and the claims
        asked["generation"] = ablation
        rows_out = {r: row_metrics(per_seed if r not in untuned else per_seed[:1], r, asked[r]) for r in asked}
        visual = int(base.visual_tokens(frames_to_pixels(ctx.frames[ids[0]][None])).shape[1])
        paired = [r for r in asked if asked[r] == ablation]  # rows asked exactly the ablation questions
        metrics = {
            "split": cfg.eval_split, "questions": {"all": len(items), "ablation": len(ablation),
                                                   "train": len(train)},
            "qtypes": dict(sorted(Counter(q.qtype for q in items).items())),
            "rows": rows_out, "trivial": trivial_accuracy(train, items),
            "trivial_ablation": trivial_accuracy(train, ablation),
            # the correctness of every row asked the ablation questions (seeds × questions): the claims' pairs
            "correct": {r: [[int(s[r][i]) for i in abl_idx] if r in MAIN_ROWS else [int(c) for c in s[r]]
                            for s in per_seed] for r in [*MAIN_ROWS, *paired]},
            "ablation_question_qtypes": [q.qtype for q in ablation],
            "seeds": len(per_seed), "finetune_seeds": finetune_seeds, "finetune": cfg.finetune,
            "tools": tool_metrics, "training": training,
            "tokens": {r: prompt_tokens(base, row, asked[r], ctx, visual) for r, row in rows.items()},
            "past_trained": {r: past_trained(base, row, asked[r], ctx, visual) for r, row in rows.items()},
            "forward_passes": {"likelihood_selection": 1.0,
                               "generation": gen_tokens / max(len(per_seed) * len(ablation), 1)},
            "metaworld": metaworld, "ablation_qtypes": list(cfg.ablation_qtypes),
            "open_ended": open_metrics(opened, judge, judge_label, train, ablation),
            "frame_counts": {"omt": cfg.tools.detect_frames, "others": list(cfg.frame_counts)},
        }
        outcomes = mvu_outcomes(metrics, ablation, train, mw_items)
        metrics["claims"] = mvu_claims(metrics, outcomes)
    with atomic_dir(out_dir, "mvu") as tmp:
        write_modalities(tmp / "modalities.parquet",
                         [(v, "tools", ctx.tools[v]) for v in ids] + [(v, "oracle", ctx.oracle[v]) for v in ids])
    total = time.perf_counter() - start
    timings = {"seconds": round(total, 2), "tools": {k: round(v, 3) for k, v in timer.seconds.items()},
               "calls": timer.calls,
               "questions_per_s": {k: timer.calls[k] / max(timer.seconds[k], 1e-9)
                                   for k in ("likelihood_selection", "generation") if k in timer.calls}}
    write_outcomes(outcomes_path(reports_dir, "mvu"), outcomes)
    write_report(reports_dir, "mvu", metrics, mvu_markdown(metrics), timings=timings)
    print(f"mvu: {len(items)} {cfg.eval_split} questions; SF-VLM {rows_out['sf_vlm']['accuracy']:.3f}, MVU (OMT) "
          f"{rows_out['omt']['accuracy']:.3f}; {total:.1f} s")
    return metrics
