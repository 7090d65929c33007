"""LocVLM's training phases (§4.2): a phase fitted with the shared loop, its fall measured on fixed training batches;
which parts of the model train (the vision tower never); stage 2's batches (the LocVLM arm's localisation items
beside the base items); and §4.2.4's pseudo-captions, the stage-1 model's descriptions of single-instance objects
as extra LocPred / RevLoc items."""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.data.videos import WorldVideos
from pipeline.locvlm.data import Item, item_batch_fn, sample_items
from pipeline.locvlm.evaluate import generate_all
from pipeline.locvlm.instructions import Sample, location_text
from pipeline.locvlm.modeling_locvlm import LocVLM
from pipeline.locvlm.params import LocVLMConfig
from pipeline.locvlm.templates import PSEUDO_CAPTION_PROMPT, locpred, revloc
from pipeline.train import fit, to_device

PROBE_BATCHES = 8  # a phase's fall is its loss on these fixed training batches before and after it


def _probe_loss(model: torch.nn.Module, loss_fn: Any, batches: list[Any], device: str) -> float:
    """Mean loss on fixed batches, in eval mode without gradients: a fall free of the steps' batch noise."""
    model.to(device).eval()
    with torch.no_grad():
        value = float(np.mean([float(loss_fn(model, to_device(b, torch.device(device)))["loss"]) for b in batches]))
    model.train()
    return value


def fit_phase(model: torch.nn.Module, batch_fn: Any, train: Any, seed: int, name: str, ckpt_dir: Path,
              live: Path, fingerprint: Any, device: str, lm_only: bool = False) -> dict[str, Any]:
    """One phase with the shared loop (pipeline/train), checkpoints under `ckpt_dir / name`: its first and last
    steps' losses and its fall on PROBE_BATCHES fixed training batches, before and after (`seconds` its time)."""
    loss_fn = (lambda m, b: {"loss": m(**b).loss}) if lm_only else \
        (lambda m, b: {"loss": m(b["pixels"], b["questions"], b["answers"])})
    # the batches of steps past the last (fresh draws of the training items, the LocVLM arm's extra items too)
    probe = [batch_fn(train.steps + i, torch.Generator().manual_seed(10_000 + i)) for i in range(PROBE_BATCHES)]
    before = _probe_loss(model, loss_fn, probe, device)
    result = fit(model, batch_fn, loss_fn, train, seed=seed, ckpt_dir=ckpt_dir / name, live_dir=live / name,
                 desc=f"locvlm {name}", fingerprint=fingerprint, device=device)
    after = _probe_loss(result.model, loss_fn, probe, device)
    first, last = float(np.mean(result.losses[:5])), float(np.mean(result.losses[-5:]))
    return {"first_loss": first, "last_loss": last, "probe_before": before, "probe_after": after,
            "fall": 1 - after / before, "seconds": round(result.seconds, 1)}


def set_trainable(model: LocVLM, adapter: bool, lm: bool) -> None:
    """In this order, since a LLaVA checkpoint's LM module holds its projector and vision tower too."""
    for p in model.lm.parameters():
        p.requires_grad_(lm)
    for p in model.adapter.parameters():
        p.requires_grad_(adapter)
    for p in model.vision.parameters():
        p.requires_grad_(False)  # the vision tower stays frozen in every stage (§4.2.1)


def stage2_batch_fn(cfg: LocVLMConfig, world: WorldVideos, base: list[Item], extra: list[Item]) -> Any:
    """Stage 2's batches: `stage2.batch_size` base items a step, and beside them (the LocVLM arm's) `extra`
    localisation items, `localisation_batch` of them (null: as many as the base items)."""
    size = (cfg.localisation_batch or cfg.stage2.batch_size) if extra else 0
    return item_batch_fn(world, base, cfg.stage2.batch_size, extra, size)


def pseudo_caption_items(model: LocVLM, train_w: WorldVideos, loc_samples: list[Sample], cfg: LocVLMConfig,
                         seed: int) -> tuple[list[Item], dict[str, Any]]:
    """§4.2.4: the stage-1 model describes the first `cfg.pseudo_captions` single-instance objects (§4.5.3's
    prompt); returns the objectives of cfg.objectives with each description in place of the category label, as
    items, and the report's row (objects, described, five examples)."""
    model.cpu().eval()
    objects = [s for s in loc_samples if s.task == "locpred"][:cfg.pseudo_captions]
    prompts = [Item(it.video, it.frame, PSEUDO_CAPTION_PROMPT.format(category=s.category), "", "pseudo")
               for it, s in zip(sample_items(train_w, objects), objects, strict=True)]
    said = generate_all(model, train_w, prompts, cfg)
    # a description must read as one: words only, no coordinates (a babbling stage-1 model gives none)
    described = [(s, d.strip().rstrip(".")) for s, d in zip(objects, said, strict=True)
                 if d.strip() and not any(ch.isdigit() or ch in "[]" for ch in d)]
    prd = random.Random(seed + 4)
    extra = []
    for s, d in described:  # the objectives with the description in place of the category label
        loc = location_text(s.box, train_w.frames.shape[3], train_w.frames.shape[2], cfg.codec, cfg.form, cfg.bins)
        extra += [Sample(s.video_id, s.frame, "locpred", *locpred(d, loc, cfg.form, prd), s.box, d),
                  Sample(s.video_id, s.frame, "revloc", *revloc(d, loc, prd), s.box, d)]
    items = sample_items(train_w, [x for x in extra if x.task in cfg.objectives])
    return items, {"objects": len(objects), "described": len(described),
                   "examples": [{"category": s.category, "description": d} for s, d in described[:5]]}
