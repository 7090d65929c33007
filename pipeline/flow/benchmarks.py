"""Held-out flow benchmarks, scored for every method side by side in one run, and the ranking they give.

Benchmarks (docs/design.md §6 Flow), each with a val split (model selection, the ranking) and a test split
(scored once): `shapes` (the shapes world's own splits), `chairs` (FlyingChairs-style pairs of generator
seeds no training sample uses) and `metaworld_k{k}` (exact flow of held-out demo episodes, k = 1 and the
demos' offset).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from pipeline.errors import ArtifactError
from pipeline.flow.baselines import CLASSICAL
from pipeline.flow.chairs import chairs_pairs
from pipeline.flow.data import WorldPairs
from pipeline.flow.estimators import Estimator, make_estimator, zero_flow
from pipeline.flow.exact import EpisodeGeometry
from pipeline.flow.metrics import POOLINGS, FlowScore, Pooling
from pipeline.flow.pairs import FlowPairs
from pipeline.flow.params import FlowConfig
from pipeline.flow.sintel import read_sintel
from pipeline.io import load_npy, write_json
from pipeline.report import markdown_table

SPLITS = ("val", "test")


def evenly(n: int, count: int) -> np.ndarray:
    """All of range(n), or `count` of them evenly spaced (deterministic)."""
    if not count or count >= n:
        return np.arange(n)
    return np.linspace(0, n - 1, count).round().astype(int)


def metaworld_pairs(demos_dir: Path, episodes: list[dict[str, Any]], split: str, k: int, count: int) -> FlowPairs:
    """`count` pairs (x_i, x_{i+k}) with exact flow, evenly spaced over every pair of the split's episodes."""
    chosen = [e for e in episodes if e["split"] == split]
    index = [(e["episode_id"], i) for e in chosen for i in range(e["num_steps"] + 1 - k)]
    if not index:
        raise ArtifactError(f"{demos_dir / 'episodes.parquet'}: no {split} episode has {k + 1} frames for "
                            f"offset {k}; raise demos.{split}_seeds or lower flow.demos.offset")
    rows, cache = [], {}
    for j in evenly(len(index), count):
        eid, i = index[j]
        if eid not in cache:
            folder = demos_dir / "episodes" / eid
            cache[eid] = (load_npy(folder / "rgb.npy", np.uint8, 4), EpisodeGeometry.load(folder))
        rgb, geometry = cache[eid]
        rows.append((rgb[i], rgb[i + k], *geometry.flow(i, i + k)))
    return FlowPairs.stack(rows)


def build_benchmarks(cfg: FlowConfig, world_dir: Path, demos_dir: Path, episodes: list[dict[str, Any]],
                     split: str) -> dict[str, FlowPairs]:
    """Every benchmark's pairs of one split, `cfg.eval_pairs` each (0: all of shapes and metaworld)."""
    shapes = WorldPairs(world_dir, split)
    size = shapes.size[0]
    out = {"shapes": shapes.pairs(evenly(len(shapes), cfg.eval_pairs)),
           "chairs": chairs_pairs(split, cfg.eval_pairs or 64, size, cfg.chairs)}
    for k in sorted({1, cfg.demos.offset}):
        out[f"metaworld_k{k}"] = metaworld_pairs(demos_dir, episodes, split, k, cfg.eval_pairs)
    return out


POOLING: Pooling = "pixel_weighted"  # the flow stage's EPE: every valid pixel of a benchmark's pairs counts once


def score(estimate: Estimator, pairs: FlowPairs) -> tuple[dict[str, float | None], np.ndarray, float]:
    """Metrics (pooled POOLING), the predicted flows and the seconds the method took on these pairs."""
    start = time.perf_counter()
    flow = estimate(pairs.frames1, pairs.frames2)
    seconds = time.perf_counter() - start
    s = FlowScore()
    s.add(flow, pairs.flow, pairs.valid)
    return s.result(POOLING), flow, seconds


def score_all(estimators: dict[str, Estimator], benchmarks: dict[str, FlowPairs], desc: str
              ) -> tuple[dict[str, dict[str, dict]], dict[str, dict[str, np.ndarray]], dict[str, float]]:
    """results[benchmark][method], flows[benchmark][method] and frames/s of each method over all pairs."""
    results: dict[str, dict[str, dict]] = {b: {} for b in benchmarks}
    flows: dict[str, dict[str, np.ndarray]] = {b: {} for b in benchmarks}
    fps = {}
    for name, estimate in tqdm(estimators.items(), desc=desc, unit="method"):
        first = next(iter(benchmarks.values()))
        estimate(first.frames1[:1], first.frames2[:1])  # warm-up: first-call allocations do not count
        seconds, pairs = 0.0, 0
        for bench, held_out in benchmarks.items():
            results[bench][name], flows[bench][name], s = score(estimate, held_out)
            seconds, pairs = seconds + s, pairs + len(held_out)
        fps[name] = pairs / seconds if seconds > 0 else 0.0
    return results, flows, fps


def relative_score(results: dict[str, dict[str, dict]], method: str, benchmarks: list[str]) -> float:
    """Mean over `benchmarks` of (EPE / EPE of zero + moving EPE / moving EPE of zero) / 2: scale-free, so a
    benchmark with large motion does not outweigh one with small motion; 1.0 is no better than no motion."""
    terms = []
    for b in benchmarks:
        m, z = results[b][method], results[b]["zero"]
        for key in ("epe", "epe_moving"):
            if m[key] is not None and z[key]:
                terms.append(m[key] / z[key])
    return float(np.mean(terms)) if terms else float("inf")


def rank(results: dict[str, dict[str, dict]], candidates: list[str], benchmarks: list[str]) -> list[list]:
    """[[method, relative score], …] best first (ties: the earlier candidate)."""
    scored = [[m, relative_score(results, m, benchmarks)] for m in candidates]
    return sorted(scored, key=lambda r: r[1])


def run_sintel(root: Path, pass_name: str = "clean", max_pairs: int = 0, model_dir: Path | None = None,
               out_dir: Path | None = None, device: str = "auto") -> dict[str, dict]:
    """Score zero, every classical method and (when model_dir holds one) the RAFT-style model on an
    MPI-Sintel-style folder; print the table and, with out_dir, write out_dir/sintel.json."""
    pairs = read_sintel(root, pass_name, "training", max_pairs)
    estimators = {"zero": zero_flow, **{n: make_estimator(n) for n in CLASSICAL}}
    if model_dir is not None and (Path(model_dir) / "config.json").is_file():
        estimators["raft"] = make_estimator("raft", model_dir, device=device)
    results = score_all(estimators, {"sintel": pairs}, "sintel")[0]["sintel"]
    rows = [[n, r["epe"], r["epe_moving"], r["epe_static"], 100 * (r["outliers"] or 0)] for n, r in results.items()]
    print(f"MPI-Sintel {pass_name}, {len(pairs)} pairs of {root}, EPE {POOLINGS[POOLING]}:\n"
          + markdown_table(["method", "EPE (px)", "EPE moving", "EPE static", "outliers (%)"], rows))
    if out_dir is not None:
        write_json(Path(out_dir) / "sintel.json", {"root": str(root), "pass": pass_name, "pairs": len(pairs),
                                                   "methods": results})
    return results
