"""A few LocVLM stage-2 steps with the shared loop on random frames; tests run it under torchrun (2 gloo
processes).

    python -m torch.distributed.run --nproc_per_node=2 tests/locvlm_tiny.py --out DIR

Writes OUT/rank<r>.safetensors: every rank's final adapter and LM weights.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import torch
from safetensors.torch import save_file

from pipeline.itp.modeling_itp import ImageTower
from pipeline.locvlm.modeling_locvlm import LocVLM
from pipeline.locvlm.templates import LOC_QUESTIONS, LOCPRED_TARGET, REPR
from pipeline.locvlm.tokenizer import train_tokenizer
from pipeline.train import fit
from pipeline.train.params import TrainConfig

LM = {"hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 1, "num_attention_heads": 2,
      "num_key_value_heads": 2, "max_position_embeddings": 128}
QUESTIONS = [LOC_QUESTIONS[i].format(category=c, repr=REPR["box"]) for i, c in enumerate(["red circle", "blue star"])]
ANSWERS = [LOCPRED_TARGET.format(loc=f"[{i}, 52, 13, 63]") for i in (4, 40)]


def tiny_model() -> LocVLM:
    tokenizer = train_tokenizer([q + " " + a for q, a in zip(QUESTIONS, ANSWERS, strict=True)] * 5, 300)
    torch.manual_seed(0)
    tower = ImageTower({"kind": "vit", "image_size": 32, "patch_size": 8, "width": 16, "layers": 1, "heads": 2,
                        "mlp_ratio": 2.0, "embed_dim": 24, "text": "minilm"})
    model = LocVLM.build(tower, tokenizer, "linear", LM)
    for p in model.vision.parameters():
        p.requires_grad_(False)
    return model


def write_tiny_llava(folder: Path, tokenizer) -> Path:
    """A random LLaVA-1.5-style checkpoint (CLIP vision 32², 2 layers; Llama LM of 512 positions: LLaVA's system
    prompt is long in a tiny vocabulary) with its processor files."""
    from transformers import (
        CLIPImageProcessor,
        CLIPVisionConfig,
        LlamaConfig,
        LlavaConfig,
        LlavaForConditionalGeneration,
        LlavaProcessor,
    )

    tokenizer.add_special_tokens({"additional_special_tokens": ["<image>"]})
    cfg = LlavaConfig(vision_config=CLIPVisionConfig(hidden_size=16, intermediate_size=32, num_hidden_layers=2,
                                                     num_attention_heads=2, image_size=32, patch_size=8),
                      text_config=LlamaConfig(vocab_size=len(tokenizer), **{**LM, "max_position_embeddings": 512}),
                      image_token_index=len(tokenizer) - 1)
    torch.manual_seed(0)
    LlavaForConditionalGeneration(cfg).save_pretrained(folder)
    images = CLIPImageProcessor(size={"shortest_edge": 32}, crop_size={"height": 32, "width": 32})
    LlavaProcessor(image_processor=images, tokenizer=tokenizer, patch_size=8,
                   vision_feature_select_strategy="default").save_pretrained(folder)
    return folder


def batch(step: int, g: torch.Generator) -> dict:
    pick = torch.randint(0, 2, (2,), generator=g).tolist()
    return {"pixels": torch.rand(2, 3, 32, 32, generator=g), "questions": [QUESTIONS[i] for i in pick],
            "answers": [ANSWERS[i] for i in pick]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    model = tiny_model()
    cfg = TrainConfig(steps=3, batch_size=2, lr=1e-2, schedule="constant", checkpoint_every=100, log_every=1)
    fit(model, batch, lambda m, b: {"loss": m(b["pixels"], b["questions"], b["answers"])}, cfg, seed=0,
        ckpt_dir=args.out / "ckpt", device="cpu")
    args.out.mkdir(parents=True, exist_ok=True)
    state = {k: v.contiguous() for k, v in model.state_dict().items() if not k.startswith("vision.")}
    save_file(state, str(args.out / f"rank{os.environ.get('RANK', '0')}.safetensors"))


if __name__ == "__main__":
    main()
