"""`langvideo concepts`: stage `concepts`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.commands import ParamsOpt, ReportsOpt, clean_errors, stage_app


@clean_errors
def command(
    params: ParamsOpt = Path("params.yaml"),
    world_dir: Annotated[Path, typer.Option("--world", help="shapes-world folder")] = Path("data/world"),
    out: Annotated[Path, typer.Option(help="output folder")] = Path("data/concepts"),
    reports: ReportsOpt = Path("reports"),
) -> None:
    """Stage `concepts`: category and description concept spaces (variants A, B, C, unseen) from labels and LLM text."""
    from pipeline.concepts.params import ConceptsParams
    from pipeline.concepts.stage import run_concepts
    from pipeline.config import load_params

    p = load_params(params, ConceptsParams)
    run_concepts(p.concepts, p.seed, world_dir, out, reports)


app = stage_app(command)
