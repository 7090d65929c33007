"""`langvideo flow`: stage `flow`, or the flow of one video file."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.commands import ParamsOpt, ReportsOpt, clean_errors, stage_app


@clean_errors
def command(
    video: Annotated[Path | None, typer.Argument(help="a video file: its flow instead of the stage")] = None,
    params: ParamsOpt = Path("params.yaml"),
    out: Annotated[Path | None, typer.Option(help="output folder (stage: data/flow)")] = None,
    reports: ReportsOpt = Path("reports"),
    world_dir: Annotated[Path, typer.Option("--world", help="shapes-world folder")] = Path("data/world"),
    demos_dir: Annotated[Path, typer.Option("--demos", help="demos folder")] = Path("data/demos"),
    model: Annotated[Path, typer.Option(help="flow model folder")] = Path("models/flow"),
    ckpt: Annotated[Path, typer.Option(help="training checkpoints")] = Path("models/.checkpoints/flow"),
    estimator: Annotated[str, typer.Option(help="VIDEO or --sintel: auto (the method the model's ranking.json "
                                                "ranks best on held-out pairs), raft, dis_ultrafast, dis_fast, "
                                                "dis_medium, farneback, zero")] = "auto",
    sintel: Annotated[Path | None, typer.Option(help="score every method on an MPI-Sintel-style folder (the one "
                                                     "holding training/) instead of running the stage")] = None,
    sintel_pass: Annotated[str, typer.Option(help="--sintel only: clean or final")] = "clean",
    max_pairs: Annotated[int, typer.Option(help="--sintel only: score this many pairs, evenly spaced; 0: all")] = 0,
    offset: Annotated[int, typer.Option(help="VIDEO only: flow from frame t to t + offset")] = 1,
    max_side: Annotated[int, typer.Option(help="VIDEO only: shrink frames to this longest side")] = 256,
    device: Annotated[str, typer.Option(help="VIDEO only: auto, cpu, cuda or cuda:N")] = "auto",
) -> None:
    """Stage `flow`: train the RAFT-style model, score it against OpenCV, flow every demo; or flow VIDEO."""
    from pipeline.errors import ConfigError

    if sintel is not None:
        from pipeline.flow.benchmarks import run_sintel

        run_sintel(sintel, sintel_pass, max_pairs, model, out, device=device)
        return
    if video is not None:
        from pipeline.flow.video import run_video

        if out is None:
            raise ConfigError("flow VIDEO needs --out DIR, the folder for the flow and its renderings")
        run_video(video, out, estimator=estimator, model_dir=model, offset=offset, max_side=max_side,
                  device=device)
        return
    from pipeline.config import load_params
    from pipeline.flow.params import FlowParams
    from pipeline.flow.stage import run_flow

    p = load_params(params, FlowParams)
    run_flow(p.flow, p.seed, world_dir, demos_dir, model, out or Path("data/flow"), reports, ckpt,
             device=p.device, deterministic=p.deterministic)


app = stage_app(command)
