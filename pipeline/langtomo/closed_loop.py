"""System 2 rolled on its own forecasts over demo episodes, as an episode runs it (§6.2.2: the first call from
noise, each later call given the last forecast, reversed, as the previous motion): the closed-loop EPE of
reports/langtomo.json and the forecasts ŷ that LTM-S's System 1 is fitted on (eq 6.3,
langtomo.system1.flow_source: forecast)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.flow.exact import EpisodeGeometry
from pipeline.flow.metrics import moving, pair_epe, pair_mean
from pipeline.langtomo.data import DemoVideos
from pipeline.langtomo.modeling_policy import flow_tensor, frame_tensor
from pipeline.langtomo.modeling_system2 import System2
from pipeline.langtomo.report import GUESSES


def chain_generator(seed: int, episode: int, start: int) -> torch.Generator:
    """One generator per rolled chain, so a chain's noise does not depend on what else shares its batch."""
    return torch.Generator().manual_seed(int(np.random.SeedSequence([seed, episode, start]).generate_state(1)[0]))


def roll(model: System2, videos: DemoVideos, period: int, seed: int, starts: Sequence[int] = (0,),
         batch_size: int = 64) -> dict[tuple[int, int], np.ndarray]:
    """{(episode, frame i): ŷ_{i,i+k} (H, W, 2) float32 px} for the chains of every episode and start r: calls at
    frames r, r + period, … that have a forward flow row, the first with prev_px None, each later one with the
    last forecast reversed (as policies.System2Flow). Chains at the same call index share batches."""
    chains = [(e, r) for e in range(len(videos)) for r in starts if r < len(videos.flow[e])]
    gens = {c: chain_generator(seed, *c) for c in chains}
    last: dict[tuple[int, int], np.ndarray] = {}
    out: dict[tuple[int, int], np.ndarray] = {}
    call = 0
    while True:
        due = [(e, r) for e, r in chains if r + call * period < len(videos.flow[e])]
        if not due:
            return out
        for lo in range(0, len(due), batch_size):
            part = due[lo:lo + batch_size]
            frames = [r + call * period for _, r in part]
            images = torch.stack([frame_tensor(videos.rgb[e][i]) for (e, _), i in zip(part, frames, strict=True)])
            prev = None if call == 0 else -torch.stack([flow_tensor(last[c]) for c in part])
            text = torch.from_numpy(videos.text[[e for e, _ in part]])
            flow = model.predict(images, prev, text, [gens[c] for c in part]).permute(0, 2, 3, 1).numpy()
            for c, i, f in zip(part, frames, flow, strict=True):
                last[c] = out[(c[0], i)] = f.astype(np.float32)
        call += 1


def with_forecasts(videos: DemoVideos, forecasts: dict[tuple[int, int], np.ndarray]) -> DemoVideos:
    """The same demos with each forward flow row x_i → x_{i+k} replaced by System 2's forecast for frame i (the
    previous-motion rows kept): what System 1 is fitted on with flow_source forecast."""
    flows = []
    for e, f in enumerate(videos.flow):
        g = f.copy()
        for i in range(len(f)):
            g[i, 0] = forecasts[(e, i)]
        flows.append(g)
    return dataclasses.replace(videos, flow=flows)


Truth = Callable[[int, int, int], tuple[np.ndarray, np.ndarray]]  # (episode, i, j) -> flow x_i → x_j, valid mask


def exact_truth(videos: DemoVideos, demos_dir: Path) -> Truth:
    """The simulator's exact flow of the demo episodes (pipeline/flow/exact.py), one episode's geometry cached."""
    cache: dict[int, EpisodeGeometry] = {}

    def truth(e: int, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
        if e not in cache:
            cache.clear()
            cache[e] = EpisodeGeometry.load(Path(demos_dir) / "episodes" / videos.episodes[e]["episode_id"])
        return cache[e].flow(i, j)

    return truth


def closed_loop_epe(model: System2, videos: DemoVideos, period: int, seed: int, truth: Truth) -> dict[str, Any]:
    """System 2 rolled from each episode's start frame (one chain an episode), scored at every call against the
    true flow x_i → x_{i+k} (`truth`: exact_truth, the simulator's) on its valid (non-occluded) and its moving
    pixels (|flow| > 0.5 px), beside zero motion and the last observed motion (the reversed demo flow
    x_i → x_{i−k}; zero at the first call, as policies.LastFlow). `by_call[c]` averages call c over episodes;
    `magnitude_ratio` is the mean |forecast| over the mean |true flow| on moving pixels; `per_call_moving` keeps
    each call's moving-pixel EPE, with its episode id and call index, for the claim's outcome table."""
    forecasts = roll(model, videos, period, seed)
    rows: list[dict[str, Any]] = []
    for e in range(len(videos)):
        for c, i in enumerate(range(0, len(videos.flow[e]), period)):
            exact, valid = truth(e, i, i + videos.k)
            mov = moving(exact) & valid
            last = -videos.flow[e][i, 1].astype(np.float32) if i >= videos.k else np.zeros_like(exact)
            row: dict[str, Any] = {"episode": videos.episodes[e]["episode_id"], "call": c, "valid": {},
                                   "moving": {}}
            for key, guess in zip(GUESSES, (forecasts[(e, i)], np.zeros_like(exact), last), strict=True):
                epe = pair_epe(guess, exact, valid)
                row["valid"][key], row["moving"][key] = float(epe["epe"][0]), float(epe["epe_moving"][0])
            if mov.any():
                row["magnitude"] = (float(np.linalg.norm(forecasts[(e, i)], axis=-1)[mov].mean()),
                                    float(np.linalg.norm(exact, axis=-1)[mov].mean()))
            rows.append(row)
    return summarise(rows)


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """rows: one per (episode, call) with `episode` (its id), `call`, `valid` / `moving` EPE of each guess and,
    where pixels moved, `magnitude` (mean |forecast|, mean |truth|) -> overall and per-call means (pair_mean), and
    `per_call_moving`: [{episode, call, <guess>: moving-pixel EPE}] of the calls with moving pixels."""
    mags = [r["magnitude"] for r in rows if "magnitude" in r]

    def block(part: list[dict[str, Any]]) -> dict[str, Any]:
        return {"valid": {k: pair_mean([r["valid"][k] for r in part]) for k in GUESSES},
                "moving": {k: pair_mean([r["moving"][k] for r in part]) for k in GUESSES}, "calls": len(part)}

    calls = sorted({r["call"] for r in rows})
    return {**block(rows), "moving_calls": len(mags),
            "magnitude_ratio": float(np.mean([m[0] for m in mags]) / np.mean([m[1] for m in mags]))
            if mags and np.mean([m[1] for m in mags]) > 0 else None,
            "by_call": [block([r for r in rows if r["call"] == c]) for c in calls],
            # a call without moving pixels has no moving EPE for any guess: left out of every one alike
            "per_call_moving": [{"episode": r["episode"], "call": r["call"], **{k: r["moving"][k] for k in GUESSES}}
                                for r in rows if not any(np.isnan(r["moving"][k]) for k in GUESSES)]}
