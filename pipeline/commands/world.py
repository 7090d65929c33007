"""`langvideo world`: stage `world`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.commands import ParamsOpt, ReportsOpt, clean_errors, stage_app


@clean_errors
def command(
    params: ParamsOpt = Path("params.yaml"),
    out: Annotated[Path, typer.Option(help="output folder")] = Path("data/world"),
    reports: ReportsOpt = Path("reports"),
) -> None:
    """Stage `world`: generate the shapes world (frames, boxes, exact flow, captions, QA)."""
    from pipeline.config import load_params
    from pipeline.data.world import run_world
    from pipeline.data.world_params import WorldParams

    p = load_params(params, WorldParams)
    run_world(p.world, p.seed, out, reports)


app = stage_app(command)
