"""Stage `locvlm`: a visual LLM on the shapes world (§4.2), the baseline arm (captions + ordinary QA) against the
LocVLM arm (the same data with LocPred / NegPred / RevLoc added, identical baseline items at every step), both from
one LM pre-training (fixture only) and one stage-1 adapter; scored on held-out videos by generation and by
likelihood over the candidate answers: LocPred parsing and IoU, NegPred, spatial reasoning direct and in context
(§4.5.5) and POPE-style hallucination under three negative settings.

`run_locvlm` is the procedure; its pieces by job: inputs.py (the held-out items), training.py (a phase, which parts
train, stage 2's batches, §4.2.4's pseudo-captions), evaluate.py (the held-out scorings), video.py (§4.2.5's video
stage), claims.py (the claims' items, outcomes and verdicts) and report.py (reports/locvlm.md, the examples page)."""

from __future__ import annotations

import copy
import random
import time
from pathlib import Path
from typing import Any

import torch

from pipeline.data.boxes import read_boxes
from pipeline.data.videos import WorldVideos
from pipeline.errors import ArtifactError
from pipeline.io import atomic_dir, check_replaceable, read_table
from pipeline.itp.modeling_itp import ImageTower
from pipeline.locvlm.claims import ARMS, claim_items, locvlm_claims, locvlm_outcomes
from pipeline.locvlm.data import (
    caption_items,
    item_batch_fn,
    pixels,
    qa_items,
    sample_items,
    text_batch_fn,
    text_corpus,
)
from pipeline.locvlm.evaluate import evaluate, readable_position
from pipeline.locvlm.inputs import held_out_items, split_frames
from pipeline.locvlm.instructions import (
    flipped_samples,
    frame_boxes,
    keyword_counts,
    localisation_samples,
    mentions,
    spatial_items,
)
from pipeline.locvlm.meteor import load_synonyms
from pipeline.locvlm.modeling_locvlm import LocVLM
from pipeline.locvlm.params import LocVLMConfig
from pipeline.locvlm.report import locvlm_markdown, over_seeds, write_examples
from pipeline.locvlm.tokenizer import train_tokenizer
from pipeline.locvlm.training import PROBE_BATCHES, fit_phase, pseudo_caption_items, set_trainable, stage2_batch_fn
from pipeline.locvlm.video import video_stage
from pipeline.report import write_report
from pipeline.report.outcomes import outcomes_path, write_outcomes
from pipeline.train.device import resolve_device, set_deterministic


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
    train_frames = split_frames(world_videos, "train")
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
        training["lm_pretrain"] = fit_phase(model.lm, text_batch_fn(texts, tokenizer, cfg.lm_pretrain.batch_size,
                                                                    cfg.lm.max_position_embeddings),
                                            cfg.lm_pretrain, seed, "lm_pretrain", ckpt_dir, live,
                                            {"texts": len(texts)}, dev, lm_only=True) | {"texts": len(texts)}
    set_trainable(model, adapter=True, lm=False)  # stage 1 (§4.2): the adapter alone, on the frames' captions
    captions = [it for it in base_items if it.task == "caption"]
    training["stage1"] = fit_phase(model, item_batch_fn(train_w, captions, cfg.stage1.batch_size), cfg.stage1,
                                   seed, "stage1", ckpt_dir, live, {"items": len(captions)}, dev)
    pseudo: dict[str, Any] = {}
    if cfg.pseudo_captions:  # §4.2.4: the stage-1 model describes each single-instance object (§4.5.3's prompt)
        extra_items, pseudo = pseudo_caption_items(model, train_w, loc_samples, cfg, seed)
        loc_items += extra_items
    # the held-out items of every scoring (§4.3, §4.5) and the objects of the probe, per split
    test, test_objects = held_out_items(world_videos, boxes, test_w, train_w, loc_samples, qa, cfg, seed)
    val_videos = [v for v in world_videos if v["split"] == "val"]
    objects = {"train": [s for s in loc_samples if s.task == "locpred"],
               "val": [s for s in localisation_samples(val_videos, boxes, cfg.codec, cfg.form, cfg.bins,
                                                       random.Random(seed + 7), 0) if s.task == "locpred"],
               "test": test_objects}
    # instruction tuning never mentions the novel shapes (Hal-ADE analog); the LM corpus and stage 1 do
    novel = list(cfg.novel_shapes)
    ift_base = [it for it in base_items if not mentions(f"{it.question} {it.answer}", novel)]
    ift_loc = [it for it in loc_items if not mentions(f"{it.question} {it.answer}", novel)]
    arms, models, wordnet, per_seed, outcomes = {}, {}, load_synonyms(), [], {}
    for k in range(cfg.seeds):  # stage 2 of both arms per seed, from the one pre-trained LM and stage-1 adapter
        scores: dict[str, Any] = {}
        for arm in ARMS:
            m = copy.deepcopy(model)
            set_trainable(m, adapter=True, lm=True)
            extra = ift_loc if arm == "locvlm" else []
            batch_fn = stage2_batch_fn(cfg, train_w, ift_base, extra)
            name = f"stage2_{arm}" + (f"_seed{k}" if k else "")
            fitted = fit_phase(m, batch_fn, cfg.stage2, seed + k, name, ckpt_dir, live,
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
        video, phases = video_stage(models, train_w, test_w, qa, world_videos, test["answer_prior"], cfg, seed,
                                    ckpt_dir, live, dev)
        training.update(phases)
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
