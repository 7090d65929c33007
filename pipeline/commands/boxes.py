"""`langvideo boxes`: stage `boxes`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.commands import ParamsOpt, ReportsOpt, clean_errors, stage_app


@clean_errors
def command(
    params: ParamsOpt = Path("params.yaml"),
    world_dir: Annotated[Path, typer.Option("--world", help="LocVLM's shapes-world folder (stage locvlm_world)")] \
        = Path("data/locvlm_world"),
    demos_dir: Annotated[Path, typer.Option("--demos", help="demos folder (stage demos)")] = Path("data/demos"),
    out: Annotated[Path, typer.Option(help="output folder")] = Path("data/boxes"),
    reports: ReportsOpt = Path("reports"),
) -> None:
    """Stage `boxes`: pseudo-boxes, absent categories and static objects of the fixture videos."""
    from pipeline.boxes.params import BoxesParams
    from pipeline.boxes.stage import run_boxes
    from pipeline.config import load_params

    p = load_params(params, BoxesParams)
    run_boxes(p.boxes, world_dir, demos_dir, out, reports)


app = stage_app(command)
