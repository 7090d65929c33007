"""MVU's likelihood selection against generation-and-match (Table 5.6's speed column), questions / s at equal batch,
fp32 against bf16 autocast, as a table.

    python bench/mvu.py                         # the fixture preset of params.yaml, 2 threads

Both answer the same --batch questions, each an OMT prompt of Table 5.11 with 5 listed candidates on one frame: LS
scores the 5 candidates of every question in one batched pass (eqs 5.4–5.5); generation greedily writes --tokens
tokens an answer, then MiniLM matches it to the candidates. Untrained weights and a tokenizer trained on the
templates: speed does not depend on them. The thesis: 2.42 s against 12.7 s a question (5.2×) at 13B.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from timing import timed

from pipeline.itp.modeling_itp import ImageTower
from pipeline.likelihood import likelihood_scores_vlm
from pipeline.locvlm.modeling_locvlm import LocVLM
from pipeline.locvlm.tokenizer import train_tokenizer
from pipeline.mvu.templates import listed, ls_prompt, omt_item, with_modality
from pipeline.params import load_all_params
from pipeline.report import markdown_table
from pipeline.text import load_encoder

MOTIONS = ["move left", "move right", "grow", "shrink", "rotate"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--tokens", type=int, default=12)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    p = load_all_params(args.params)
    cfg, tower_cfg = p.locvlm, p.itp.tower
    trajectory = [(0.1 + 0.05 * t, 0.5, 0.031) for t in range(p.mvu.tools.detect_frames)]
    omt = [omt_item(name, trajectory) for name in ("red circle", "blue star")]
    prompts = [ls_prompt(with_modality("omt", omt, "What is the red circle doing?"), MOTIONS)] * args.batch
    cands = [listed(MOTIONS)] * args.batch
    tokenizer = train_tokenizer([f"{q} {c}" for q in prompts[:1] for c in cands[0]] * 50, cfg.vocab_size)
    torch.manual_seed(0)
    tower = ImageTower({"kind": "vit", **tower_cfg.model_dump(include={"image_size", "patch_size", "width", "layers",
                                                                       "heads", "mlp_ratio"}),
                        "embed_dim": 384, "text": "minilm"})
    model = LocVLM.build(tower, tokenizer, cfg.adapter, {**cfg.lm.model_dump(),
                                                         "max_position_embeddings": p.mvu.max_positions}).eval()
    model.lm.generation_config.min_new_tokens = args.tokens  # every answer runs the full length
    encoder = load_encoder()
    images = torch.rand(args.batch, 3, p.world.size, p.world.size)

    def generate_and_match() -> None:
        for text, c in zip(model.generate(images, prompts, args.tokens), cands, strict=True):
            emb = encoder.encode([text, *c])
            int(np.argmax(emb[1:] @ emb[0]))

    ls, gen = [], []
    for bf16 in (False, True):
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            ls.append(timed(lambda: likelihood_scores_vlm(model, images, prompts, cands), args.repeats))
            gen.append(timed(generate_and_match, args.repeats))
    rows = [["likelihood selection (questions / s)", *(args.batch / t for t in ls), ls[0] / ls[1]],
            [f"generation-and-match, {args.tokens} tokens (questions / s)", *(args.batch / t for t in gen),
             gen[0] / gen[1]],
            ["LS speed-up over generation (×)", gen[0] / ls[0], gen[1] / ls[1], "—"]]
    n = len(tokenizer(prompts[0], add_special_tokens=False)["input_ids"])
    lm = cfg.lm
    print(f"MVU answer selection, {args.threads} threads, batch {args.batch}, untrained Llama {lm.num_hidden_layers} × "
          f"{lm.hidden_size}, prompts of {n} text tokens + the frame's\n")
    print(markdown_table(["what", "fp32", "bf16 autocast", "fp32 / bf16"], rows))


if __name__ == "__main__":
    main()
