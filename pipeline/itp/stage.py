"""Stage `itp`: the image tower trained LiT-style (contrastive, text tower locked) on shapes-world frame–caption
pairs, scored by held-out zero-shot image classification; at paper scale, CLIP loaded from a local checkpoint."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from pipeline.data.augment import augment_view
from pipeline.data.videos import WorldVideos, scene_caption, to_float
from pipeline.data.world_spec import CATEGORIES, COLORS
from pipeline.errors import ConfigError
from pipeline.io import atomic_dir, check_replaceable
from pipeline.itp.modeling_itp import ImageTower
from pipeline.itp.params import ITPConfig
from pipeline.report import markdown_table, write_report
from pipeline.text import load_encoder
from pipeline.train import fit
from pipeline.train.device import resolve_device, set_deterministic

SHAPE_PROMPT, COLOUR_PROMPT, OBJECT_PROMPT = "a photo of a {}.", "a photo of a {} shape.", "a photo of a {}."


def lit_loss(image_features: torch.Tensor, text_features: torch.Tensor, caption_ids: torch.Tensor,
             logit_scale: torch.Tensor) -> torch.Tensor:
    """Symmetric InfoNCE (CLIP) over the batch; pairs that share a caption are all positives (soft targets)."""
    img, txt = F.normalize(image_features, dim=-1), F.normalize(text_features, dim=-1)
    logits = logit_scale.clamp(max=np.log(100.0)).exp() * img @ txt.T
    same = (caption_ids[:, None] == caption_ids[None, :]).float()
    targets = same / same.sum(1, keepdim=True)
    return 0.5 * (F.cross_entropy(logits, targets) + F.cross_entropy(logits.T, targets))


class FrameCaptions:
    """Training pairs: a random frame of a training video, captioned (with probability video_caption_share) by
    its video's caption or else by the objects visible in it; text embeddings precomputed by the locked tower."""

    def __init__(self, videos: WorldVideos, cfg: ITPConfig, encode: Callable[[list[str]], np.ndarray]) -> None:
        self.videos, self.cfg = videos, cfg
        n, t = videos.frames.shape[:2]
        scene = [[scene_caption(videos.objects[i][f]) for f in range(t)] for i in range(n)]
        self.texts = sorted(set(videos.captions) | {c for row in scene for c in row})
        index = {c: k for k, c in enumerate(self.texts)}
        self.video_caption = torch.tensor([index[c] for c in videos.captions])
        self.scene_caption = torch.tensor([[index[c] for c in row] for row in scene])
        self.embeddings = torch.from_numpy(encode(self.texts))

    def batch_fn(self, batch_size: int) -> Callable[[int, torch.Generator], dict[str, torch.Tensor]]:
        n, t = self.videos.frames.shape[:2]
        size = self.videos.frames.shape[2]

        def batch(step: int, g: torch.Generator) -> dict[str, torch.Tensor]:
            vid = torch.randint(0, n, (batch_size,), generator=g)
            frame = torch.randint(0, t, (batch_size,), generator=g)
            use_video = torch.rand(batch_size, generator=g) < self.cfg.video_caption_share
            ids = torch.where(use_video, self.video_caption[vid], self.scene_caption[vid, frame])
            images = to_float(self.videos.frames[vid.numpy(), frame.numpy()])
            images = torch.stack([augment_view(im[None], g, size, self.cfg.crop_scale, 0.0, 0.0, 0.0)[0]
                                  for im in images])
            return {"images": images, "text": self.embeddings[ids], "ids": ids}

        return batch


@torch.no_grad()
def encode_images(tower: ImageTower, images: torch.Tensor, batch: int = 256) -> torch.Tensor:
    """Unit-norm features of (N, 3, H, W) images in [0, 1], resized to the tower's input side."""
    tower.eval()
    device = next(tower.parameters()).device
    out = []
    for chunk in images.split(batch):
        out.append(F.normalize(tower(chunk.to(device)).float(), dim=-1).cpu())
    return torch.cat(out)


def zero_shot_images(tower: ImageTower, videos: WorldVideos, encode: Callable[[list[str]], np.ndarray]) -> dict:
    """Held-out zero-shot classification of every frame's largest visible object: shape (6-way), colour (6-way)
    and both (36-way), by cosine similarity to the prompted class names."""
    n, t = videos.frames.shape[:2]
    keep = [(i, f) for i in range(n) for f in range(t) if videos.objects[i][f]]
    feats = encode_images(tower, to_float(np.stack([videos.frames[i, f] for i, f in keep])))
    largest = [videos.objects[i][f][0] for i, f in keep]
    tasks = {
        "shape": ([SHAPE_PROMPT.format(c) for c in CATEGORIES], list(CATEGORIES), [o["category"] for o in largest]),
        "colour": ([COLOUR_PROMPT.format(c) for c in COLORS], list(COLORS), [o["color"] for o in largest]),
    }
    names = [f"{c} {k}" for c in COLORS for k in CATEGORIES]
    tasks["object"] = ([OBJECT_PROMPT.format(x) for x in names], names,
                       [f"{o['color']} {o['category']}" for o in largest])
    result = {"frames": len(keep)}
    for task, (prompts, classes, truth) in tasks.items():
        pred = (feats @ torch.from_numpy(encode(prompts)).T).argmax(1)
        target = torch.tensor([classes.index(x) for x in truth])
        result[task] = {"accuracy": float((pred == target).float().mean()), "chance": 1 / len(classes)}
    return result


def _markdown(m: dict[str, Any]) -> str:
    rows = [(task, m["zero_shot"][task]["accuracy"], m["zero_shot"][task]["chance"])
            for task in ("shape", "colour", "object")]
    how = (f"a {m['tower']['kind']} image tower of {m['tower']['parameters'] / 1e6:.2f} M parameters trained "
           f"LiT-style for {m['train']['steps']} steps against the locked `{m['text']}` text tower on "
           "shapes-world training frames, each captioned by its video's caption or by the objects it shows"
           if m["train"] else f"CLIP `{m['tower']['kind']}` loaded from a local open_clip checkpoint")
    return "\n".join([
        "# ITP: the language-aligned image tower\n",
        f"The fixture's stand-in for CLIP (thesis §3.2.1): {how}.\n",
        f"Held-out zero-shot image classification of the largest visible object in {m['zero_shot']['frames']} "
        "frames of the val and test videos, by cosine similarity to prompted class names:\n",
        markdown_table(["task", "accuracy", "chance"], rows),
    ])


def run_itp(cfg: ITPConfig, seed: int, world_dir: Path, model_dir: Path, reports_dir: Path, ckpt_dir: Path,
            *, device: str = "auto", deterministic: bool = True) -> dict:
    """Stage `itp`: write the image tower to model_dir (config.json + model.safetensors) and the report."""
    start = time.perf_counter()
    set_deterministic(deterministic)
    check_replaceable(model_dir, "itp")
    held_out = WorldVideos.load(world_dir, ("val", "test"))
    if cfg.tower.kind == "open_clip":
        from pipeline.text.encoder import open_clip_spec

        text = open_clip_spec(cfg.tower.open_clip_model, cfg.tower.checkpoint)
        if cfg.text.spec != text:
            raise ConfigError(f"itp.text.spec must be {text!r} with an open_clip tower (its own text tower); "
                              f"got {cfg.text.spec!r}")
        tower, train_info = ImageTower.from_open_clip(cfg.tower.open_clip_model, cfg.tower.checkpoint, text), None
        encoder = load_encoder(text)
    else:
        encoder = load_encoder(cfg.text.spec)
        config = {**cfg.tower.model_dump(mode="json"), "embed_dim": int(encoder.dim), "text": cfg.text.spec}
        torch.manual_seed(seed)
        tower = ImageTower(config)
        pairs = FrameCaptions(WorldVideos.load(world_dir, ("train",)), cfg, encoder.encode)

        def loss_fn(model: ImageTower, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
            return {"loss": lit_loss(model(batch["images"]), batch["text"], batch["ids"], model.logit_scale)}

        result = fit(tower, pairs.batch_fn(cfg.train.batch_size), loss_fn, cfg.train, seed=seed,
                     ckpt_dir=ckpt_dir, live_dir=reports_dir / "train" / "itp", desc="itp train",
                     fingerprint={"itp": cfg.model_dump(mode="json"), "texts": len(pairs.texts)}, device=device)
        tower = result.model
        train_info = {"steps": cfg.train.steps, "first_loss": result.losses[0], "last_loss": result.losses[-1],
                      "seconds": round(result.seconds, 1)}
    tower = tower.to(resolve_device(device)).eval()
    zero_shot = zero_shot_images(tower, held_out, encoder.encode)
    with atomic_dir(model_dir, "itp") as tmp:
        tower.cpu().save_pretrained(tmp)
    metrics = {"tower": {"kind": cfg.tower.kind, "parameters": sum(p.numel() for p in tower.parameters())},
               "text": tower.config["text"], "train": train_info and {k: v for k, v in train_info.items()
                                                                      if k != "seconds"},
               "zero_shot": zero_shot}
    seconds = time.perf_counter() - start
    write_report(reports_dir, "itp", metrics, _markdown(metrics),
                 timings={"seconds": round(seconds, 2), **({"train_seconds": train_info["seconds"]}
                                                          if train_info else {})})
    zs = zero_shot
    print(f"itp: zero-shot shape {zs['shape']['accuracy']:.3f}, colour {zs['colour']['accuracy']:.3f}, "
          f"object {zs['object']['accuracy']:.3f} on {zs['frames']} held-out frames; {seconds:.1f} s -> {model_dir}")
    return metrics
