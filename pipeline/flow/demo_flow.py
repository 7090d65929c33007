"""Flow of every demo episode for LangToMo: future and previous motion, both relative to x_i (§6.5.2)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from pipeline.errors import ArtifactError
from pipeline.flow.estimators import Estimator
from pipeline.flow.exact import EpisodeGeometry
from pipeline.io import atomic_dir, load_npy, read_table, save_npy, write_table

INDEX_NAME = "flow_index.parquet"


def episode_flow(rgb: np.ndarray, k: int, estimate: Estimator) -> np.ndarray:
    """(N, H, W, 3) frames -> (N−k, 2, H, W, 2) float16 for i = 0 … N−1−k.

    [:, 0] = forward flow x_i → x_{i+k}; [:, 1] = backward flow x_i → x_{i−k}: the previous motion expressed
    on the pixels of the current frame (§6.5.2), zeros where i < k.
    """
    n, h, w, _ = rgb.shape
    rows = max(n - k, 0)
    out = np.zeros((rows, 2, h, w, 2), np.float16)
    if rows == 0:
        return out
    i = np.arange(rows)
    out[:, 0] = estimate(rgb[i], rgb[i + k])
    if rows > k:
        out[k:, 1] = estimate(rgb[i[k:]], rgb[i[k:] - k])
    return out


def exact_episode_flow(geometry: EpisodeGeometry, k: int) -> np.ndarray:
    """The layout of episode_flow with the simulator's exact flow (occluded points keep where they went)."""
    n, h, w = geometry.depth.shape
    out = np.zeros((max(n - k, 0), 2, h, w, 2), np.float16)
    for i in range(len(out)):
        out[i, 0] = geometry.flow(i, i + k)[0]
        if i >= k:
            out[i, 1] = geometry.flow(i, i - k)[0]
    return out


def read_episodes(demos_dir: Path) -> list[dict[str, Any]]:
    """The demo episodes to flow; none at all is an error (the demos stage keeps only successful ones)."""
    path = Path(demos_dir) / "episodes.parquet"
    episodes = read_table(path, "episodes").to_pylist()
    if not episodes:
        raise ArtifactError(f"{path}: no episodes, so there is no demo flow to make; rerun the demos stage "
                            "with more demos.train_seeds or demos.keep_failed: true")
    return episodes


def run_demo_flows(episodes: list[dict[str, Any]], demos_dir: Path, out_dir: Path, k: int,
                   estimate: Estimator | None) -> dict[str, Any]:
    """Write out_dir/<episode_id>.npy for every episode and the index table out_dir/flow_index.parquet;
    estimate=None writes the exact flow (flow.demos.estimator: exact).

    The folder is built beside out_dir and swapped in when complete: no partial outputs, no stale files.
    """
    index: list[dict[str, Any]] = []
    with atomic_dir(out_dir, "flow") as partial:
        for ep in tqdm(episodes, desc=f"demo flow k={k}", unit="episode"):
            eid = ep["episode_id"]
            path = demos_dir / "episodes" / eid / "rgb.npy"
            rgb = load_npy(path, np.uint8, 4, mmap=False)
            if rgb.shape[1:3] != (ep["height"], ep["width"]):
                raise ArtifactError(f"{path}: frames {rgb.shape[1:3]} but episodes.parquet says "
                                    f"{(ep['height'], ep['width'])}; rerun the demos stage")
            if estimate is None:
                flow = exact_episode_flow(EpisodeGeometry.load(demos_dir / "episodes" / eid), k)
            else:
                flow = episode_flow(rgb, k, estimate)
            save_npy(partial / f"{eid}.npy", flow)
            index += [{"episode_id": eid, "frame": i, "offset": k, "file": f"{eid}.npy", "row": i,
                       "has_backward": i >= k} for i in range(len(flow))]
        write_table(partial / INDEX_NAME, index, "flow_index")
    return {"episodes": len(episodes), "rows": len(index), "offset": k}
