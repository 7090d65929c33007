"""`langvideo langtomo`: stage `langtomo`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.commands import ParamsOpt, ReportsOpt, clean_errors, stage_app


@clean_errors
def command(
    params: ParamsOpt = Path("params.yaml"),
    demos: Annotated[Path, typer.Option(help="demos folder (stage demos)")] = Path("data/demos"),
    flow: Annotated[Path, typer.Option(help="demo flows folder (stage flow)")] = Path("data/flow"),
    model: Annotated[Path, typer.Option(help="output: System 2, System 1 and BC-Scratch")] = Path("models/langtomo"),
    reports: ReportsOpt = Path("reports"),
    ckpt: Annotated[Path, typer.Option(help="training checkpoints")] = Path("models/.checkpoints/langtomo"),
) -> None:
    """Stage `langtomo`: LangToMo's System 2 and the pixel policies of its evaluation."""
    import diffusers  # noqa: F401  (before mujoco and cv2: the other order crashed, docs/design.md §3)

    from pipeline.config import load_params
    from pipeline.langtomo.params import LangToMoParams
    from pipeline.langtomo.stage import run_langtomo

    p = load_params(params, LangToMoParams)
    run_langtomo(p.langtomo, p.demos, p.seed, demos, flow, model, reports, ckpt, device=p.device,
                 deterministic=p.deterministic)


app = stage_app(command)
