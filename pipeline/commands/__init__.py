"""One module per stage command: `python -m pipeline STAGE` imports pipeline/commands/STAGE.py alone, so a stage
runs, and DVC tracks, only its own code (docs/design.md §4); the full `langvideo` app (pipeline/cli.py) registers
every module here. Each module defines `command`, a typer command wrapped in `clean_errors`, and `app`."""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from pipeline.errors import LangvideoError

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


def stage_app(command: Callable[..., Any]) -> typer.Typer:
    """A typer app of the one command, for `python -m pipeline STAGE`."""
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command()(command)
    return app
