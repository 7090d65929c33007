"""The image tower: an open_clip VisionTransformer whose pooled output lives in the text tower's space, saved
and loaded as a folder (config.json + model.safetensors), as diffusers models are."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from safetensors.torch import save_file
from torch import nn

from pipeline.errors import ArtifactError, ConfigError
from pipeline.io import load_safetensors

CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)  # open_clip's OPENAI_DATASET_MEAN / STD
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
CONFIG, WEIGHTS = "config.json", "model.safetensors"


def _vit(cfg: dict[str, Any]) -> nn.Module:
    from open_clip.transformer import VisionTransformer

    return VisionTransformer(image_size=cfg["image_size"], patch_size=cfg["patch_size"], width=cfg["width"],
                             layers=cfg["layers"], heads=cfg["heads"], mlp_ratio=cfg["mlp_ratio"],
                             output_dim=cfg["embed_dim"])


class ImageTower(nn.Module):
    """images (B, 3, H, W) in [0, 1] -> features (B, embed_dim) in the text tower's space (not normalised).

    config: the TowerConfig fields plus embed_dim (the text tower's width) and text (its encoder spec)."""

    def __init__(self, config: dict[str, Any], visual: nn.Module | None = None) -> None:
        super().__init__()
        self.config = dict(config)
        self.visual = visual if visual is not None else _vit(self.config)
        self.logit_scale = nn.Parameter(torch.tensor(math.log(1 / 0.07)))  # CLIP's initial temperature
        self.register_buffer("mean", torch.tensor(CLIP_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(CLIP_STD).view(1, 3, 1, 1), persistent=False)

    @property
    def image_size(self) -> int:
        size = getattr(self.visual, "image_size", self.config.get("image_size"))
        return int(size[0] if isinstance(size, tuple | list) else size)

    def normalize(self, images: torch.Tensor) -> torch.Tensor:
        return (images - self.mean) / self.std

    def prepare(self, images: torch.Tensor) -> torch.Tensor:
        """Images of any side resized (antialiased) to the tower's input side, then CLIP-normalised."""
        if images.shape[-2:] != (self.image_size, self.image_size):
            images = F.interpolate(images, size=self.image_size, mode="bilinear", antialias=True)
        return self.normalize(images)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.visual(self.prepare(images))

    @classmethod
    def from_open_clip(cls, model_name: str, checkpoint: str | Path, text: str) -> ImageTower:
        """CLIP's image tower from a local open_clip checkpoint (paper scale: ViT-B-16); `text` names the text
        side, e.g. open_clip:ViT-B-16:<checkpoint>."""
        import open_clip

        path = Path(checkpoint)
        if not path.is_file():
            raise ConfigError(f"itp.tower.checkpoint: {path} is not a file; give a local open_clip checkpoint "
                              "(weights are never downloaded at run time)")
        model = open_clip.create_model(model_name, pretrained=str(path))
        visual = model.visual
        cfg = {"kind": "open_clip", "open_clip_model": model_name, "checkpoint": str(path),
               "embed_dim": int(visual.output_dim), "text": text}
        tower = cls(cfg, visual=visual)
        with torch.no_grad():
            tower.logit_scale.copy_(model.logit_scale.detach().reshape(()))
        return tower

    def save_pretrained(self, folder: str | Path) -> None:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / CONFIG).write_text(json.dumps(self.config, indent=2, sort_keys=True) + "\n")
        save_file({k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()}, str(folder / WEIGHTS))

    @classmethod
    def from_pretrained(cls, folder: str | Path) -> ImageTower:
        folder = Path(folder)
        try:
            config = json.loads((folder / CONFIG).read_text())
        except (OSError, ValueError) as exc:
            raise ArtifactError(f"{folder}: not an image tower folder ({exc}); run stage itp (dvc repro itp)") \
                from None
        state = load_safetensors(folder / WEIGHTS, "run stage itp (dvc repro itp)")
        if config.get("kind") == "open_clip":  # the architecture by name, the weights from the folder
            import open_clip

            tower = cls(config, visual=open_clip.create_model(config["open_clip_model"]).visual)
        else:
            tower = cls(config)
        tower.load_state_dict(state)
        return tower
