"""dvclive logging of the loop's metrics (rank 0 only), continued across a resume."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from dvclive import Live

from pipeline.io import write_text


def _trim_history(live_dir: Path, start: int) -> None:
    """Drop rows logged at steps ≥ start (after the checkpoint we resume from), so no step appears twice."""
    for tsv in (live_dir / "plots" / "metrics").rglob("*.tsv"):
        rows = list(csv.reader(tsv.read_text().splitlines(), delimiter="\t"))
        if not rows or "step" not in rows[0]:
            continue
        col = rows[0].index("step")
        keep = [rows[0]] + [r for r in rows[1:] if int(r[col]) < start]
        out = io.StringIO()
        csv.writer(out, delimiter="\t", lineterminator="\n").writerows(keep)
        write_text(tsv, out.getvalue())


def open_live(live_dir: Path, start: int) -> Live:
    """A fresh log for a fresh run (start = 0); the same log, trimmed to steps < start, for a resumed one."""
    if start > 0:
        _trim_history(live_dir, start)
    # no dvc.yaml edits and no experiment commits: the pipeline's dvc.yaml declares the plots itself
    return Live(dir=str(live_dir), resume=start > 0, save_dvc_exp=False, dvcyaml=None)


def log_step(live: Live, step: int, metrics: dict[str, float]) -> None:
    """One row per metric at `step` (metrics/train/<name>.tsv), then refresh metrics.json."""
    live.step = step
    for name, value in metrics.items():
        live.log_metric(f"train/{name}", value)
    live.next_step()
