"""`langvideo locvlm_world`: stage `locvlm_world`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.commands import ParamsOpt, ReportsOpt, clean_errors, stage_app


@clean_errors
def command(
    params: ParamsOpt = Path("params.yaml"),
    out: Annotated[Path, typer.Option(help="output folder")] = Path("data/locvlm_world"),
    reports: ReportsOpt = Path("reports"),
) -> None:
    """Stage `locvlm_world`: LocVLM's own shapes world (stage world's generator at locvlm.world_videos videos)."""
    from pipeline.config import load_params
    from pipeline.data.locvlm_world import run_locvlm_world
    from pipeline.locvlm.params import LocVLMWorldParams

    p = load_params(params, LocVLMWorldParams)
    run_locvlm_world(p.world, p.locvlm.world_videos, p.seed, out, reports)


app = stage_app(command)
