"""LocVLM generation speed side by side, fp32 against bf16 autocast, as a table.

    python bench/locvlm.py                      # the fixture preset of params.yaml, 2 threads

Rows: ms per answer (a batch of --batch questions on one 64² frame each, greedy, --tokens new tokens), generated
tokens/s, and ms per likelihood-scored closed question (two candidates, one batched pass). Untrained weights and a
tokenizer trained on the templates: speed does not depend on them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from timing import timed

from pipeline.itp.modeling_itp import ImageTower
from pipeline.likelihood import likelihood_select_vlm
from pipeline.locvlm.modeling_locvlm import LocVLM
from pipeline.locvlm.templates import LOC_QUESTIONS, LOCPRED_TARGET, REPR
from pipeline.locvlm.tokenizer import train_tokenizer
from pipeline.params import load_all_params
from pipeline.report import markdown_table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--params-tier", type=Path, default=None, help="a tier file over params.yaml")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--tokens", type=int, default=24)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    p = load_all_params(args.params, args.params_tier)
    cfg, tower_cfg = p.locvlm, p.itp.tower
    corpus = [LOC_QUESTIONS[i % 5].format(category=f"object {i}", repr=REPR["box"]) + " "
              + LOCPRED_TARGET.format(loc=f"[{i % 224}, {(7 * i) % 224}, 13, 63]") for i in range(500)]
    tokenizer = train_tokenizer(corpus, cfg.vocab_size)
    torch.manual_seed(0)
    tower = ImageTower({"kind": "vit", **tower_cfg.model_dump(include={"image_size", "patch_size", "width", "layers",
                                                                       "heads", "mlp_ratio"}),
                        "embed_dim": 384, "text": "minilm"})
    model = LocVLM.build(tower, tokenizer, cfg.adapter, cfg.lm.model_dump()).eval()
    images = torch.rand(args.batch, 3, p.world.size, p.world.size)
    questions = [LOC_QUESTIONS[0].format(category="red circle", repr=REPR["box"])] * args.batch
    model.lm.generation_config.min_new_tokens = args.tokens  # every answer runs the full length: tokens/s is exact
    rows, gen, lik = [], [], []
    for bf16 in (False, True):
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            gen.append(timed(lambda: model.generate(images, questions, args.tokens), args.repeats))
            lik.append(timed(lambda: likelihood_select_vlm(model, images[:1], "Is there a red circle in the image?",
                                                           ["Yes.", "No."]), args.repeats))
    per_answer = [1000 * t / args.batch for t in gen]
    rows.append([f"ms per answer ({args.tokens} tokens, batch {args.batch})", *per_answer, gen[0] / gen[1]])
    rows.append(["generated tokens/s", *(args.batch * args.tokens / t for t in gen), gen[0] / gen[1]])
    rows.append(["ms per likelihood-scored question (2 candidates)", *(1000 * t for t in lik), lik[0] / lik[1]])
    lm = cfg.lm
    print(f"LocVLM generation, {args.threads} threads, untrained weights, Llama {lm.num_hidden_layers} × "
          f"{lm.hidden_size}, {p.world.size}² frames\n")
    print(markdown_table(["what", "fp32", "bf16 autocast", "fp32 / bf16"], rows))


if __name__ == "__main__":
    main()
