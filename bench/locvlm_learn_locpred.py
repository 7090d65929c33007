"""Can LocVLM's LM learn LocPred from these visual tokens at all? A fast, isolated check of the stage-2 LocPred
objective: the frozen tower's tokens of every training frame computed once, then the adapter and a fresh Llama of
the tier's size trained on LocPred alone (no LM pre-training, no stage 1, no other objective), and greedy LocPred
IoU read on the world's val objects and on as many training objects every `--eval-every` steps, beside the mean and
the best constant training box. If the curve rises past the constant boxes, the tokens carry what LocPred needs and
the LM can learn to read it: what the stage lacks is LocPred samples, not a mechanism.

    python bench/locvlm_learn_locpred.py --tier configs/quality.yaml --world data/world --boxes data/boxes \
        --tower models/itp --grid-positions --steps 3000 --out learn.json
"""

from __future__ import annotations

import argparse
import json
import random
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from pipeline.boxes.detect import box_iou
from pipeline.data.boxes import read_boxes
from pipeline.data.videos import WorldVideos, to_float
from pipeline.itp.modeling_itp import ImageTower
from pipeline.locvlm.codecs import decode_box
from pipeline.locvlm.instructions import frame_boxes, localisation_samples
from pipeline.locvlm.modeling_locvlm import LocVLM, TowerTokens
from pipeline.locvlm.params import LocVLMConfig
from pipeline.locvlm.probe import best_constant_box
from pipeline.locvlm.tokenizer import train_tokenizer
from pipeline.params import load_all_params
from pipeline.report.tables import markdown_table


class CachedLocVLM(LocVLM):
    """LocVLM whose `pixels` are precomputed vision features (B, N, d): the adapter is all that runs on them."""

    def visual_tokens(self, pixels: torch.Tensor) -> torch.Tensor:
        return self.adapter(pixels)


@torch.no_grad()
def features(tower: TowerTokens, world: WorldVideos, keys: list[tuple[int, int]]) -> torch.Tensor:
    """The frozen tower's tokens (n, N, d) of the (video, frame) `keys`, as the stage's adapter reads them."""
    return torch.cat([tower(to_float(np.stack([world.frames[v, f] for v, f in keys[k:k + 256]])))
                      for k in range(0, len(keys), 256)])


def scores(model: CachedLocVLM, feats: torch.Tensor, index: dict[tuple[int, int], int], world_index: dict[str, int],
           samples: list, size: int, cfg: LocVLMConfig, n: int) -> float:
    """Mean greedy LocPred IoU on the first `n` samples (an unparsable answer scores 0)."""
    model.eval()
    ious = []
    for k in range(0, min(n, len(samples)), 64):
        chunk = samples[k:min(k + 64, n)]
        x = feats[[index[(world_index[s.video_id], s.frame)] for s in chunk]]
        for a, s in zip(model.generate(x, [s.question for s in chunk], cfg.max_new_tokens), chunk, strict=True):
            try:
                ious.append(box_iou(decode_box(a, size, size, cfg.codec, cfg.bins), s.box))
            except ValueError:
                ious.append(0.0)
    model.train()
    return float(np.mean(ious))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tier", type=Path, default=Path("configs/quality.yaml"))
    ap.add_argument("--world", type=Path, default=Path("data/world"))
    ap.add_argument("--boxes", type=Path, default=Path("data/boxes"))
    ap.add_argument("--tower", type=Path, default=Path("models/itp"))
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--grid-positions", action="store_true")
    ap.add_argument("--eval-every", type=int, default=500)
    ap.add_argument("--eval-items", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()

    cfg = load_all_params("params.yaml", args.tier).locvlm
    torch.manual_seed(args.seed)
    rng = random.Random(args.seed)
    rows, videos = read_boxes(args.boxes)
    boxes = frame_boxes(r for r in rows if r["source"] == "world")
    world_videos = [v for v in videos if v["source"] == "world"]
    worlds = {split: WorldVideos.load(args.world, (split,)) for split in ("train", "val")}
    size = int(worlds["train"].frames.shape[2])
    cfg = cfg.model_copy(update={"bins": cfg.bins_for(size)})
    samples = {split: [s for s in localisation_samples([v for v in world_videos if v["split"] == split], boxes,
                                                       cfg.codec, cfg.form, cfg.bins, rng, 0) if s.task == "locpred"]
               for split in ("train", "val")}
    rng.shuffle(samples["val"])
    eval_train = rng.sample(samples["train"], min(args.eval_items, len(samples["train"])))
    tower = TowerTokens(ImageTower.from_pretrained(args.tower), cfg.vision_layer).eval()
    feats, index, world_index = {}, {}, {}
    t0 = time.perf_counter()
    for split, world in worlds.items():
        world_index[split] = {vid: i for i, vid in enumerate(world.ids)}
        keys = sorted({(world_index[split][s.video_id], s.frame) for s in samples[split]})
        index[split] = {k: j for j, k in enumerate(keys)}
        feats[split] = features(tower, world, keys)
    print(f"features {tuple(feats['train'].shape)} in {time.perf_counter() - t0:.0f} s")
    tokenizer = train_tokenizer([f"{s.question} {s.answer}" for s in samples["train"]], cfg.vocab_size)
    built = LocVLM.build(tower.tower, tokenizer, "linear", cfg.lm.model_dump(), cfg.vision_layer, args.grid_positions)
    model = CachedLocVLM(built.config, nn.Identity(), built.adapter, built.lm, tokenizer)  # the tower ran above
    width = feats["train"].shape[2]
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=args.lr, weight_decay=0.0)
    warm = max(1, args.steps // 10)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / warm) * 0.5 * (1 + np.cos(np.pi * min(1.0, s / args.steps))))
    train_w = world_index["train"]
    mean_box = np.mean([s.box for s in samples["train"]], axis=0).tolist()
    best_box = best_constant_box(np.array([s.box for s in samples["train"]]))
    val_items = samples["val"][:args.eval_items]
    curve, losses, t0 = [], [], time.perf_counter()
    g = torch.Generator().manual_seed(args.seed)
    for step in range(1, args.steps + 1):
        picked = [samples["train"][i] for i in torch.randint(0, len(samples["train"]), (args.batch_size,),
                                                             generator=g).tolist()]
        x = feats["train"][[index["train"][(train_w[s.video_id], s.frame)] for s in picked]]
        loss = model.loss(x, [s.question for s in picked], [s.answer for s in picked])
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()
        losses.append(loss.item())
        if step % args.eval_every == 0 or step == args.steps:
            row = {"step": step, "loss": float(np.mean(losses[-50:])),
                   "val_iou": scores(model, feats["val"], index["val"], world_index["val"], val_items, size, cfg,
                                     args.eval_items),
                   "train_iou": scores(model, feats["train"], index["train"], train_w, eval_train, size, cfg,
                                       args.eval_items),
                   "seconds": round(time.perf_counter() - t0, 1)}
            curve.append(row)
            print(json.dumps(row), flush=True)
    constant = {"mean_box_val_iou": float(np.mean([box_iou(mean_box, s.box) for s in val_items])),
                "best_box_val_iou": float(np.mean([box_iou(best_box, s.box) for s in val_items]))}
    result = {"steps": args.steps, "batch_size": args.batch_size, "lr": args.lr,
              "grid_positions": args.grid_positions, "seed": args.seed, "train_objects": len(samples["train"]),
              "val_objects": len(val_items), "feature_width": int(width), "lm": cfg.lm.model_dump(),
              "bins": cfg.bins, **constant, "curve": curve}
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(markdown_table(["step", "loss", "val IoU", "train IoU"],
                         [[r["step"], f"{r['loss']:.3f}", f"{r['val_iou']:.3f}", f"{r['train_iou']:.3f}"]
                          for r in curve]))
    print(f"mean box val IoU {constant['mean_box_val_iou']:.3f}, best constant box {constant['best_box_val_iou']:.3f}")


if __name__ == "__main__":
    main()
