"""`langvideo demos`: stage `demos`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.commands import ParamsOpt, ReportsOpt, clean_errors, stage_app


@clean_errors
def command(
    params: ParamsOpt = Path("params.yaml"),
    out: Annotated[Path, typer.Option(help="output folder")] = Path("data/demos"),
    reports: ReportsOpt = Path("reports"),
) -> None:
    """Stage `demos`: render MetaWorld expert rollouts with depth, segmentation and actions."""
    from pipeline.config import load_params
    from pipeline.data.demos import run_demos
    from pipeline.data.demos_params import DemosParams

    p = load_params(params, DemosParams)
    run_demos(p.demos, out, reports)


app = stage_app(command)
