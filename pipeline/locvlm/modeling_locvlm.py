"""The V-LLM of LocVLM (§4.2.1): vision tower → adapter → causal LM, the visual tokens placed after BOS and before
the prompt. Fixture scale: the `itp` image tower's patch tokens, a linear (B) or MLP (L) adapter and a small
`transformers` Llama built from config; paper scale: a LLaVA-style checkpoint (`LlavaForConditionalGeneration`)
from a local folder. Videos (§4.5.4): per-frame tokens pooled over time (N spatial tokens) and over space (n_f
temporal tokens), concatenated, N + n_f tokens.

A folder holds locvlm.json and either vision/ (ImageTower), adapter.safetensors, lm/ and tokenizer/ (fixture), or
llava/ (a LLaVA checkpoint with its processor files)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from safetensors.torch import save_file
from torch import nn

from pipeline.errors import ArtifactError, one_line
from pipeline.io import load_safetensors
from pipeline.likelihood import candidate_token_mask, join

CONFIG = "locvlm.json"
USER, ASSISTANT = "USER:", "ASSISTANT:"  # LLaVA v1's conversation roles
LLAVA_SYSTEM = ("A chat between a curious human and an artificial intelligence assistant. The assistant gives "
                "helpful, detailed, and polite answers to the human's questions.")  # LLaVA-1.5's conv_vicuna_v1
CAPTION_QUESTION = "Describe the image briefly."  # the fixture's stage-1 prompt, as LLaVA's caption pre-training
IGNORE = -100


def checkpoint_config(folder: Path, what: str, fix: str) -> dict[str, Any]:
    """A transformers checkpoint folder's config.json as a dict; a missing or malformed one is one error line."""
    path = Path(folder) / "config.json"
    if not path.is_file():
        raise ArtifactError(f"{folder}: no {what} (config.json); {fix}")
    try:
        config = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ArtifactError(f"{path}: malformed JSON ({one_line(exc)}); {fix}") from None
    if not isinstance(config, dict):
        raise ArtifactError(f"{path}: expected a JSON object, got {type(config).__name__}; {fix}")
    return config


def prompt_text(question: str) -> str:
    """The fixture's text before the answer: `USER: <question> ASSISTANT:` (the answer follows after one space)."""
    return f"{USER} {question} {ASSISTANT}"


def prompt_parts(config: dict[str, Any], question: str) -> tuple[str, str]:
    """A question's prompt as the text before and the text after the visual tokens, by model kind: a LLaVA
    checkpoint gets LLaVA-1.5's conversation, `<system> USER: <image>\n<question> ASSISTANT:` (the placeholder's
    place, its space dropped); the fixture `USER: <question> ASSISTANT:` with the image before it, or with
    image_position "after" just before ` ASSISTANT:`."""
    if config.get("kind") == "llava":
        return f"{LLAVA_SYSTEM} {USER}", f"\n{question} {ASSISTANT}"
    if config.get("image_position", "before") == "after":
        return f"{USER} {question}", f" {ASSISTANT}"
    return "", prompt_text(question)


class GridPositions(nn.Module):
    """A learned embedding per patch-grid cell, added to the first `cells` adapter outputs (an image's patch tokens;
    a video's space-pooled ones, its time-pooled tokens after them unchanged). Not in the thesis: Llama's rotary
    positions are relative, so without it a visual token's cell reaches the LM only through the tower's features."""

    def __init__(self, cells: int, width: int) -> None:
        super().__init__()
        self.embed = nn.Parameter(torch.randn(cells, width) * 0.02)  # 0.02: Llama's initializer_range

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = self.embed.shape[0]
        if x.shape[1] < n:
            raise ArtifactError(f"{x.shape[1]} visual tokens, but the adapter's grid positions are for {n}")
        return torch.cat([x[:, :n] + self.embed.to(x.dtype), x[:, n:]], 1)


def adapter_module(kind: str, vision_width: int, lm_width: int, grid_cells: int = 0) -> nn.Module:
    """§4.2.1: a linear projection (LocVLM-B) or a two-layer GELU MLP (LocVLM-L, LLaVA-1.5's); with grid_cells > 0
    followed by GridPositions (`locvlm.grid_positions`)."""
    if kind == "linear":
        layers = [nn.Linear(vision_width, lm_width)]
    elif kind == "mlp":
        layers = [nn.Linear(vision_width, lm_width), nn.GELU(), nn.Linear(lm_width, lm_width)]
    else:
        raise ArtifactError(f"unknown adapter {kind!r}; use linear or mlp")
    if grid_cells:
        return nn.Sequential(*layers, GridPositions(grid_cells, lm_width))
    return layers[0] if len(layers) == 1 else nn.Sequential(*layers)


class TowerTokens(nn.Module):
    """The itp ImageTower's patch tokens (B, N, width) in raster order, CLS dropped: the output of block `layer`
    (LLaVA's vision_feature_layer counting: −2 the penultimate, §4.2.1 builds on LLaVA), or with layer None the
    tower's final tokens after its last LayerNorm (open_clip's output_tokens)."""

    def __init__(self, tower: nn.Module, layer: int | None = None) -> None:
        super().__init__()
        self.tower, self.layer = tower, layer
        self.tower.visual.output_tokens = True
        blocks = len(self.tower.visual.transformer.resblocks)
        if layer is not None and not -blocks <= layer < blocks:
            raise ArtifactError(f"locvlm.vision_layer = {layer}: the tower has {blocks} blocks; use -{blocks} … "
                                f"{blocks - 1} (-2: the penultimate, as LLaVA) or null (the final tokens)")

    @property
    def width(self) -> int:
        return int(self.tower.visual.transformer.width)

    @property
    def cells(self) -> int:
        """Patch tokens an image gives: the tower's grid."""
        rows, cols = self.tower.visual.grid_size  # open_clip's (H / patch, W / patch)
        return int(rows) * int(cols)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.tower.prepare(images)
        if self.layer is None:
            return self.tower.visual(x)[1]
        out = self.tower.visual.forward_intermediates(x, indices=[self.layer], stop_early=True,
                                                      intermediates_only=True, output_fmt="NLC")
        return out["image_intermediates"][0]  # the block's output, before any final LayerNorm


class LlavaTokens(nn.Module):
    """A LLaVA checkpoint's vision tower: hidden states of `vision_feature_layer`, CLS dropped ("default")."""

    def __init__(self, llava: nn.Module, image_processor: Any) -> None:
        super().__init__()
        self.vision = llava.model.vision_tower
        self.layer = llava.config.vision_feature_layer
        self.keep_cls = llava.config.vision_feature_select_strategy == "full"
        size = image_processor.crop_size if getattr(image_processor, "crop_size", None) else image_processor.size
        self.side = int(size["height"] if "height" in size else size["shortest_edge"])
        self.register_buffer("mean", torch.tensor(image_processor.image_mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(image_processor.image_std).view(1, 3, 1, 1), persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(images, size=(self.side, self.side), mode="bicubic", antialias=True, align_corners=False)
        hidden = self.vision((x - self.mean) / self.std, output_hidden_states=True).hidden_states[self.layer]
        return hidden if self.keep_cls else hidden[:, 1:]


class LocVLM(nn.Module):
    """images (B, 3, H, W) in [0, 1] or videos (B, T, 3, H, W) + text -> a causal LM's loss, likelihoods or
    generations."""

    def __init__(self, config: dict[str, Any], vision: nn.Module, adapter: nn.Module, lm: nn.Module,
                 tokenizer: Any) -> None:
        super().__init__()
        self.config = dict(config)
        self.vision, self.adapter, self.lm, self.tokenizer = vision, adapter, lm, tokenizer

    @property
    def device(self) -> torch.device:
        return next(self.lm.parameters()).device

    @property
    def caption_prompt(self) -> str | None:
        """The prompt this model was trained to describe a frame with (the fixture's stage 1); None for a
        pretrained checkpoint, which is asked in words."""
        return None if self.config.get("kind") == "llava" else CAPTION_QUESTION

    # --- visual tokens --------------------------------------------------------------------------------------------

    def visual_tokens(self, pixels: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, N, d_lm); (B, T, 3, H, W) -> (B, N + T, d_lm), pooled before the adapter (§4.5.4);
        on the model's device, wherever the pixels were."""
        pixels = pixels.to(self.device)
        if pixels.dim() == 4:
            return self.adapter(self.vision(pixels))
        b, t = pixels.shape[:2]
        tokens = self.vision(pixels.flatten(0, 1)).unflatten(0, (b, t))  # (B, T, N, d)
        return self.adapter(torch.cat([tokens.mean(1), tokens.mean(2)], 1))

    # --- sequences ------------------------------------------------------------------------------------------------

    def encode(self, question: str, answer: str | None = None) -> tuple[list[int], list[bool], int]:
        """One question (and answer) as the LM reads it, the layout of training, generation and likelihood scoring
        alike (`prompt_parts`): the text's token ids (no special tokens), which of them are the answer's (every token
        overlapping the text after the prompt, the separator `join` adds and a boundary-straddling token included)
        and the index of the first token after the visual tokens. Tokens are found by character offsets in the
        tokenised whole text, so a word that tokenises differently after the prompt is taken as it is tokenised."""
        head, tail = prompt_parts(self.config, question)
        prompt = head + tail
        text = prompt if answer is None else join(prompt, answer)
        enc = self.tokenizer(text, add_special_tokens=False, return_offsets_mapping=True)
        offsets = enc["offset_mapping"]
        cut = next((k for k, (start, _) in enumerate(offsets) if start >= len(head)), len(offsets))
        return list(enc["input_ids"]), candidate_token_mask(offsets, len(prompt), len(text)), cut

    def sequences(self, visual: torch.Tensor, questions: Sequence[str], answers: Sequence[str] | None = None
                  ) -> dict[str, torch.Tensor]:
        """inputs_embeds [BOS, text before the image, visual, the rest (, answer, EOS)] as `encode` lays them out;
        attention mask and labels (the answer's tokens and EOS only), right-padded."""
        tok, embed = self.tokenizer, self.lm.get_input_embeddings()
        rows, labels, cuts = [], [], []
        for i, q in enumerate(questions):
            ids, mask, cut = self.encode(q, None if answers is None else answers[i])
            lab = [t if m else IGNORE for t, m in zip(ids, mask, strict=True)]
            if answers is not None:  # training teaches the answer to end: EOS is labelled (scoring never adds it)
                ids, lab = ids + [tok.eos_token_id], lab + [tok.eos_token_id]
            rows.append(ids)
            labels.append(lab)
            cuts.append(cut)
        n_vis, width = visual.shape[1], max(map(len, rows))
        device = visual.device
        ids = torch.full((len(rows), width), tok.pad_token_id, dtype=torch.long, device=device)
        lab = torch.full((len(rows), 1 + n_vis + width), IGNORE, dtype=torch.long, device=device)
        mask = torch.zeros(len(rows), 1 + n_vis + width, dtype=torch.long, device=device)
        for i, (r, la, c) in enumerate(zip(rows, labels, cuts, strict=True)):
            ids[i, :len(r)] = torch.tensor(r)
            lab[i, 1:1 + c] = torch.tensor(la[:c], dtype=torch.long)
            lab[i, 1 + n_vis + c:1 + n_vis + len(la)] = torch.tensor(la[c:], dtype=torch.long)
            mask[i, :1 + n_vis + len(r)] = 1
        bos = embed(torch.full((len(rows), 1), tok.bos_token_id, dtype=torch.long, device=device))
        text, visual = embed(ids), visual.to(bos.dtype)
        if not any(cuts):  # every image first (the fixture's default layout): one concatenation
            inputs = torch.cat([bos, visual, text], 1)
        else:
            inputs = torch.stack([torch.cat([bos[i], text[i, :c], visual[i], text[i, c:]]) for i, c in enumerate(cuts)])
        return {"inputs_embeds": inputs, "attention_mask": mask, "labels": lab}

    def loss(self, pixels: torch.Tensor, questions: Sequence[str], answers: Sequence[str]) -> torch.Tensor:
        """Next-token cross-entropy over the answers' tokens (teacher forcing)."""
        seq = self.sequences(self.visual_tokens(pixels), questions, answers)
        return self.lm(**seq).loss

    def forward(self, pixels: torch.Tensor, questions: Sequence[str], answers: Sequence[str]) -> torch.Tensor:
        return self.loss(pixels, questions, answers)  # what the shared loop calls (DDP wraps forward)

    @torch.no_grad()
    def generate(self, pixels: torch.Tensor, questions: Sequence[str], max_new_tokens: int = 32,
                 temperature: float = 0.0, seed: int = 0) -> list[str]:
        """Answers, greedy at temperature 0, else sampled with torch's generator seeded by `seed` (reproducible)."""
        visual = self.visual_tokens(pixels)
        seq = [self.sequences(visual[i:i + 1], [q]) for i, q in enumerate(questions)]
        width = max(s["inputs_embeds"].shape[1] for s in seq)
        embeds, masks = [], []
        for s in seq:  # left padding: every prompt ends where generation starts
            pad = width - s["inputs_embeds"].shape[1]
            embeds.append(F.pad(s["inputs_embeds"], (0, 0, pad, 0)))
            masks.append(F.pad(s["attention_mask"], (pad, 0)))
        torch.manual_seed(seed)
        out = self.lm.generate(inputs_embeds=torch.cat(embeds), attention_mask=torch.cat(masks),
                               max_new_tokens=max_new_tokens, do_sample=temperature > 0,
                               temperature=temperature if temperature > 0 else None, top_p=None, top_k=None,
                               pad_token_id=self.tokenizer.pad_token_id, eos_token_id=self.tokenizer.eos_token_id)
        return [t.strip() for t in self.tokenizer.batch_decode(out, skip_special_tokens=True)]

    # --- folders --------------------------------------------------------------------------------------------------

    @classmethod
    def build(cls, tower: nn.Module, tokenizer: Any, adapter: str, lm: dict[str, Any],
              vision_layer: int | None = None, grid_positions: bool = False, image_position: str = "before"
              ) -> LocVLM:
        """The fixture model: an itp tower read at `vision_layer` (TowerTokens), a fresh adapter (with a learned
        embedding per grid cell if `grid_positions`) and a Llama from `lm` (LlamaConfig fields); its visual tokens
        before or after the question (`image_position`)."""
        if image_position not in ("before", "after"):
            raise ArtifactError(f"image_position {image_position!r}; use before or after")
        from transformers import LlamaConfig, LlamaForCausalLM

        vision = TowerTokens(tower, vision_layer)
        cfg = LlamaConfig(**lm, vocab_size=len(tokenizer), bos_token_id=tokenizer.bos_token_id,
                          eos_token_id=tokenizer.eos_token_id, pad_token_id=tokenizer.pad_token_id)
        model = LlamaForCausalLM(cfg)
        cells = vision.cells if grid_positions else 0
        config = {"kind": "fixture", "adapter": adapter, "vision_width": vision.width, "lm": lm,
                  "vision_layer": vision_layer, "grid_cells": cells, "image_position": image_position}
        return cls(config, vision, adapter_module(adapter, vision.width, cfg.hidden_size, cells), model, tokenizer)

    @classmethod
    def from_llava(cls, folder: str | Path) -> LocVLM:
        """The paper preset: a LLaVA-style checkpoint (LlavaForConditionalGeneration + its processor) from a local
        folder; its projector is the adapter, its language model the LM."""
        from transformers import AutoProcessor, LlavaForConditionalGeneration

        folder = Path(folder)
        fix = ("put a LLaVA-1.5 folder in transformers' layout there, e.g. llava-hf/llava-1.5-13b-hf (weights are "
               "never downloaded at run time)")
        hf = checkpoint_config(folder, "LLaVA checkpoint", fix)  # checked before any weights load
        kind, arch = hf.get("model_type"), hf.get("architectures") or []
        if kind != "llava" or (arch and "LlavaForConditionalGeneration" not in arch):
            raise ArtifactError(f"{folder}: not a LLaVA checkpoint (config.json: model_type {kind!r}, architectures "
                                f"{arch}); {fix}")
        try:
            llava = LlavaForConditionalGeneration.from_pretrained(folder)
            processor = AutoProcessor.from_pretrained(folder)
        except Exception as exc:  # transformers raises OSError, SafetensorError … for a corrupt folder
            raise ArtifactError(f"{folder}: not a readable LLaVA checkpoint ({one_line(exc)}); {fix}") from None
        config = {"kind": "llava", "adapter": "llava", "source": str(folder)}
        model = cls(config, LlavaTokens(llava, processor.image_processor), llava.model.multi_modal_projector, llava,
                    processor.tokenizer)
        model.processor = processor  # saved with the checkpoint
        return model.eval()

    def save_pretrained(self, folder: str | Path) -> None:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / CONFIG).write_text(json.dumps(self.config, indent=2, sort_keys=True) + "\n")
        if self.config["kind"] == "llava":
            self.lm.save_pretrained(folder / "llava")
            self.processor.save_pretrained(folder / "llava")
            return
        self.vision.tower.save_pretrained(folder / "vision")
        save_file({k: v.detach().contiguous().cpu() for k, v in self.adapter.state_dict().items()},
                  str(folder / "adapter.safetensors"))
        self.lm.save_pretrained(folder / "lm")
        self.tokenizer.save_pretrained(folder / "tokenizer")

    @classmethod
    def from_pretrained(cls, folder: str | Path) -> LocVLM:
        from transformers import LlamaForCausalLM

        from pipeline.itp.modeling_itp import ImageTower
        from pipeline.locvlm.tokenizer import load_tokenizer

        folder = Path(folder)
        if not (folder / CONFIG).is_file():
            raise ArtifactError(f"{folder}: no LocVLM model ({CONFIG}); run `dvc repro locvlm`")
        config = json.loads((folder / CONFIG).read_text())
        if config["kind"] == "llava":
            return cls.from_llava(folder / "llava")
        # folders saved before locvlm.vision_layer read the final tokens
        vision = TowerTokens(ImageTower.from_pretrained(folder / "vision"), config.get("vision_layer"))
        try:
            lm = LlamaForCausalLM.from_pretrained(folder / "lm")
        except Exception as exc:  # transformers raises OSError, SafetensorError … for a corrupt folder
            raise ArtifactError(f"{folder / 'lm'}: not a readable LM ({one_line(exc)}); run `dvc repro locvlm`") \
                from None
        adapter = adapter_module(config["adapter"], config["vision_width"], lm.config.hidden_size,
                                 config.get("grid_cells", 0))  # folders saved before grid positions have none
        adapter.load_state_dict(load_safetensors(folder / "adapter.safetensors", "run `dvc repro locvlm`"))
        return cls(config, vision, adapter, lm, load_tokenizer(folder / "tokenizer")).eval()
