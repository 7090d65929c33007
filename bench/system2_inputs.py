"""Does System 2 use its inputs? Held-out EPE (px) of a trained System 2 with the true previous flow, with zeros and
with noise in its place, beside zero and last motion, and on moving pixels only (|flow| > 0.5 px), as a table.

    python bench/system2_inputs.py                           # models/langtomo/system2 on data/demos' val split
    python bench/system2_inputs.py --model system2_regress --pairs 120
"""

from __future__ import annotations

import argparse
from pathlib import Path

import diffusers  # noqa: F401  (before mujoco and cv2, docs/design.md §3)
import numpy as np
import torch

from pipeline.langtomo.data import DemoVideos
from pipeline.langtomo.modeling_policy import flow_tensor, frame_tensor
from pipeline.langtomo.modeling_system2 import System2
from pipeline.params import load_all_params
from pipeline.report import markdown_table
from pipeline.text import load_encoder


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--model", default="system2", help="folder under models/langtomo")
    ap.add_argument("--pairs", type=int, default=120)
    args = ap.parse_args()
    p = load_all_params(args.params)
    held = DemoVideos.load(Path("data/demos"), Path("data/flow"), ("val",), load_encoder(p.langtomo.text).encode,
                           tasks=list(p.demos.tasks))
    pairs = [(e, i) for e, flow in enumerate(held.flow) for i in range(held.k, len(flow))
             if np.abs(flow[i, 0].astype(np.float32)).max() > 0]
    pairs = [pairs[int(j)] for j in np.round(np.linspace(0, len(pairs) - 1, min(args.pairs, len(pairs))))]
    model = System2.from_pretrained(Path("models/langtomo") / args.model)
    g = torch.Generator().manual_seed(0)
    sums = dict.fromkeys(("true previous flow", "zero previous flow", "noise previous flow", "zero motion",
                          "last motion", "moving pixels: System 2", "moving pixels: zero motion"), 0.0)
    for e, i in pairs:
        image, text = frame_tensor(held.rgb[e][i])[None], torch.from_numpy(held.text[e])[None]
        truth, prev = flow_tensor(held.flow[e][i, 0])[None], flow_tensor(held.flow[e][i, 1])[None]
        pred = model.predict(image, prev, text, g)
        for key, guess in (("true previous flow", pred), ("zero previous flow",
                                                          model.predict(image, torch.zeros_like(prev), text, g)),
                           ("noise previous flow", model.predict(image, None, text, g)),
                           ("zero motion", torch.zeros_like(truth)), ("last motion", -prev)):
            sums[key] += float((guess - truth).norm(dim=1).mean())
        moving = truth.norm(dim=1) > 0.5
        if moving.any():
            sums["moving pixels: System 2"] += float((pred - truth).norm(dim=1)[moving].mean())
            sums["moving pixels: zero motion"] += float(truth.norm(dim=1)[moving].mean())
    print(f"System 2 `{args.model}` ({model.config['prediction']}), {len(pairs)} held-out pairs, EPE px\n")
    print(markdown_table(["input / guess", "EPE"], [[k, v / len(pairs)] for k, v in sums.items()]))


if __name__ == "__main__":
    main()
