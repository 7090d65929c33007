"""Stage `langtomo`: System 2 pre-trained on action-free videos of other tasks and fine-tuned on the evaluation
tasks' videos (§6.3), its held-out EPE against zero and last motion, and the pixel policies fitted on labelled
demos: LTM-S's System 1 and BC-Scratch. Closed-loop success is stage eval_metaworld's."""

from __future__ import annotations

import copy
import hashlib
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from pipeline.data.demos_params import DemosConfig
from pipeline.flow.exact import EpisodeGeometry
from pipeline.flow.metrics import FlowScore
from pipeline.io import atomic_dir, check_replaceable
from pipeline.langtomo.closed_loop import closed_loop_epe, exact_truth, roll, with_forecasts
from pipeline.langtomo.data import (
    DemoVideos,
    action_error,
    action_samples,
    chunk_samples,
    motion_samples,
    policy_batch_fn,
    system2_batch_fn,
)
from pipeline.langtomo.modeling_policy import ActionRegressor, flow_tensor, frame_tensor
from pipeline.langtomo.modeling_system2 import System2
from pipeline.langtomo.params import LangToMoConfig, PolicyTrainConfig, System2Config
from pipeline.langtomo.report import GUESSES, POOLING, langtomo_markdown
from pipeline.report import write_report
from pipeline.report.claims import claim_from_outcomes
from pipeline.report.outcomes import (
    CONTROL,
    NO_SEED,
    TREATMENT,
    concat_outcomes,
    outcome_rows,
    outcomes_path,
    write_outcomes,
)
from pipeline.text import load_encoder
from pipeline.train import fit
from pipeline.train.device import resolve_device, set_deterministic


def system2_config(cfg: System2Config, prediction: str, text_dim: int) -> dict[str, Any]:
    return {"unet": cfg.unet.model_dump(mode="json"), "text_dim": text_dim, "prediction": prediction,
            "train_timesteps": cfg.train_timesteps, "ddim_steps": cfg.ddim_steps, "flow_norm": cfg.flow_norm,
            "clip": cfg.clip, "residual": cfg.residual, "first_prev": cfg.first_prev, "loss": cfg.loss,
            "image_conditioning": cfg.image_conditioning,
            "image_patch": cfg.image_patch,
            "use_image": cfg.use_image, "use_language": cfg.use_language, "use_prev_flow": cfg.use_prev_flow}


def system2_candidates(cfg: System2Config) -> list[tuple[str, str, System2Config]]:
    """(name, prediction target, config) of every System 2 the stage trains: system2.prediction first, then
    extra_targets, each followed by its twin with `residual` flipped when system2.other_residual."""
    out = []
    for target in [cfg.prediction] + [t for t in cfg.extra_targets if t != cfg.prediction]:
        out.append((target, target, cfg))
        if cfg.other_residual:
            twin = cfg.model_copy(update={"residual": not cfg.residual})
            out.append((f"{target}_{'residual' if twin.residual else 'whole'}", target, twin))
    return out


def train_system2(cfg: System2Config, prediction: str, pretrain: DemoVideos | None, finetune: DemoVideos,
                  text_dim: int, seed: int, ckpt_dir: Path, live_dir: Path, device: str, name: str | None = None
                  ) -> tuple[System2, System2 | None, dict]:
    """Pre-training (when pretrain videos exist) then fine-tuning (unless cfg.pretrain_only), the shared loop.
    Returns (the model, the model as pre-training left it when fine-tuning followed — the zero-shot row —, the
    losses). `name` (default: the prediction target) names its checkpoints and training curves."""
    name = name or prediction
    torch.manual_seed(seed)
    model = System2(system2_config(cfg, prediction, text_dim))
    losses: dict[str, Any] = {}
    pretrained = None
    phases = [("pretrain", pretrain, cfg.pretrain)] if pretrain is not None and cfg.use_pretrain else []
    if not cfg.pretrain_only:
        phases.append(("finetune", finetune, cfg.finetune))
    for phase, videos, train in phases:
        samples = motion_samples(videos, cfg)
        result = fit(model, system2_batch_fn(videos, samples, model, cfg, train.batch_size),
                     lambda m, b: {"loss": m.loss(b)}, train, seed=seed, ckpt_dir=ckpt_dir / f"{name}_{phase}",
                     live_dir=live_dir / f"system2_{name}_{phase}", desc=f"system2 {name} {phase}",
                     fingerprint={"phase": phase, "system2": cfg.model_dump(mode="json"), "pairs": len(samples),
                                  "after": list(losses)}, device=device)
        losses[phase] = {"first_loss": result.losses[0], "last_loss": result.losses[-1], "pairs": len(samples),
                         "seconds": round(result.seconds, 1)}  # moved to the timings by run_langtomo
        if phase == "pretrain" and len(phases) == 2:
            pretrained = copy.deepcopy(model).cpu()
    return model.cpu(), pretrained, losses


def flow_epe(model: System2, videos: DemoVideos, count: int, seed: int, demos_dir: Path) -> dict[str, Any]:
    """End-point error (px, at the frames' resolution) on `count` evenly spaced held-out moving pairs of System 2's
    forecast (previous flow given, as in a rolled-out episode), of zero motion and of the last motion (the
    reversed x_i → x_{i−k} flow). Three readings, each the mean over pairs of the pair's mean (POOLING): every
    pixel against the demos' flow (`predicted`, `zero_flow`, `last_flow`), and against the simulator's exact flow
    its valid (non-occluded) pixels and its moving ones (|flow| > 0.5 px: pipeline/flow/metrics.py's FlowScore);
    `per_pair_moving`
    keeps each pair's moving-pixel EPE for the paired interval of the claim."""
    pairs = [(e, i) for e, flow in enumerate(videos.flow) for i in range(videos.k, len(flow))
             if np.abs(flow[i, 0].astype(np.float32)).max() > 0]
    pairs = [pairs[int(j)] for j in np.round(np.linspace(0, len(pairs) - 1, min(count, len(pairs))))]
    g = torch.Generator().manual_seed(seed)
    every: dict[str, list[float]] = {key: [] for key in GUESSES}
    scores = {key: FlowScore() for key in GUESSES}
    geometry: dict[int, EpisodeGeometry] = {}
    for e, i in pairs:
        image = frame_tensor(videos.rgb[e][i])[None]
        truth, prev = flow_tensor(videos.flow[e][i, 0])[None], flow_tensor(videos.flow[e][i, 1])[None]
        pred = model.predict(image, prev, torch.from_numpy(videos.text[e])[None], g)
        if e not in geometry:
            geometry = {e: EpisodeGeometry.load(Path(demos_dir) / "episodes" / videos.episodes[e]["episode_id"])}
        exact, valid = geometry[e].flow(i, i + videos.k)
        for key, guess in zip(GUESSES, (pred, torch.zeros_like(truth), -prev), strict=True):
            # the demos' flow is the training target as stored, with no valid mask: every pixel, in torch
            every[key].append(float((guess - truth).norm(dim=1).mean()))
            scores[key].add(guess[0].permute(1, 2, 0).numpy(), exact, valid)
    pooled = {k: s.result(POOLING) for k, s in scores.items()}
    moving_epe = {k: s.pairs["epe_moving"] for k, s in scores.items()}
    return {**{k: float(np.mean(v)) for k, v in every.items()}, "pairs": len(pairs),
            "valid": {k: p["epe"] for k, p in pooled.items()},
            "moving": {k: p["epe_moving"] for k, p in pooled.items()},
            "moving_pairs": int(np.sum(~np.isnan(moving_epe["predicted"]))),
            "per_pair_moving": {k: [round(x, 5) for x in v if not np.isnan(x)] for k, v in moving_epe.items()}}


CLAIM = "system2_vs_last_flow"
TRIVIALS = ("zero_flow", "last_flow")  # System 2's trivial predictors: no motion, the last observed motion


def system2_outcomes(loop: dict[str, Any], seed: int) -> pd.DataFrame:
    """The claim's outcome table from one closed loop (closed_loop_epe): item "<episode_id>/<call index>", cluster
    the episode (its calls are not independent), value the call's EPE averaged over its moving pixels; arms System
    2's forecast (`seed`: its training seed), the last observed motion (control) and both trivial predictors. Calls
    without moving pixels have no moving EPE and are left out of every arm alike (closed_loop.summarise)."""
    calls = loop["per_call_moving"]
    items = [f"{c['episode']}/{c['call']}" for c in calls]
    episodes = [str(c["episode"]) for c in calls]
    arms = [(TREATMENT, "predicted", seed), (CONTROL, "last_flow", NO_SEED), *((t, t, NO_SEED) for t in TRIVIALS)]
    return concat_outcomes(outcome_rows(CLAIM, arm, items, [c[guess] for c in calls], seed=s, clusters=episodes)
                           for arm, guess, s in arms)


def system2_claim(outcomes: pd.DataFrame) -> dict[str, Any]:
    """System 2's closed-loop forecast (rolled on its own forecasts from each held-out episode's start) against
    the last observed motion on the moving pixels of the same calls, paired by call, bootstrapped over episodes;
    zero and last motion are the trivial predictors."""
    return claim_from_outcomes(
        outcomes, CLAIM, "§6.2 (ours: the thesis reports no EPE)", "System 2's forecast of the next k-step motion, "
        "rolled on its own forecasts as in an episode, is closer to the true motion than the last observed motion, "
        "on moving pixels", "EPE px, moving pixels", better="lower", interval_over="episodes",
        interval_seeds="independent",  # the last motion has no trained model: no seed to draw jointly
        split="test: System 2 rolled over the held-out (test) demo episodes, every call with moving pixels",
        note="" if len(outcomes) else "no call had moving pixels")


def choose_target(loops: dict[str, dict[str, Any]], cfg: System2Config) -> str:
    """The policies' System 2 (a system2_candidates name): with system2.choose_on_val the one with the lowest
    closed-loop val EPE on moving pixels (ties: the first trained, system2.prediction first), else
    system2.prediction."""
    scores = {t: by_split["val"]["moving"]["predicted"] for t, by_split in loops.items()
              if by_split["val"]["moving"]["predicted"] is not None}
    if not cfg.choose_on_val or not scores:
        return cfg.prediction
    return min(scores, key=scores.__getitem__)


def flow_digest(videos: DemoVideos) -> str:
    """The forward flows a System 1 is fitted on (forecasts change with System 2): part of its checkpoint's run."""
    h = hashlib.sha1()
    for f in videos.flow:
        h.update(np.ascontiguousarray(f[:, 0]).tobytes())
    return h.hexdigest()


def fitting_videos(videos: DemoVideos, system2: System2, source: str, period: int, seed: int) -> DemoVideos:
    """What LTM-S's System 1 is fitted on: the demos' flow (source "exact"), or System 2's forecasts for them
    (eq 6.3's ŷ), rolled from every start r < period so that each frame has the forecast an episode would."""
    if source == "exact":
        return videos
    return with_forecasts(videos, roll(system2, videos, period, seed, starts=range(period)))


def train_policy(kind: str, cfg: PolicyTrainConfig, videos: DemoVideos, sys1_steps: int, text_dim: int, seed: int,
                 ckpt_dir: Path, live_dir: Path, device: str) -> tuple[ActionRegressor, dict]:
    """LTM-S's System 1 (kind "ltm_s", 8 channels, no text), its multi-action decoder ("same_freq": all sys1_steps
    actions from [x_i, x_i, ŷ]) or BC-Scratch ("bc", 3 channels + instruction)."""
    torch.manual_seed(seed)
    size = int(videos.rgb[0].shape[1])
    flow_input = kind in ("ltm_s", "same_freq")
    model = ActionRegressor({"in_chans": 8 if flow_input else 3, "image_size": size,
                             "text_dim": 0 if flow_input else text_dim, **cfg.vit.model_dump(),
                             "actions": sys1_steps if kind == "same_freq" else 1})
    samples = chunk_samples(videos, sys1_steps) if kind == "same_freq" else \
        action_samples(videos, sys1_steps if kind == "ltm_s" else 1)

    def loss_fn(m: ActionRegressor, b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {"loss": torch.nn.functional.mse_loss(m(b["x"], b["text"]), b["action"])}

    result = fit(model, policy_batch_fn(videos, samples, kind, cfg, sys1_steps), loss_fn, cfg.train, seed=seed,
                 ckpt_dir=ckpt_dir / kind, live_dir=live_dir / kind, desc=kind,
                 fingerprint={"kind": kind, "policy": cfg.model_dump(mode="json"), "samples": len(samples),
                              "episodes": [e["episode_id"] for e in videos.episodes],
                              "flow": flow_digest(videos) if flow_input else None}, device=device)
    return model.cpu().eval(), {"first_loss": result.losses[0], "last_loss": result.losses[-1],
                                "samples": len(samples), "demos": len(videos), "seconds": round(result.seconds, 1)}


def run_langtomo(cfg: LangToMoConfig, demos: DemosConfig, seed: int, demos_dir: Path, flow_dir: Path,
                 model_dir: Path, reports_dir: Path, ckpt_dir: Path, *, device: str = "auto",
                 deterministic: bool = True) -> dict[str, Any]:
    """Stage entry point: models/langtomo/{system2, system2_pretrain, system2_<extra target>, system1,
    system1_fit_<other source>, bc_scratch, system1_n<N>, bc_scratch_n<N>}."""
    start = time.perf_counter()
    set_deterministic(deterministic)
    check_replaceable(model_dir, "langtomo")
    dev = str(resolve_device(device))
    encoder = load_encoder(cfg.text)
    tasks = list(demos.tasks)
    pretrain = DemoVideos.load(demos_dir, flow_dir, ("pretrain",), encoder.encode) if demos.pretrain.tasks else None
    videos = DemoVideos.load(demos_dir, flow_dir, ("train",), encoder.encode, tasks=tasks)
    held = DemoVideos.load(demos_dir, flow_dir, ("test",), encoder.encode, tasks=tasks)
    val = DemoVideos.load(demos_dir, flow_dir, ("val",), encoder.encode, tasks=tasks)
    period = cfg.period(videos.k)  # eq 6.3: System 2 every k control steps unless sys1_steps says otherwise
    p1 = cfg.system1
    labelled = DemoVideos.load(demos_dir, flow_dir, ("train",), encoder.encode, tasks=tasks, cameras=p1.cameras,
                               per_task=p1.demos_per_task)
    bc_demos = DemoVideos.load(demos_dir, flow_dir, ("train",), encoder.encode, tasks=tasks,
                               cameras=cfg.bc.cameras, per_task=cfg.bc.demos_per_task)
    live = reports_dir / "train" / "langtomo"
    training: dict[str, Any] = {}
    epe: dict[str, Any] = {}
    models: dict[str, Any] = {}
    targets = []
    for name, prediction, s2 in system2_candidates(cfg.system2):
        model, pretrained, training[f"system2_{name}"] = train_system2(
            s2, prediction, pretrain, videos, int(encoder.dim), seed, ckpt_dir, live, dev, name=name)
        epe[name] = flow_epe(model, held, cfg.system2.eval_pairs, seed, demos_dir)
        models[name] = model
        targets.append(name)
        if name == cfg.system2.prediction and pretrained is not None:
            epe["pretrain_only"] = flow_epe(pretrained, held, cfg.system2.eval_pairs, seed, demos_dir)
            models["pretrain_only"] = pretrained
    # §6.2.2's loop on held-out demos for every target: val chooses (system2.choose_on_val), test reports
    loops = {t: {split: closed_loop_epe(models[t], v, period, seed, exact_truth(v, demos_dir))
                 for split, v in (("val", val), ("test", held))} for t in targets}
    default = choose_target(loops, cfg.system2)  # drives the policies; the others are trained for their EPE
    loop = loops[default]
    dim = int(encoder.dim)
    fitted = fitting_videos(labelled, models[default], p1.flow_source, period, seed)
    models["system1"], training["system1"] = train_policy("ltm_s", p1, fitted, period, dim, seed, ckpt_dir, live, dev)
    other = "exact" if p1.flow_source == "forecast" else "forecast"
    if p1.also_fit_other:  # both System 1 fits on the same demos: row ltm_s_fit_<other>
        models[f"fit_{other}"], training[f"system1_fit_{other}"] = train_policy(
            "ltm_s", p1, fitting_videos(labelled, models[default], other, period, seed), period, dim, seed,
            ckpt_dir / f"fit_{other}", live / f"fit_{other}", dev)
    models["bc"], training["bc_scratch"] = train_policy("bc", cfg.bc, bc_demos, period, dim, seed, ckpt_dir, live, dev)
    if cfg.same_freq:  # Table 6.4 "Sys-1 & 2 same freq": the same demos and recipe as System 1
        models["same_freq"], training["system1_same_freq"] = train_policy(
            "same_freq", p1, fitted, period, dim, seed, ckpt_dir, live, dev)
    for n in cfg.demo_counts:  # the scarce-label sweep: the same recipes on the first n demos of each task
        few = DemoVideos.load(demos_dir, flow_dir, ("train",), encoder.encode, tasks=tasks,
                              cameras=cfg.sweep_cameras, per_task=n)
        for kind, name, pcfg, demos_n in (
                ("ltm_s", "system1", p1, fitting_videos(few, models[default], p1.flow_source, period, seed)),
                ("bc", "bc_scratch", cfg.bc, few)):
            models[f"{name}_n{n}"], training[f"{name}_n{n}"] = train_policy(
                kind, pcfg, demos_n, period, dim, seed, ckpt_dir / f"n{n}", live / f"n{n}", dev)
    # System 1 on the val demos fed their own flow and none (does it read its motion channel?), BC-Scratch beside
    val_error = {name: {"flow": action_error(models[key], val, "ltm_s", period),
                        "zero_flow": action_error(models[key], val, "ltm_s", period, zero_flow=True)}
                 for name, key in (("system1", "system1"), (f"system1_fit_{other}", f"fit_{other}")) if key in models}
    val_error["bc_scratch"] = {"frame": action_error(models["bc"], val, "bc", period)}
    with atomic_dir(model_dir, "langtomo") as tmp:
        models[default].save_pretrained(tmp / "system2")
        if "pretrain_only" in models:
            models["pretrain_only"].save_pretrained(tmp / "system2_pretrain")
        for target in targets:
            if target != default:
                models[target].save_pretrained(tmp / f"system2_{target}")
        models["system1"].save_pretrained(tmp / "system1")
        if p1.also_fit_other:
            models[f"fit_{other}"].save_pretrained(tmp / f"system1_fit_{other}")
        models["bc"].save_pretrained(tmp / "bc_scratch")
        if cfg.same_freq:
            models["same_freq"].save_pretrained(tmp / "system1_same_freq")
        for n in cfg.demo_counts:
            models[f"system1_n{n}"].save_pretrained(tmp / f"system1_n{n}")
            models[f"bc_scratch_n{n}"].save_pretrained(tmp / f"bc_scratch_n{n}")
    # wall times vary run to run: they go to reports/timings/, the metrics stay byte-identical
    train_seconds = {k: sum(p.pop("seconds") for p in v.values()) if k.startswith("system2") else v.pop("seconds")
                     for k, v in training.items()}
    for v in epe.values():
        v.pop("per_pair_moving")
    outcomes = system2_outcomes(loop["test"], seed)  # the closed loop's test calls
    for by_split in loops.values():
        for v in by_split.values():
            v.pop("per_call_moving", None)
    metrics = {
        "epe": {k: epe[default][k] for k in GUESSES},
        "epe_by_target": epe, "default_target": default,
        "default_residual": models[default].residual,
        "choose_on_val": cfg.system2.choose_on_val, "closed_loop_by_target": {
            t: {split: {key: v[key] for key in ("valid", "moving", "magnitude_ratio", "calls")}
                for split, v in by_split.items()} for t, by_split in loops.items()},
        "k": videos.k, "period": period, "closed_loop": loop,
        "system1_flow_source": p1.flow_source, "training": training, "val_action_mse": val_error,
        "data": {"pretrain_videos": len(pretrain) if pretrain else 0, "finetune_videos": len(videos),
                 "held_out_videos": len(held), "val_videos": len(val), "system1_demos": len(labelled),
                 "bc_demos": len(bc_demos),
                 "pretrain_tasks": list(demos.pretrain.tasks)},
    }
    metrics["claims"] = [system2_claim(outcomes)]
    seconds = time.perf_counter() - start
    write_outcomes(outcomes_path(reports_dir, "langtomo"), outcomes)
    write_report(reports_dir, "langtomo", metrics, langtomo_markdown(metrics, cfg),
                 timings={"seconds": round(seconds, 2), "train_seconds": train_seconds})
    e = loop["test"]["moving"]
    print(f"langtomo: closed-loop System 2 EPE {e['predicted']} px vs zero {e['zero_flow']}, last "
          f"{e['last_flow']} on the moving pixels of {loop['test']['moving_calls']} test calls; {seconds:.0f} s "
          f"-> {model_dir}")
    return metrics
