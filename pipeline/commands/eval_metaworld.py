"""`langvideo eval_metaworld`: stage `eval_metaworld`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.commands import ParamsOpt, ReportsOpt, clean_errors, stage_app


@clean_errors
def command(
    params: ParamsOpt = Path("params.yaml"),
    model: Annotated[Path, typer.Option(help="LangToMo models folder (stage langtomo)")] = Path("models/langtomo"),
    flow_model: Annotated[Path, typer.Option(help="flow models folder (stage flow)")] = Path("models/flow"),
    reports: ReportsOpt = Path("reports"),
) -> None:
    """Stage `eval_metaworld`: closed-loop success of LangToMo and its baselines on identical starts."""
    import diffusers  # noqa: F401  (before mujoco and cv2: the other order crashed, docs/design.md §3)

    from pipeline.config import load_params
    from pipeline.flow.estimators import resolve_auto
    from pipeline.langtomo.eval_params import EvalMetaWorldParams
    from pipeline.langtomo.evaluate import run_eval_metaworld

    p = load_params(params, EvalMetaWorldParams)
    estimator = p.flow.demos.estimator
    if estimator == "auto":
        estimator = resolve_auto(flow_model, "demos")
    run_eval_metaworld(p.eval_metaworld, list(p.demos.tasks), p.eval_seeds(), p.demos.resolution,
                       p.langtomo.period(p.flow.demos.offset), estimator, model, flow_model, reports,
                       text_spec=p.langtomo.text, k=p.flow.demos.offset,
                       flow_pretrained=p.flow.pretrained if estimator == "raft" else None,
                       flow_updates=p.flow.model.num_updates)


app = stage_app(command)
