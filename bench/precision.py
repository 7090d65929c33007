"""The bf16 decision on this machine, switch by switch, and the fp32 / bf16 ratio of each bf16 path (`make bench`).

    python bench/precision.py                     # params.yaml
    python bench/precision.py --params-tier configs/quality.yaml

Every bf16 switch of the params (`auto` turns bf16 on only where the device runs it natively) with what it runs
here, then one timing per path that a switch controls, fp32 against bf16 autocast, side by side in one run:
RAFT inference (flow.eval_bf16, flow.demos.bf16), a RAFT training step (flow.train.bf16), a System 2 call and
an LTM-S System 1 step (eval_metaworld.bf16). Untrained weights: speed does not depend on them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import diffusers  # noqa: F401  (before mujoco and cv2, docs/design.md §3)
import numpy as np
import torch
from timing import timed

from pipeline.flow.configuration_flow import RAFTConfig
from pipeline.flow.estimators import make_estimator
from pipeline.flow.loss import sequence_loss
from pipeline.flow.modeling_flow import RAFTFlow
from pipeline.langtomo.modeling_policy import ActionRegressor, ltm_s_input
from pipeline.langtomo.modeling_system2 import System2
from pipeline.langtomo.stage import system2_config
from pipeline.params import load_all_params
from pipeline.report import markdown_table
from pipeline.train.device import autocast, precision_info
from pipeline.train.params import TrainConfig


def switches(p) -> dict[str, object]:
    """Every bf16 switch of the loaded params, by its params.yaml key."""
    found = {"flow.eval_bf16": p.flow.eval_bf16, "flow.demos.bf16": p.flow.demos.bf16,
             "eval_metaworld.bf16": p.eval_metaworld.bf16}

    def walk(prefix: str, section) -> None:  # every training block (TrainConfig) of every stage
        if isinstance(section, TrainConfig):
            found[f"{prefix}.bf16"] = section.bf16
            return
        for name in type(section).model_fields:
            value = getattr(section, name)
            if hasattr(type(value), "model_fields"):
                walk(f"{prefix}.{name}" if prefix else name, value)

    walk("", p)
    return found


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--params-tier", type=Path, default=None, help="a tier file over params.yaml")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    p = load_all_params(args.params, args.params_tier)
    cpu = torch.device("cpu")
    info = precision_info(cpu, **switches(p))
    print(f"CPU dispatch {info['cpu_capability']}, AMX {torch.cpu._is_amx_tile_supported()}, AVX-512-BF16 "
          f"{torch.cpu._is_avx512_bf16_supported()}, oneDNN bf16 {torch.ops.mkldnn._is_mkldnn_bf16_supported()}: "
          f"bf16 {'native' if info['native_bf16'] else 'not native (emulated)'} here, so auto = "
          f"{'bf16' if info['native_bf16'] else 'fp32'}\n")
    print(markdown_table(["switch", "set", "runs here"],
                         [[k, str(v["set"]), "bf16" if v["ran"] else "fp32"] for k, v in info["bf16"].items()]))

    torch.manual_seed(0)
    res, size = p.demos.resolution, p.world.size
    raft = RAFTFlow(RAFTConfig.from_params(p.flow.model))
    frames = np.random.default_rng(0).integers(0, 255, (16, size, size, 3), dtype=np.uint8)
    crop = torch.rand(p.flow.train.batch_size, 3, p.flow.crop, p.flow.crop) * 255
    target, valid = torch.zeros(len(crop), 2, p.flow.crop, p.flow.crop), torch.ones(len(crop), p.flow.crop,
                                                                                     p.flow.crop)

    def raft_step(bf16: bool) -> None:
        with autocast(cpu, bf16):
            loss = sequence_loss(raft(crop, crop), target, valid, p.flow.gamma)
        loss.backward()

    system2 = System2(system2_config(p.langtomo.system2, "epsilon", 384))
    policy = ActionRegressor({"in_chans": 8, "image_size": res, "text_dim": 0,
                              **p.langtomo.system1.vit.model_dump()}).eval()
    image, flow, text = torch.rand(1, 3, res, res), torch.randn(1, 2, res, res), torch.randn(1, 384)
    g = torch.Generator().manual_seed(0)

    def inference(call):
        def run(bf16: bool) -> None:
            with torch.no_grad(), autocast(cpu, bf16):
                call()
        return run

    paths = [
        ("RAFT inference, 16 pairs", "flow.eval_bf16, flow.demos.bf16",
         lambda bf16: make_estimator("raft", raft, 16, bf16=bf16, device=cpu)(frames, frames)),
        (f"RAFT training step, batch {len(crop)}", "flow.train.bf16", raft_step),
        (f"System 2 call (DDIM {p.langtomo.system2.ddim_steps})", "eval_metaworld.bf16",
         inference(lambda: system2.predict(image, flow, text, g))),
        ("LTM-S System 1 step", "eval_metaworld.bf16", inference(lambda: policy(ltm_s_input(image, image, flow)))),
    ]
    rows = []
    for name, switch, fn in paths:
        ms = [1000 * timed(lambda f=fn, b=bf16: f(b), args.repeats) for bf16 in (False, True)]
        rows.append([name, switch, ms[0], ms[1], ms[0] / ms[1]])
    print(f"\nbf16 paths, {args.threads} threads, ms per call (fp32 / bf16 > 1: bf16 is faster here)\n")
    print(markdown_table(["path", "switch", "fp32 ms", "bf16 ms", "fp32 / bf16"], rows))


if __name__ == "__main__":
    main()
