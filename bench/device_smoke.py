"""Every model of the pipeline trained and evaluated a few steps on one device, as a table (docs/design.md §7).

    python bench/device_smoke.py                 # device auto: CUDA when present
    python bench/device_smoke.py --device cpu --steps 2

Each model goes through the stage's own code path: the shared loop `fit` (device param, bf16 autocast for the
device in use) on synthetic textured translations, then the stage's predict path on the same device. It checks
that the GPU path runs end to end and prints s/step, the loss before and after, inference pairs/s and the
peak GPU memory; about 2 minutes on one GPU (models: the fixture and paper flow presets).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from pipeline.flow.configuration_flow import RAFTConfig
from pipeline.flow.estimators import make_estimator
from pipeline.flow.modeling_flow import RAFTFlow
from pipeline.flow.stage import flow_loss_fn
from pipeline.params import load_all_params
from pipeline.report import markdown_table
from pipeline.train import fit
from pipeline.train.device import resolve_device, set_deterministic


def textured_pairs(size: int, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`count` smooth random textures and the same moved by a whole-pixel (dx, dy) in [-3, 3]: a, b, flow."""
    from scipy.ndimage import gaussian_filter

    a, b, f = [], [], []
    for _ in range(count):
        big = gaussian_filter(rng.uniform(0, 255, (size + 8, size + 8, 3)), (1.5, 1.5, 0))
        big = ((big - big.min()) / (np.ptp(big) + 1e-6) * 255).astype(np.uint8)
        dx, dy = (int(v) for v in rng.integers(-3, 4, 2))
        a.append(big[4:4 + size, 4:4 + size])
        b.append(big[4 - dy:4 - dy + size, 4 - dx:4 - dx + size])  # b(x + d) = a(x)
        f.append(np.broadcast_to(np.float32([dx, dy]), (size, size, 2)))
    return np.stack(a), np.stack(b), np.stack(f)


def smoke_flow(name: str, config: RAFTConfig, size: int, args: argparse.Namespace, device: torch.device) -> list:
    train_cfg = load_all_params(args.params).flow.train.model_copy(
        update={"steps": args.steps, "batch_size": args.batch, "bf16": args.bf16, "checkpoint_every": args.steps,
                "log_every": 1})

    def batch_fn(step: int, g: torch.Generator) -> dict[str, torch.Tensor]:
        rng = np.random.default_rng(int(torch.randint(0, 2**31, (1,), generator=g)))
        a, b, f = (torch.from_numpy(x).permute(0, 3, 1, 2).float() for x in textured_pairs(size, args.batch, rng))
        return {"image1": a, "image2": b, "flow": f, "valid": torch.ones(args.batch, size, size)}

    torch.manual_seed(0)
    model = RAFTFlow(config)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    with tempfile.TemporaryDirectory() as ckpt:
        start = time.perf_counter()
        result = fit(model, batch_fn, flow_loss_fn(0.8), train_cfg, seed=0, ckpt_dir=Path(ckpt), desc=name,
                     device=device)
        step_s = (time.perf_counter() - start) / args.steps
    a, b, gt = textured_pairs(size, args.pairs, np.random.default_rng(1))
    estimate = make_estimator("raft", result.model, batch_size=16, bf16=args.bf16, device=device)
    estimate(a[:1], b[:1])  # warm-up
    start = time.perf_counter()
    flow = estimate(a, b)
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    fps = len(a) / (time.perf_counter() - start)
    epe = float(np.linalg.norm(flow - gt, axis=-1).mean())
    peak = torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None
    on = str(next(result.model.parameters()).device)
    return [name, f"{size}²", on, sum(p.numel() for p in model.parameters()), step_s, result.losses[0],
            result.losses[-1], fps, epe, peak]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="auto", help="auto, cpu, cuda or cuda:N")
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--steps", type=int, default=20, help="training steps per model")
    ap.add_argument("--batch", type=int, default=4, help="training batch")
    ap.add_argument("--pairs", type=int, default=32, help="pairs scored after training")
    ap.add_argument("--bf16", action="store_true", help="bf16 autocast in training and inference")
    ap.add_argument("--deterministic", action="store_true", help="torch deterministic algorithms")
    ap.add_argument("--skip-paper", action="store_true", help="only the fixture-size models")
    args = ap.parse_args()
    device = resolve_device(args.device)
    set_deterministic(args.deterministic)
    p = load_all_params(args.params)
    paper = load_all_params(args.params, Path("configs/paper.yaml"))
    models = [("flow raft (fixture)", RAFTConfig.from_params(p.flow.model), p.flow.crop)]
    if not args.skip_paper:
        models.append(("flow raft (paper)", RAFTConfig.from_params(paper.flow.model), paper.flow.crop))
    rows = [smoke_flow(name, cfg, size, args, device) for name, cfg, size in models]
    gpu = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
    print(f"\ndevice smoke: {device} ({gpu}), {args.steps} steps at batch {args.batch}, "
          f"{'bf16' if args.bf16 else 'fp32'}, deterministic {args.deterministic}\n")
    print(markdown_table(["model", "size", "weights on", "params", "s/step", "loss first", "loss last",
                          "pairs/s", "EPE (px)", "peak GPU MiB"], rows))


if __name__ == "__main__":
    main()
