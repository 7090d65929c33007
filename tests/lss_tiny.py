"""A few LSS steps with the shared loop on random videos; tests run it under torchrun (2 gloo processes).

    python -m torch.distributed.run --nproc_per_node=2 tests/lss_tiny.py --out DIR

Writes OUT/rank<r>.safetensors: every rank's final student and teacher weights and uniform-prior histories.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save_file

from pipeline.itp.modeling_itp import ImageTower
from pipeline.lss.modeling_lss import LSSModel, VideoEncoder
from pipeline.lss.params import LSSConfig
from pipeline.lss.stage import ROWS, lss_loss_fn, train_row

TOWER = {"kind": "vit", "image_size": 32, "patch_size": 8, "width": 32, "layers": 2, "heads": 2, "mlp_ratio": 2.0,
         "embed_dim": 16, "text": "minilm"}


def tiny_cfg(steps: int = 3) -> LSSConfig:
    return LSSConfig.model_validate({"views": {"frames": 2, "size": 32}, "eval": {"frames": 2}, "train": {
        "steps": steps, "batch_size": 2, "lr": 1e-3, "schedule": "constant", "checkpoint_every": 100,
        "log_every": 1}, "objective": {"momentum": 0.5}})


def tiny_model(seed: int = 0, n: int = 3) -> LSSModel:
    torch.manual_seed(seed)
    basis = torch.nn.functional.normalize(torch.randn(n, TOWER["embed_dim"]), dim=-1)
    return LSSModel(VideoEncoder(ImageTower(TOWER), 2), basis, basis.flip(0))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    cfg = tiny_cfg()
    frames = np.random.default_rng(0).integers(0, 256, (4, 6, 32, 32, 3), dtype=np.uint8)
    model = tiny_model()
    train_row("lss", model, lss_loss_fn(ROWS["lss"], cfg, 3), frames, cfg, seed=0, ckpt_dir=args.out / "ckpt",
              live_dir=None, device="cpu")
    args.out.mkdir(parents=True, exist_ok=True)
    save_file({k: v.contiguous() for k, v in model.state_dict().items()},
              str(args.out / f"rank{os.environ.get('RANK', '0')}.safetensors"))


if __name__ == "__main__":
    main()
