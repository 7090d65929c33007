"""`langvideo locvlm`: stage `locvlm`."""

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
    boxes_dir: Annotated[Path, typer.Option("--boxes", help="boxes folder (stage boxes)")] = Path("data/boxes"),
    tower: Annotated[Path, typer.Option(help="image tower folder (stage itp)")] = Path("models/itp"),
    model: Annotated[Path, typer.Option(help="output models folder")] = Path("models/locvlm"),
    ckpt: Annotated[Path, typer.Option(help="training checkpoints")] = Path("models/.checkpoints/locvlm"),
    reports: ReportsOpt = Path("reports"),
) -> None:
    """Stage `locvlm`: the baseline and LocVLM arms of a visual LLM, scored on held-out videos."""
    from pipeline.config import load_params
    from pipeline.locvlm.params import LocVLMParams
    from pipeline.locvlm.stage import run_locvlm

    p = load_params(params, LocVLMParams)
    run_locvlm(p.locvlm, p.seed, world_dir, boxes_dir, tower, model, reports, ckpt, device=p.device,
               deterministic=p.deterministic)


app = stage_app(command)
