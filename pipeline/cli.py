"""The `langvideo` command: one thin command per pipeline stage (DESIGN.md §4).

Every command reads params.yaml (or --params), validates it, and calls the stage function of its
package. Bad input ends with one `error:` line and exit code 2.
"""

from __future__ import annotations

import functools
import json
import shlex
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from pipeline.config import flatten, load_params, read_yaml
from pipeline.errors import ConfigError, LangvideoError

app = typer.Typer(help="langvideo: the LSS, LocVLM, MVU and LangToMo pipeline.", no_args_is_help=True,
                  pretty_exceptions_enable=False)

ParamsOpt = Annotated[Path, typer.Option("--params", help="params file (fixture tier: params.yaml)")]
ReportsOpt = Annotated[Path, typer.Option("--reports", help="folder for <stage>.json and <stage>.md")]


def clean_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Turn a LangvideoError into one stderr line and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except LangvideoError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None

    return wrapper


@app.command()
@clean_errors
def world(
    params: ParamsOpt = Path("params.yaml"),
    out: Annotated[Path, typer.Option(help="output folder")] = Path("data/world"),
    reports: ReportsOpt = Path("reports"),
) -> None:
    """Stage `world`: generate the shapes world (frames, boxes, exact flow, captions, QA)."""
    p = load_params(params)
    from pipeline.data.world import run_world

    run_world(p.world, p.seed, out, reports)


@app.command()
@clean_errors
def demos(
    params: ParamsOpt = Path("params.yaml"),
    out: Annotated[Path, typer.Option(help="output folder")] = Path("data/demos"),
    reports: ReportsOpt = Path("reports"),
) -> None:
    """Stage `demos`: render MetaWorld expert rollouts with depth, segmentation and actions."""
    p = load_params(params)
    from pipeline.data.demos import run_demos

    run_demos(p.demos, p.seed, out, reports)


@app.command()
@clean_errors
def flow(
    video: Annotated[Path | None, typer.Argument(help="a video file: its flow instead of the stage")] = None,
    params: ParamsOpt = Path("params.yaml"),
    out: Annotated[Path | None, typer.Option(help="output folder (stage: data/flow)")] = None,
    reports: ReportsOpt = Path("reports"),
    world_dir: Annotated[Path, typer.Option("--world", help="shapes-world folder")] = Path("data/world"),
    demos_dir: Annotated[Path, typer.Option("--demos", help="demos folder")] = Path("data/demos"),
    model: Annotated[Path, typer.Option(help="flow model folder")] = Path("models/flow"),
    ckpt: Annotated[Path, typer.Option(help="training checkpoints")] = Path("models/.checkpoints/flow"),
    estimator: Annotated[str, typer.Option(help="VIDEO only: raft, dis_ultrafast, dis_fast, dis_medium, "
                                                "farneback")] = "raft",
    offset: Annotated[int, typer.Option(help="VIDEO only: flow from frame t to t + offset")] = 1,
    max_side: Annotated[int, typer.Option(help="VIDEO only: shrink frames to this longest side")] = 256,
) -> None:
    """Stage `flow`: train the RAFT-style model, score it against OpenCV, flow every demo; or flow VIDEO."""
    if video is not None:
        from pipeline.flow.video import run_video

        if out is None:
            raise ConfigError("flow VIDEO needs --out DIR, the folder for the flow and its renderings")
        run_video(video, out, estimator=estimator, model_dir=model, offset=offset, max_side=max_side)
        return
    from pipeline.flow.stage import run_flow

    p = load_params(params)
    run_flow(p.flow, p.seed, world_dir, demos_dir, model, out or Path("data/flow"), reports, ckpt)


@app.command("tier-args")
@clean_errors
def tier_args(tier: Annotated[Path, typer.Argument(help="tier file, e.g. configs/quality.yaml")]) -> None:
    """Print the `-S ++key=value` arguments that apply a tier file to `dvc exp run` (pipe them through xargs)."""
    load_params(Path("params.yaml"), tier)  # validate the merged params before DVC sees them
    # values are written as JSON, which DVC parses as YAML; `++` (Hydra: add or override) also sets the keys
    # that params.yaml leaves at their defaults
    args = [f"-S {shlex.quote(f'++{k}={json.dumps(v)}')}" for k, v in flatten(read_yaml(tier)).items()]
    typer.echo(" ".join(args))


@app.command("keep-results")
@clean_errors
def keep_results(
    tier: Annotated[str, typer.Argument(help="tier name, e.g. quality")],
    reports: ReportsOpt = Path("reports"),
) -> None:
    """Copy reports/*.json and *.md to results/<tier>/ with the command and commit that made them."""
    from pipeline.report.keep import keep_results as keep

    keep(tier, reports, Path("results") / tier)


def main() -> None:
    app(prog_name="langvideo")


if __name__ == "__main__":
    sys.exit(main())
