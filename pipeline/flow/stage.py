"""Stage `flow`: train the RAFT-style model on the training mix, score every method on the held-out benchmarks
(val: model selection and the ranking; test: scored once), and write the flow of every demo."""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.errors import ConfigError
from pipeline.flow.baselines import CLASSICAL
from pipeline.flow.benchmarks import POOLING, SPLITS, build_benchmarks, rank, relative_score, score_all
from pipeline.flow.configuration_flow import RAFTConfig
from pipeline.flow.data import WorldPairs
from pipeline.flow.demo_flow import read_episodes, run_demo_flows
from pipeline.flow.estimators import RANKING_NAME, make_estimator, zero_flow
from pipeline.flow.figures import write_comparisons
from pipeline.flow.loss import mean_epe, sequence_loss
from pipeline.flow.metrics import POOLINGS
from pipeline.flow.modeling_flow import RAFTFlow
from pipeline.flow.params import FlowConfig
from pipeline.flow.sources import DemoPairs, TrainingMix
from pipeline.io import atomic_dir, check_replaceable, write_json
from pipeline.report import markdown_table, write_report
from pipeline.train import TrainResult, fit
from pipeline.train.device import precision_info, resolve_bf16, resolve_device, set_deterministic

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


def _pretrained(cfg: FlowConfig) -> tuple[RAFTFlow | None, dict[str, Any] | None]:
    """flow.pretrained's torchvision RAFT for the demo flows and its report entry; (None, None) when unset.
    The thesis makes LangToMo's flow targets with pretrained RAFT (§6.5.2)."""
    if cfg.pretrained is None:
        return None, None
    if cfg.demos.estimator != "raft":  # the pretrained model makes the demo flows only: any other choice ignores it
        raise ConfigError(f"params.yaml: flow.pretrained is set but flow.demos.estimator is "
                          f"'{cfg.demos.estimator}'; the pretrained RAFT makes only the demo flows: set "
                          "flow.demos.estimator: raft or flow.pretrained: null")
    model = RAFTFlow.from_torchvision(cfg.pretrained, cfg.model.num_updates)
    with open(cfg.pretrained, "rb") as f:  # DVC does not track the file (dvc.yaml): its hash goes in the report
        digest = hashlib.file_digest(f, "sha256").hexdigest()
    return model, {"path": cfg.pretrained, "model": f"torchvision raft_{model.config.preset}",
                   "num_updates": cfg.model.num_updates, "sha256": digest}


def _fingerprint(cfg: FlowConfig, mix: TrainingMix) -> dict[str, Any]:
    """What else defines the training run besides cfg.train and the seed, so a changed one never resumes."""
    keys = {"model", "gamma", "crop", "max_shift", "pan_fraction", "paste_shift", "mix", "chairs"}
    flow = cfg.model_dump(mode="json", include=keys)
    return {"flow": flow, "offset": cfg.demos.offset, "data": mix.fingerprint()}


def train_raft(cfg: FlowConfig, seed: int, mix: TrainingMix, ckpt_dir: Path, live_dir: Path | None,
               device: str | torch.device = "auto") -> tuple[RAFTFlow, TrainResult]:
    """Train a fresh model with the shared loop (shapes-world pans during the first pan_fraction of the steps)."""
    torch.manual_seed(seed)  # the initial weights
    model = RAFTFlow(RAFTConfig.from_params(cfg.model))
    batch_fn = mix.batch_fn(cfg.train.batch_size, round(cfg.pan_fraction * cfg.train.steps))
    result = fit(model, batch_fn, flow_loss_fn(cfg.gamma), cfg.train, seed=seed, ckpt_dir=ckpt_dir,
                 live_dir=live_dir, desc="flow train", fingerprint=_fingerprint(cfg, mix), device=device)
    return (result.ema or result.model).eval(), result


def _num(x: float | None, scale: float = 1.0) -> float | None:
    return None if x is None else scale * x


def _markdown(m: dict[str, Any], offset: int) -> str:
    test, ranking = m["benchmarks"]["test"], m["ranking"]
    parts = [
        "# Flow\n\nEvery method on the same held-out pairs in one run. Benchmarks: `shapes` (the shapes world's "
        "own split), `chairs` (FlyingChairs-style textured affine pairs of generator seeds no training sample "
        "uses), `metaworld_k1` and `metaworld_k{k}` (the simulator's exact flow of held-out demo episodes, "
        "offsets 1 and the demos' k). EPE in px over non-occluded pixels, {pooling}; moving: |ground truth| > "
        "0.5 px; outliers: EPE > 1 px and > 5 % of |flow|; `zero` predicts no motion, the floor to clear. The val "
        "split chooses the kept training run and ranks the methods; the test split below is scored once. The thesis "
        "reports no flow-estimator figures (it uses RAFT as given), so its column is empty. Frames/s and "
        "training times: timings/flow.json.\n".replace("{k}", str(offset)).replace("{pooling}", POOLINGS[POOLING])]
    for bench, methods in test.items():
        rows = [[name, r["epe"], r["epe_moving"], r["epe_static"], _num(r["outliers"], 100), "—"]
                for name, r in methods.items()]
        share = next(iter(methods.values()))["moving_share"]
        parts.append(f"## Test: {bench} ({m['pairs']['test'][bench]} pairs, {_num(share, 100):.3g} % of valid "
                     "pixels moving)\n\n" + markdown_table(
                         ["method", "EPE (px)", "EPE moving", "EPE static", "outliers (%)", "thesis"], rows))
    rows = [[name, score, ranking["demos_scores"][name]] for name, score in ranking["scores"].items()]
    parts.append("## Ranking on the val split\n\nRelative score: mean over benchmarks of (EPE / EPE of zero + "
                 "moving EPE / moving EPE of zero) / 2; below 1 beats predicting no motion.\n\n"
                 + markdown_table(["method", "all benchmarks", f"metaworld_k{offset}"], rows)
                 + f"\n`langvideo flow --estimator auto`: **{ranking['auto']}**. Demo flows for LangToMo "
                 f"(best on exact MetaWorld flow at k = {offset}): **{ranking['demos']}**.\n")
    runs = m["raft_runs"]
    rows = [[r["seed"], r["steps"], r["val_score"], *(r["test_epe_moving"][b] for b in test),
             "kept" if r["kept"] else ""] for r in runs]
    spread = "; ".join(f"{b} {s['mean']:.4g} (min {s['min']:.4g}, max {s['max']:.4g})"
                       for b, s in m["raft_spread"].items())
    parts.append(f"## RAFT-style training runs\n\n{len(runs)} run(s), kept by val score. Moving-pixel test EPE "
                 f"over the runs: {spread}.\n\n"
                 + markdown_table(["seed", "steps", "val score", *(f"test {b} EPE moving" for b in test), ""], rows))
    beats = m["raft_beats"]
    won = [k for k, v in beats.items() if v]
    lost = [k for k, v in beats.items() if not v]
    parts.append(f"RAFT-style model (kept run) lower test EPE than zero and every classical method on: "
                 f"{', '.join(won) or 'none'}; not on: {', '.join(lost) or 'none'}. Demo flows: "
                 f"{m['demos']['episodes']} episodes, {m['demos']['rows']} frames, offset k = {offset}, "
                 f"{m['demos']['estimator']}{_weights_note(m['demos']['pretrained'])}.\n\n"
                 f"{_precision_line(m['precision'], m['demos']['estimator'])}\n\n"
                 "Figures: plots/flow/compare_<benchmark>_*.png (top: flow colours "
                 "on one scale; bottom: EPE maps, 0–3 px).\n")
    return "\n".join(parts)


def _weights_note(weights: dict[str, Any] | None) -> str:
    """Which weights made the demo flows when flow.pretrained is set (the trained model's otherwise)."""
    return "" if weights is None else f" with pretrained {weights['model']} ({weights['path']})"


def _precision_line(precision: dict[str, bool], demo_method: str) -> str:
    bf16 = ("the `raft_bf16` row is the kept model under bf16 autocast" if precision["eval_bf16"] else
            "no `raft_bf16` row: bf16 was off for this run (flow.eval_bf16; auto turns it on only where the "
            "device runs bf16 natively)")
    demos = f"demo flows by `{demo_method}`" + (", under bf16 autocast" if demo_method == "raft_bf16" else
                                                " in fp32" if demo_method == "raft" else " (no model, no precision)")
    return f"Precision: {bf16}; {demos}."


def _raft_beats(test: dict[str, dict[str, dict]]) -> dict[str, bool]:
    """Per benchmark and metric (EPE over all / moving pixels): RAFT below zero and every classical method."""
    out = {}
    for bench, methods in test.items():
        for key in ("epe", "epe_moving"):
            others = [r[key] for name, r in methods.items() if name in ("zero", *CLASSICAL) and r[key] is not None]
            mine = methods["raft"][key]
            out[f"{bench} {key}"] = mine is not None and all(mine < o for o in others)
    return out


def run_flow(cfg: FlowConfig, seed: int, world_dir: Path, demos_dir: Path, model_dir: Path, out_dir: Path,
             reports_dir: Path, ckpt_dir: Path, device: str | torch.device = "auto",
             deterministic: bool = True) -> dict[str, Any]:
    start = time.perf_counter()
    world_dir, demos_dir, model_dir, out_dir = map(Path, (world_dir, demos_dir, model_dir, out_dir))
    reports_dir, ckpt_dir = Path(reports_dir), Path(ckpt_dir)
    # validate every input and output before the long work starts
    for folder in (out_dir, model_dir):
        check_replaceable(folder, "flow")
    train = WorldPairs(world_dir, "train")
    _check_crop(cfg, RAFTConfig.from_params(cfg.model), train.size)
    pretrained, weights = _pretrained(cfg)
    episodes = read_episodes(demos_dir)
    smallest = min(min(e["height"], e["width"]) for e in episodes)
    if cfg.mix.metaworld > 0 and cfg.crop > smallest:
        raise ConfigError(f"params.yaml: flow.crop = {cfg.crop} exceeds the demos' {smallest} px frames, which "
                          "flow.mix.metaworld trains on; lower flow.crop or raise demos.resolution")
    benches = {split: build_benchmarks(cfg, world_dir, demos_dir, episodes, split) for split in SPLITS}
    demos = DemoPairs(demos_dir, episodes, cfg.demos.offset) if cfg.mix.metaworld > 0 else None
    mix = TrainingMix(cfg, train, demos)
    device = resolve_device(device)  # once: training, evaluation and the demo flows all run here
    set_deterministic(deterministic)

    fixed = {"zero": zero_flow, **{name: make_estimator(name) for name in CLASSICAL}}
    results, flows, fps = {}, {}, {}
    for split in SPLITS:
        results[split], flows[split], fps = score_all(fixed, benches[split], f"flow {split} baselines")
    runs = []
    for r in range(cfg.runs):  # every run scored on val (selection) and test (the spread over seeds)
        model, result = train_raft(cfg, seed + r, mix, ckpt_dir / f"run{r}",
                                   reports_dir / "train" / "flow" if r == 0 else None, device)
        raft = {"raft": make_estimator("raft", model, RAFT_EVAL_BATCH, device=device)}
        scored = {split: score_all(raft, benches[split], f"flow {split} run {r}") for split in SPLITS}
        val = {bench: {**results["val"][bench], **scored["val"][0][bench]} for bench in benches["val"]}
        runs.append({"model": model, "result": result, "scores": {k: v[0] for k, v in scored.items()},
                     "flows": {k: v[1] for k, v in scored.items()}, "fps": scored["test"][2],
                     "val_score": relative_score(val, "raft", list(val))})
    kept = min(range(len(runs)), key=lambda i: runs[i]["val_score"])
    model = runs[kept]["model"]
    # bf16 where the device runs it natively (auto): reports are byte-identical per CPU kind (docs/design.md §2)
    eval_bf16, demos_bf16 = resolve_bf16(cfg.eval_bf16, device), resolve_bf16(cfg.demos.bf16, device)
    estimators = {"raft": make_estimator("raft", model, RAFT_EVAL_BATCH, device=device)}
    if eval_bf16 or demos_bf16:
        estimators["raft_bf16"] = make_estimator("raft", model, RAFT_EVAL_BATCH, bf16=True, device=device)
    for split in SPLITS:  # the kept run's own scores, and (eval_bf16) the same weights under bf16 autocast
        res, fl, raft_fps = score_all({"raft_bf16": estimators["raft_bf16"]} if eval_bf16 else {}, benches[split],
                                      f"flow {split} bf16")
        kept_res, kept_flows = runs[kept]["scores"][split], runs[kept]["flows"][split]
        for bench in results[split]:
            results[split][bench] = {"raft": kept_res[bench]["raft"], **res.get(bench, {}), **results[split][bench]}
            flows[split][bench] = {"raft": kept_flows[bench]["raft"], **fl.get(bench, {}), **flows[split][bench]}
        fps = {**runs[kept]["fps"], **raft_fps, **fps}

    candidates = ["raft", *CLASSICAL]  # what `auto` may pick: every estimator of a video, not the zero floor
    benchmarks, demo_bench = list(benches["val"]), f"metaworld_k{cfg.demos.offset}"
    shown_rows = [*candidates, *(["raft_bf16"] if eval_bf16 else []), "zero"]
    scores = dict(rank(results["val"], shown_rows, benchmarks))
    demo_scores = dict(rank(results["val"], shown_rows, [demo_bench]))
    ranking = {"auto": min(candidates, key=scores.__getitem__), "demos": min(candidates, key=demo_scores.__getitem__),
               "scores": scores, "demos_scores": demo_scores, "split": "val"}
    with atomic_dir(model_dir, "flow") as partial:
        model.save_pretrained(partial)
        write_json(partial / RANKING_NAME, ranking)
    for bench, held_out in benches["test"].items():
        shown = {k: v for k, v in flows["test"][bench].items() if k not in ("raft_bf16", "zero")}
        write_comparisons(reports_dir / "plots" / "flow", bench, held_out, shown)

    choice = cfg.demos.estimator
    method = ranking["demos"] if choice == "auto" else choice
    demo_estimator = None if method == "exact" else (
        estimators["raft_bf16" if demos_bf16 else "raft"] if method == "raft" else make_estimator(method))
    if pretrained is not None:  # flow.pretrained: torchvision's RAFT makes the demo flows, not the trained model
        demo_estimator = make_estimator("raft", pretrained, RAFT_EVAL_BATCH, bf16=demos_bf16, device=device)
    # LangToMo's targets: the training and pretrain videos, the val split its choices read (demos.val_seeds) and
    # the test split that scores System 2's EPE once
    flowed = [e for e in episodes if e["split"] in ("train", "pretrain", "val", "test")]
    demo_flows = run_demo_flows(flowed, demos_dir, out_dir, cfg.demos.offset, demo_estimator)
    shown_method = "raft_bf16" if method == "raft" and demos_bf16 else method
    test_benches = list(benches["test"])
    raft_runs = [{"seed": seed + i, "steps": r["result"].steps, "val_score": r["val_score"], "kept": i == kept,
                  "test_epe": {b: r["scores"]["test"][b]["raft"]["epe"] for b in test_benches},
                  "test_epe_moving": {b: r["scores"]["test"][b]["raft"]["epe_moving"] for b in test_benches}}
                 for i, r in enumerate(runs)]
    spread = {b: {"mean": float(np.mean(v)), "min": min(v), "max": max(v)}
              for b in test_benches for v in [[r["test_epe_moving"][b] or 0.0 for r in raft_runs]]}
    metrics = {"benchmarks": results, "pairs": {s: {b: len(p) for b, p in benches[s].items()} for s in SPLITS},
               "resolution": list(train.size), "ranking": ranking, "raft_runs": raft_runs, "raft_spread": spread,
               "raft_beats": _raft_beats(results["test"]),
               "demos": {**demo_flows, "estimator": shown_method, "chosen_by": choice, "pretrained": weights},
               "precision": {"eval_bf16": eval_bf16, "demos_bf16": demos_bf16}}
    timings = {"precision": precision_info(device, train=cfg.train.bf16, eval=cfg.eval_bf16, demos=cfg.demos.bf16),
               "seconds": round(time.perf_counter() - start, 2), "fps": fps,
               "train_seconds": [r["result"].seconds for r in runs],
               "train_resumed_from": [r["result"].resumed_from for r in runs]}
    write_report(reports_dir, "flow", metrics, _markdown(metrics, cfg.demos.offset), timings)
    won = sum(metrics["raft_beats"].values())
    print(f"flow: kept run seed {seed + kept}; auto = {ranking['auto']}, demos = {ranking['demos']} (val); RAFT best "
          f"on {won}/{len(metrics['raft_beats'])} test benchmark metrics; {demo_flows['rows']} demo frames "
          f"({shown_method}) -> {out_dir}")
    return metrics
