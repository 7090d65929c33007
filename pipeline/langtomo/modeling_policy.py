"""Pixel policies fitted on expert demos: LTM-S's System 1 on [x_i, x_{i+j}, ŷ_{i,i+k}] (eq 6.3, §6.2.3) and
BC-Scratch on the current frame and the instruction (§6.3.1), both a ViT-Tiny-style timm VisionTransformer with
an MLP head regressing the 4-d action. Saved as config.json + model.safetensors."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import save_file
from torch import nn

from pipeline.errors import ArtifactError
from pipeline.io import load_safetensors

CONFIG, WEIGHTS = "config.json", "model.safetensors"
FLOW_SCALE_PX = 4.0  # System 1's flow input in units of 4 px: demo motion over k = 8 steps is a few pixels


class ActionRegressor(nn.Module):
    """(B, in_chans, H, W) in [0, 1] (flow channels in FLOW_SCALE_PX units) [+ text (B, text_dim)] -> (B, 4 ·
    actions) in [−1, 1], MetaWorld's action range (tanh); actions > 1: the next actions in order (a multi-action
    decoder, Table 6.4 "Sys-1 & 2 same freq")."""

    def __init__(self, config: dict[str, Any]) -> None:
        from timm.models.vision_transformer import VisionTransformer

        super().__init__()
        self.config = dict(config)
        c = self.config
        self.vit = VisionTransformer(img_size=c["image_size"], patch_size=c["patch_size"], in_chans=c["in_chans"],
                                     num_classes=0, embed_dim=c["width"], depth=c["layers"], num_heads=c["heads"],
                                     global_pool="avg", class_token=False)
        self.head = nn.Sequential(nn.Linear(c["width"] + c["text_dim"], c["width"]), nn.GELU(),
                                  nn.Linear(c["width"], 4 * c.get("actions", 1)), nn.Tanh())

    def forward(self, x: torch.Tensor, text: torch.Tensor | None = None) -> torch.Tensor:
        h = self.vit(x)
        if self.config["text_dim"]:
            h = torch.cat([h, text], -1)
        return self.head(h)

    def save_pretrained(self, folder: str | Path) -> None:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / CONFIG).write_text(json.dumps(self.config, indent=2, sort_keys=True) + "\n")
        save_file({k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()}, str(folder / WEIGHTS))

    @classmethod
    def from_pretrained(cls, folder: str | Path) -> ActionRegressor:
        folder = Path(folder)
        if not (folder / CONFIG).is_file() or not (folder / WEIGHTS).is_file():
            raise ArtifactError(f"{folder}: no policy ({CONFIG} and {WEIGHTS}); run `dvc repro langtomo`")
        model = cls(json.loads((folder / CONFIG).read_text()))
        model.load_state_dict(load_safetensors(folder / WEIGHTS, "run `dvc repro langtomo`"))
        return model.eval()


def frame_tensor(frame: np.ndarray) -> torch.Tensor:
    """An RGB frame (H, W, 3) uint8 -> (3, H, W) float in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1).float() / 255


def flow_tensor(flow: np.ndarray) -> torch.Tensor:
    """A flow field (H, W, 2), any float dtype -> (2, H, W) float32 pixels."""
    return torch.from_numpy(np.asarray(flow, np.float32)).permute(2, 0, 1)


def ltm_s_input(x_i: torch.Tensor, x_ij: torch.Tensor, flow_px: torch.Tensor) -> torch.Tensor:
    """eq 6.3's channel concatenation [x_i, x_{i+j}, ŷ] (B, 8, H, W): frames in [0, 1], flow / FLOW_SCALE_PX."""
    return torch.cat([x_i, x_ij, flow_px / FLOW_SCALE_PX], 1)
