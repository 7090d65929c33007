"""Markdown tables and the per-stage report writer."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pipeline.io.atomic import write_json, write_text

TIMINGS = "timings"  # reports/timings/<stage>.json: wall times and speeds, the only report bytes that vary per run


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "—" if v is None else str(v)


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def write_report(reports_dir: str | Path, stage: str, metrics: dict[str, Any], markdown: str,
                 timings: dict[str, Any] | None = None) -> None:
    """Write reports/<stage>.json and reports/<stage>.md atomically, and the stage's wall times and speeds to
    reports/timings/<stage>.json. The first two must be byte-identical for identical params (DVC tracks them
    in dvc.lock and git carries them with each revision); timings change on every run, so they stay apart."""
    reports_dir = Path(reports_dir)
    write_json(reports_dir / f"{stage}.json", metrics)
    write_text(reports_dir / f"{stage}.md", markdown if markdown.endswith("\n") else markdown + "\n")
    if timings is not None:
        write_json(reports_dir / TIMINGS / f"{stage}.json", timings)
