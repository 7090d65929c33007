"""`langvideo itp`: stage `itp`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.commands import ParamsOpt, ReportsOpt, clean_errors, stage_app


@clean_errors
def command(
    params: ParamsOpt = Path("params.yaml"),
    world_dir: Annotated[Path, typer.Option("--world", help="shapes-world folder")] = Path("data/world"),
    model: Annotated[Path, typer.Option(help="image tower folder")] = Path("models/itp"),
    reports: ReportsOpt = Path("reports"),
    ckpt: Annotated[Path, typer.Option(help="training checkpoints")] = Path("models/.checkpoints/itp"),
) -> None:
    """Stage `itp`: the language-aligned image tower (LiT-style against the locked text tower, or CLIP loaded)."""
    from pipeline.config import load_params
    from pipeline.itp.params import ITPParams
    from pipeline.itp.stage import run_itp

    p = load_params(params, ITPParams)
    run_itp(p.itp, p.seed, world_dir, model, reports, ckpt, device=p.device, deterministic=p.deterministic)


app = stage_app(command)
