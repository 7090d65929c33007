"""`langvideo mvu`: stage `mvu`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.commands import ParamsOpt, ReportsOpt, clean_errors, stage_app


@clean_errors
def command(
    params: ParamsOpt = Path("params.yaml"),
    world_dir: Annotated[Path, typer.Option("--world", help="shapes-world folder (stage world)")] = Path("data/world"),
    demos_dir: Annotated[Path, typer.Option("--demos", help="demos folder (stage demos)")] = Path("data/demos"),
    locvlm: Annotated[Path, typer.Option(help="LocVLM models folder (stage locvlm)")] = Path("models/locvlm"),
    out: Annotated[Path, typer.Option(help="modalities folder")] = Path("data/mvu"),
    model: Annotated[Path, typer.Option(help="output models folder (the fine-tuned V-LLM per seed)")] = Path(
        "models/mvu"),
    ckpt: Annotated[Path, typer.Option(help="training checkpoints")] = Path("models/.checkpoints/mvu"),
    reports: ReportsOpt = Path("reports"),
) -> None:
    """Stage `mvu`: GOI / OSL / OMT as text and likelihood selection on the world QA and the MetaWorld QA."""
    from pipeline.config import load_params
    from pipeline.mvu.params import MVUParams
    from pipeline.mvu.stage import run_mvu

    p = load_params(params, MVUParams)
    run_mvu(p.mvu, p.seed, world_dir, demos_dir, locvlm, out, model, reports, ckpt, device=p.device,
            deterministic=p.deterministic)


app = stage_app(command)
