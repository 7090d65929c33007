"""The answering V-LLM of every MVU row: the LocVLM model (`models/locvlm/<arm>`, the LLaVA analog; a LLaVA
checkpoint at paper scale) with Just-LLM's no-image input, its fine-tuning loss and its captioner."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from pipeline.data.videos import to_float
from pipeline.errors import ArtifactError
from pipeline.locvlm.modeling_locvlm import LocVLM, checkpoint_config
from pipeline.mvu.templates import PAPER_CAPTIONER_PROMPT


def load_vlm(folder: str | Path, max_positions: int, device: str | torch.device = "cpu", *, llava: bool = False
             ) -> LocVLM:
    """The answering V-LLM on `device`, its LM's context widened to max_positions (RoPE: no new weights; long OMT
    lists need it): a LocVLM folder (models/locvlm/<arm>, or MVU's own fine-tune models/mvu/seed<k>), or a LLaVA
    checkpoint folder (`llava`, or config.json and no locvlm.json), the paper preset."""
    folder = Path(folder)
    if llava or ((folder / "config.json").is_file() and not (folder / "locvlm.json").is_file()):
        vlm = LocVLM.from_llava(folder)
    else:
        vlm = LocVLM.from_pretrained(folder)
    return widen(vlm, max_positions).to(device)


def captioner(vlm: LocVLM, max_new_tokens: int = 32) -> Captioner:
    """The V-LLM as §5.3.1's object-listing captioner: asked the prompt it was trained to describe frames with (the
    fixture's), else the thesis's object-listing prompt (a pretrained checkpoint)."""
    return Captioner(vlm, vlm.caption_prompt or PAPER_CAPTIONER_PROMPT, max_new_tokens)


def check_text_llm(folder: str | Path) -> Path:
    """The text LLM folder of Just-LLM's second row (§5.6.2): its config.json present, parsed and naming a causal
    LM transformers knows, checked before any weights load."""
    from transformers.models.auto.modeling_auto import MODEL_FOR_CAUSAL_LM_MAPPING_NAMES

    folder = Path(folder)
    fix = ("put a transformers causal-LM checkpoint there (§5.6.2: Mistral-7B-Instruct, Llama-2-7b-Chat or "
           "Gemma-7b-IT) or unset mvu.text_llm (weights are never downloaded at run time)")
    kind = checkpoint_config(folder, "text LLM", fix).get("model_type")
    if kind not in MODEL_FOR_CAUSAL_LM_MAPPING_NAMES:
        raise ArtifactError(f"{folder}: not a text LLM (config.json: model_type {kind!r} is no causal LM of "
                            f"transformers); {fix}")
    return folder


def widen(vlm: LocVLM, max_positions: int) -> LocVLM:
    """The LM's context at least max_positions (its text config's, for a LLaVA checkpoint); the limit it had before,
    the longest sequence it was built for, stays as `vlm.trained_positions` (what the report compares rows with)."""
    cfg = vlm.lm.config.get_text_config() if hasattr(vlm.lm.config, "get_text_config") else vlm.lm.config
    before = int(getattr(cfg, "max_position_embeddings", 0) or 0)
    if not hasattr(vlm, "trained_positions"):  # widening twice keeps the first limit
        vlm.trained_positions = before or None
    cfg.max_position_embeddings = max(before, max_positions)
    return vlm


def visual_tokens(vlm: LocVLM, pixels: torch.Tensor | None, batch: int) -> torch.Tensor:
    """The visual tokens of pixels, or none (B, 0, d) for Just-LLM."""
    if pixels is None:
        width = vlm.lm.get_input_embeddings().embedding_dim
        return torch.zeros(batch, 0, width, device=next(vlm.lm.parameters()).device)
    return vlm.visual_tokens(pixels)


class Trainee(nn.Module):
    """The fine-tune's module: teacher-forcing loss on the answers' tokens (LocVLM.sequences' labels), with or
    without the image (a batch is one row configuration, so all or none of it has pixels)."""

    def __init__(self, vlm: LocVLM) -> None:
        super().__init__()
        self.vlm = vlm

    def forward(self, pixels: torch.Tensor | None, prompts: Sequence[str], answers: Sequence[str]) -> torch.Tensor:
        seq = self.vlm.sequences(visual_tokens(self.vlm, pixels, len(prompts)), prompts, answers)
        return self.vlm.lm(**seq).loss


def frames_to_pixels(frames: np.ndarray) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float in [0, 1]."""
    return to_float(np.asarray(frames))


class Captioner:
    """The V-LLM as the image captioner listing objects (§5.3.1), greedy, one prompt for every frame."""

    def __init__(self, vlm: LocVLM, prompt: str, max_new_tokens: int = 32) -> None:
        self.vlm, self.prompt, self.max_new_tokens = vlm, prompt, max_new_tokens

    def __call__(self, frames: np.ndarray) -> list[str]:
        return self.vlm.generate(frames_to_pixels(frames), [self.prompt] * len(frames), self.max_new_tokens)
