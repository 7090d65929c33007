"""Stage `locvlm_world`: LocVLM's own shapes world, stage world's generator at `locvlm.world_videos` videos.
Splits go by video seed and video i depends on (seed, i) alone, so a larger world holds every video of data/world
in the same split: the itp tower, trained on data/world's training videos, never saw its val or test frames."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from pipeline.data.world import run_world
from pipeline.data.world_params import WorldConfig
from pipeline.report.tables import write_report

STAGE = "locvlm_world"


def run_locvlm_world(world: WorldConfig, world_videos: int | None, seed: int, out_dir: Path,
                     reports_dir: Path) -> dict[str, Any]:
    """out_dir as stage world writes data/world, at `world_videos` videos (None: world.num_videos), and
    reports/locvlm_world.{json,md} (stage world's report under this stage's name)."""
    start = time.perf_counter()
    base = world.num_videos
    world = world.model_copy(update={"num_videos": world_videos or base})
    with tempfile.TemporaryDirectory() as parts:
        metrics = run_world(world, seed, out_dir, Path(parts))
        body = (Path(parts) / "world.md").read_text().split("\n", 1)[1]  # stage world's tables, under our title
    same = ("locvlm.world_videos null: the same videos as data/world" if world_videos is None else
            f"locvlm.world_videos = {world_videos}: its first {min(base, world_videos)} are data/world's")
    md = f"# LocVLM's shapes world: {world.num_videos} videos ({same})\n{body}"
    write_report(reports_dir, STAGE, {**metrics, "world_videos": world_videos}, md,
                 timings={"seconds": round(time.perf_counter() - start, 2)})
    return metrics
