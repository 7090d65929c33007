"""`langvideo lss`: stage `lss`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.commands import ParamsOpt, ReportsOpt, clean_errors, stage_app


@clean_errors
def command(
    params: ParamsOpt = Path("params.yaml"),
    world_dir: Annotated[Path, typer.Option("--world", help="shapes-world folder")] = Path("data/world"),
    concepts: Annotated[Path, typer.Option(help="concept spaces folder")] = Path("data/concepts"),
    tower: Annotated[Path, typer.Option(help="image tower folder (stage itp)")] = Path("models/itp"),
    model: Annotated[Path, typer.Option(help="output: the LSS video encoder")] = Path("models/lss"),
    reports: ReportsOpt = Path("reports"),
    ckpt: Annotated[Path, typer.Option(help="training checkpoints")] = Path("models/.checkpoints/lss"),
) -> None:
    """Stage `lss`: Language-based Self-Supervision and its ablations, scored against the image-tower baselines."""
    from pipeline.config import load_params
    from pipeline.lss.params import LSSParams
    from pipeline.lss.stage import run_lss

    p = load_params(params, LSSParams)
    run_lss(p.lss, p.concepts.prompt, p.seed, world_dir, concepts, tower, model, reports, ckpt, device=p.device,
            deterministic=p.deterministic)


app = stage_app(command)
