"""LangToMo latency side by side, fp32 against bf16 autocast, as a table (issue: System 2 ≤ 0.3 s a call here).

    python bench/langtomo.py                      # the fixture preset of params.yaml, 2 threads
    python bench/langtomo.py --params-tier configs/paper.yaml --episodes 0

Rows: one System-2 call (DDIM steps from params), one LTM-S System-1 step, one BC-Scratch step, control
steps/s of a closed-loop LTM-S episode (render + System 1 every step, System 2 every sys1_steps) and its
wall time for `--steps` control steps. Untrained weights: latency does not depend on them.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import diffusers  # noqa: F401  (before mujoco and cv2, docs/design.md §3)
import numpy as np
import torch
from timing import timed

from pipeline.data import metaworld as mw
from pipeline.langtomo.modeling_policy import ActionRegressor, frame_tensor, ltm_s_input
from pipeline.langtomo.modeling_system2 import System2
from pipeline.langtomo.stage import system2_config
from pipeline.params import load_all_params
from pipeline.report import markdown_table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--params-tier", type=Path, default=None, help="a tier file over params.yaml")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--steps", type=int, default=100, help="control steps of the closed-loop row (0: skip it)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    p = load_all_params(args.params, args.params_tier)
    cfg, res = p.langtomo, p.demos.resolution
    torch.manual_seed(0)
    system2 = System2(system2_config(cfg.system2, "epsilon", 384))
    policy = ActionRegressor({"in_chans": 8, "image_size": res, "text_dim": 0, **cfg.system1.vit.model_dump()}).eval()
    bc = ActionRegressor({"in_chans": 3, "image_size": res, "text_dim": 384, **cfg.bc.vit.model_dump()}).eval()
    image, text = torch.rand(1, 3, res, res), torch.randn(1, 384)
    flow = torch.randn(1, 2, res, res)
    g = torch.Generator().manual_seed(0)
    rows = []
    for name, call in (
        (f"System 2 call (DDIM {cfg.system2.ddim_steps}, {cfg.system2.unet.resolution}²)",
         lambda: system2.predict(image, flow, text, g)),
        ("System 1 step (LTM-S)", lambda: policy(ltm_s_input(image, image, flow))),
        ("BC-Scratch step", lambda: bc(image, text)),
    ):
        times = []
        for bf16 in (False, True):
            with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                times.append(timed(call, args.repeats))
        rows.append([name + ", ms", 1000 * times[0], 1000 * times[1], times[0] / times[1]])
    if args.steps:
        menv = mw.make_env(p.demos.tasks[0], "corner", p.demos.eval_seeds.start, res)
        seconds = []
        for bf16 in (False, True):
            obs, start, y = menv.reset(), time.perf_counter(), None
            with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                for t in range(args.steps):
                    x = frame_tensor(mw.render_rgb(menv))[None]
                    if t % cfg.period(p.flow.demos.offset) == 0:  # later calls: the last forecast, reversed (§6.5.2)
                        x_i, y = x, system2.predict(x, None if y is None else -y, text, g).float()
                    action = policy(ltm_s_input(x_i, x, y))[0].float().numpy()
                    obs, *_ = menv.step(np.clip(action, -1, 1))
            seconds.append(time.perf_counter() - start)
        per_step = [1000 * s / args.steps for s in seconds]
        ratio = seconds[0] / seconds[1]
        rows.append([f"LTM-S closed loop, ms per control step ({args.steps} steps)", *per_step, ratio])
        rows.append(["LTM-S control steps/s", *(1000 / v for v in per_step), ratio])
        rows.append(["LTM-S 500-step episode, s (extrapolated)", *(v / 2 for v in per_step), ratio])
        mw.close_renderer()
    print(f"LangToMo latency, {args.threads} threads, untrained weights, {res}² frames\n")
    print(markdown_table(["what", "fp32", "bf16 autocast", "fp32 / bf16"], rows))


if __name__ == "__main__":
    main()
