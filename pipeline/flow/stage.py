"""Stage `flow`: train the RAFT-style model, score it against OpenCV, and write the flow of every demo."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from pipeline.errors import ConfigError
from pipeline.flow.baselines import CLASSICAL
from pipeline.flow.configuration_flow import RAFTConfig
from pipeline.flow.data import WorldPairs
from pipeline.flow.demo_flow import read_episodes, run_demo_flows
from pipeline.flow.estimators import make_estimator
from pipeline.flow.evaluate import eval_indices, score_methods, write_comparisons
from pipeline.flow.loss import mean_epe, sequence_loss
from pipeline.flow.modeling_flow import RAFTFlow
from pipeline.flow.params import FlowConfig
from pipeline.io import atomic_dir, check_replaceable
from pipeline.report import markdown_table, write_report
from pipeline.train import TrainResult, fit
from pipeline.train.device import resolve_device, set_deterministic

RAFT_EVAL_BATCH = 16  # pairs per RAFT forward pass in evaluation and demo flows


def flow_loss_fn(gamma: float) -> Callable[[RAFTFlow, dict[str, torch.Tensor]], dict[str, torch.Tensor]]:
    """loss_fn of the shared loop: sequence loss over all GRU updates, EPE of the last one logged."""

    def loss_fn(model: RAFTFlow, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        preds = model(batch["image1"], batch["image2"])
        return {"loss": sequence_loss(preds, batch["flow"], batch["valid"], gamma),
                "epe": mean_epe(preds[-1].detach(), batch["flow"], batch["valid"])}

    return loss_fn


def _check_crop(cfg: FlowConfig, model_cfg: RAFTConfig, size: tuple[int, int]) -> None:
    if cfg.crop % model_cfg.multiple or not model_cfg.min_size <= cfg.crop <= min(size):
        raise ConfigError(f"params.yaml: flow.crop = {cfg.crop} must be a multiple of {model_cfg.multiple}, "
                          f"at least {model_cfg.min_size} (the correlation pyramid of flow.model), at most "
                          f"the world frame size {min(size)}")


def _fingerprint(cfg: FlowConfig, train: WorldPairs) -> dict[str, Any]:
    """What else defines the training run besides cfg.train and the seed, so a changed one never resumes."""
    keys = {"model", "gamma", "crop", "max_shift", "pan_fraction", "paste_shift"}
    flow = cfg.model_dump(mode="json", include=keys)
    return {"flow": flow, "data": train.fingerprint()}


def train_raft(cfg: FlowConfig, seed: int, train: WorldPairs, ckpt_dir: Path, live_dir: Path | None,
               device: str | torch.device = "auto") -> tuple[RAFTFlow, TrainResult]:
    """Train a fresh model with the shared loop (pans during the first pan_fraction of the steps)."""
    torch.manual_seed(seed)  # the initial weights
    model = RAFTFlow(RAFTConfig.from_params(cfg.model))
    pan_steps = round(cfg.pan_fraction * cfg.train.steps)
    batch_fn = train.batch_fn(cfg.train.batch_size, cfg.crop, cfg.max_shift, pan_steps, cfg.paste_shift)
    result = fit(model, batch_fn, flow_loss_fn(cfg.gamma), cfg.train, seed=seed, ckpt_dir=ckpt_dir,
                 live_dir=live_dir, desc="flow train", fingerprint=_fingerprint(cfg, train), device=device)
    return (result.ema or result.model).eval(), result


def _markdown(methods: dict[str, dict[str, Any]], resolution: tuple[int, int], pairs: int,
              summary: dict[str, Any]) -> str:
    rows = [[name, m["epe"], m["epe_objects"], m["epe_background"], 100 * m["outliers"], "—"]
            for name, m in methods.items()]
    table = markdown_table(["method", "EPE (px)", "EPE objects", "EPE background", "outliers (%)", "thesis"], rows)
    h, w = resolution
    return (f"# Flow\n\nHeld-out shapes-world test split: {pairs} frame pairs at {h}×{w}, EPE over "
            "non-occluded pixels; outlier = EPE > 3 px and > 5 % of |flow|. The thesis reports no flow-estimator "
            "figures (it uses RAFT as given), so its column is empty. Frames/s of every method, measured in the "
            f"same run (RAFT in batches of {RAFT_EVAL_BATCH} pairs, the classical methods one pair at a time), "
            "and the training time are in timings/flow.json: they change from run to run, this file does not."
            f"\n\n{table}\nRAFT-style model: {summary['train_steps']} training steps; lower EPE than every "
            "classical baseline: "
            f"{'yes' if summary['raft_beats_baselines'] else 'no'}. "
            f"Demo flows: {summary['demos']['episodes']} episodes, {summary['demos']['rows']} frames, offset "
            f"k = {summary['demos']['offset']}, estimator {summary['demos']['estimator']}.\n\n"
            "Figures: plots/flow/compare_*.png (top: flow colours on one scale; bottom: EPE maps, 0–3 px).\n")


def run_flow(cfg: FlowConfig, seed: int, world_dir: Path, demos_dir: Path, model_dir: Path, out_dir: Path,
             reports_dir: Path, ckpt_dir: Path, device: str | torch.device = "auto",
             deterministic: bool = True) -> dict[str, Any]:
    world_dir, demos_dir, model_dir, out_dir = map(Path, (world_dir, demos_dir, model_dir, out_dir))
    reports_dir, ckpt_dir = Path(reports_dir), Path(ckpt_dir)
    # validate every input and output before the long work starts
    for folder in (out_dir, model_dir):
        check_replaceable(folder, "flow")
    train, test = WorldPairs(world_dir, "train"), WorldPairs(world_dir, "test")
    _check_crop(cfg, RAFTConfig.from_params(cfg.model), train.size)
    episodes = read_episodes(demos_dir)
    device = resolve_device(device)  # once: training, evaluation and the demo flows all run here
    set_deterministic(deterministic)

    model, result = train_raft(cfg, seed, train, ckpt_dir, reports_dir / "train" / "flow", device)
    with atomic_dir(model_dir, "flow") as partial:
        model.save_pretrained(partial)

    estimators = {"raft": make_estimator("raft", model, RAFT_EVAL_BATCH, device=device),
                  "raft_bf16": make_estimator("raft", model, RAFT_EVAL_BATCH, bf16=True, device=device),
                  **{name: make_estimator(name) for name in CLASSICAL}}
    idx = eval_indices(test, cfg.eval_pairs)
    held_out = test.gather(idx)
    methods, flows = score_methods(estimators, held_out)
    timings = {"fps": {name: m.pop("fps") for name, m in methods.items()}, "train_seconds": result.seconds,
               "train_resumed_from": result.resumed_from}
    shown = {k: v for k, v in flows.items() if k != "raft_bf16"}  # bf16 looks the same: one RAFT column
    write_comparisons(reports_dir / "plots" / "flow", held_out, shown)

    demo_method = "raft_bf16" if cfg.demos.estimator == "raft" and cfg.demos.bf16 else cfg.demos.estimator
    demos = run_demo_flows(episodes, demos_dir, out_dir, cfg.demos.offset, estimators[demo_method])
    summary = {"train_steps": result.steps,
               "final_loss": result.losses[-1] if result.losses else None,
               "demos": {**demos, "estimator": demo_method}}
    best = min(CLASSICAL, key=lambda n: methods[n]["epe"])
    summary["raft_beats_baselines"] = methods["raft"]["epe"] < methods[best]["epe"]
    metrics = {"methods": methods, "resolution": list(test.size), "eval_pairs": len(idx), **summary}
    write_report(reports_dir, "flow", metrics, _markdown(methods, test.size, len(idx), summary), timings)
    print(f"flow: RAFT EPE {methods['raft']['epe']:.3f} px vs best baseline {best} "
          f"{methods[best]['epe']:.3f} px on {len(idx)} pairs; {demos['rows']} demo frames -> {out_dir}")
    return metrics
