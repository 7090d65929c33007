"""dvclive logging of the loop's metrics (rank 0 only), continued across a resume."""

from __future__ import annotations

from pathlib import Path

from dvclive import Live


def open_live(live_dir: Path, history: list[tuple[int, dict[str, float]]]) -> Live:
    """A fresh log holding the rows logged before the checkpoint we resume from (none for a fresh run).

    The rows come from the checkpoint, not from the folder: DVC deletes a stage's outputs before it runs,
    and a step after the checkpoint must not appear twice.
    """
    # no dvc.yaml edits and no experiment commits: the pipeline's dvc.yaml declares the plots itself
    live = Live(dir=str(live_dir), resume=False, save_dvc_exp=False, dvcyaml=None)
    for step, metrics in history:
        log_step(live, step, metrics)
    return live


def log_step(live: Live, step: int, metrics: dict[str, float]) -> None:
    """One row per metric at `step` (metrics/train/<name>.tsv), then refresh metrics.json."""
    live.step = step
    for name, value in metrics.items():
        live.log_metric(f"train/{name}", value)
    live.next_step()
