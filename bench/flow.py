"""Frames/s of every flow method side by side at the fixture resolution (`make bench`).

RAFT is timed one pair at a time and in batches, in fp32 and under bf16 autocast, with the trained model
in models/flow when it exists (random weights otherwise: the speed is the same). Frames come from the
shapes-world val split when data/world exists (bench reads no test split), else from a textured translation.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from pipeline.flow.baselines import CLASSICAL
from pipeline.flow.configuration_flow import RAFTConfig
from pipeline.flow.estimators import make_estimator
from pipeline.flow.modeling_flow import RAFTFlow
from pipeline.params import load_all_params
from pipeline.report import markdown_table


def frames(world: Path, size: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    if (world / "videos.parquet").is_file():
        from pipeline.flow.data import WorldPairs

        val = WorldPairs(world, "val")
        held = val.pairs(np.arange(count) % len(val))
        frames1, frames2 = held.frames1, held.frames2
        return frames1, frames2
    noise = np.random.default_rng(0).uniform(0, 255, (size + 8, size + 8, 3)).astype(np.float32)
    tex = cv2.GaussianBlur(noise, (0, 0), 1.5).astype(np.uint8)
    a = np.stack([tex[:size, :size]] * count)
    b = np.stack([tex[1:size + 1, 2:size + 2]] * count)
    return a, b


def timed(fn, a: np.ndarray, b: np.ndarray, repeats: int) -> float:
    fn(a[:1], b[:1])  # warm-up
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn(a, b)
        best = min(best, time.perf_counter() - start)
    return len(a) / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--model", type=Path, default=Path("models/flow"))
    ap.add_argument("--world", type=Path, default=Path("data/world"))
    ap.add_argument("--pairs", type=int, default=64, help="frame pairs per timing")
    ap.add_argument("--repeats", type=int, default=3, help="timings per method; the best counts")
    ap.add_argument("--threads", type=int, default=0, help="torch and OpenCV threads (0: their defaults)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
        cv2.setNumThreads(args.threads)
    p = load_all_params(args.params)
    size = p.world.size
    a, b = frames(args.world, size, args.pairs)
    trained = (args.model / "model.safetensors").is_file()
    model = (RAFTFlow.from_pretrained(args.model) if trained
             else RAFTFlow(RAFTConfig.from_params(p.flow.model)))
    rows = []
    for batch, bf16 in ((1, False), (16, False), (16, True)):
        fps = timed(make_estimator("raft", model, batch, bf16), a, b, args.repeats)
        rows.append([f"raft ({'bf16' if bf16 else 'fp32'}, batch {batch})", fps, 1000 / fps])
    for name in CLASSICAL:
        fps = timed(make_estimator(name), a, b, args.repeats)
        rows.append([name, fps, 1000 / fps])
    h, w = a.shape[1:3]
    print(f"flow frames/s at {h}×{w}, {len(a)} pairs, {torch.get_num_threads()} torch threads, "
          f"{cv2.getNumThreads()} OpenCV threads, RAFT {'trained' if trained else 'random'} weights, "
          f"{model.config.num_updates} updates\n")
    print(markdown_table(["method", "frames/s", "ms/frame"], rows))


if __name__ == "__main__":
    main()
