"""One claims schema for every method's report: each thesis claim the stage tests, as a treatment against a
control with a 95 % interval on the difference, beside the best trivial predictor on the same items.

A claim (one entry of `claims` in reports/<stage>.json):
    {id, thesis, statement, metric, better, treatment, control, diff, ci95: [lo, hi] | None, interval_over,
     n, seeds, trivial: {name, value}, split, verdict}
`diff` is the improvement of the treatment over the control (treatment − control where higher is better,
control − treatment where lower is better), so a positive diff always favours the thesis. Verdicts:
    reproduces          the whole interval above zero, and the treatment also beats the trivial predictor
    reversed            the whole interval below zero
    does_not_reproduce  anything else (no interval, an interval across zero, or not above the trivial predictor)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

VERDICTS = ("reproduces", "reversed", "does_not_reproduce")
Better = Literal["higher", "lower"]


def t_half_width(values: Sequence[float]) -> float | None:
    """Half-width of the 95 % Student-t interval of the mean of `values` (None for fewer than two values)."""
    from scipy import stats

    v = np.asarray(values, float)
    return float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else None


def interval95(values: Sequence[float]) -> tuple[float, list[float] | None]:
    """Mean and 95 % Student-t interval [lo, hi] of `values` (None for fewer than two values)."""
    mean, half = float(np.mean(np.asarray(values, float))), t_half_width(values)
    return mean, None if half is None else [mean - half, mean + half]


def proportion_interval95(p1: float, p2: float, n1: int, n2: int) -> list[float]:
    """95 % normal interval of p1 − p2 for two rates on n1 and n2 items, as if independent (conservative for the
    same items, whose positive correlation would narrow it): the interval of a one-seed run."""
    half = 1.96 * float(np.sqrt(p1 * (1 - p1) / max(n1, 1) + p2 * (1 - p2) / max(n2, 1)))
    return [p1 - p2 - half, p1 - p2 + half]


def verdict(ci95: list[float] | None, treatment: float | None, trivial: float | None, better: Better) -> str:
    """reproduces / reversed / does_not_reproduce, by the rule of the module docstring."""
    if ci95 is None or treatment is None:
        return "does_not_reproduce"
    if ci95[1] < 0:
        return "reversed"
    beats = trivial is None or (treatment > trivial if better == "higher" else treatment < trivial)
    return "reproduces" if ci95[0] > 0 and beats else "does_not_reproduce"


def make_claim(id: str, thesis: str, statement: str, metric: str, treatment: float | None, control: float | None,
               *, n: int, trivial: tuple[str, float | None], diffs: Sequence[float] | None = None,
               over: str = "seeds", seeds: int = 1, rate_counts: tuple[int, int] | None = None,
               better: Better = "higher", split: str = "test", thesis_figure: str = "",
               note: str = "") -> dict[str, Any]:
    """One claim. The interval: over `diffs` (treatment − control paired by seed, or by item where `over` says
    so) when there are two or more; else, for rates (accuracy, success), the two-proportion interval over
    `rate_counts` (items of the treatment, of the control); else none. `trivial`: (name, value) of the best
    trivial predictor on the same items and metric."""
    sign = 1.0 if better == "higher" else -1.0
    if over == "seeds" and diffs is not None:
        seeds = len(diffs)
    ci95, interval_over = None, "none"
    if treatment is None or control is None:
        diff = None
    elif diffs is not None and len(diffs) >= 2:
        diff, ci95 = interval95([sign * d for d in diffs])
        interval_over = over
    else:
        diff = sign * (treatment - control)
        if rate_counts is not None:
            lo, hi = proportion_interval95(treatment, control, *rate_counts)
            ci95, interval_over = sorted([sign * lo, sign * hi]), "items (unpaired)"
    name, value = trivial
    return {"id": id, "thesis": thesis, "thesis_figure": thesis_figure or None, "statement": statement,
            "metric": metric, "better": better,
            "treatment": treatment, "control": control, "diff": diff, "ci95": ci95, "interval_over": interval_over,
            "n": n, "seeds": seeds, "trivial": {"name": name, "value": value}, "split": split,
            "verdict": verdict(ci95, treatment, value, better), **({"note": note} if note else {})}


def _num(x: float | None) -> str:
    return "—" if x is None else f"{x:.4g}"


def claims_markdown(claims: list[dict[str, Any]]) -> str:
    """The claims as one table: the thesis's figure (its own column), ours, control, trivial, diff with its
    interval, verdict."""
    from pipeline.report import markdown_table

    rows = [[c["id"], c["thesis"], c["statement"], c["thesis_figure"] or "—", c["metric"], _num(c["treatment"]),
             _num(c["control"]), f"{c['trivial']['name']} {_num(c['trivial']['value'])}",
             _num(c["diff"]) + ("" if c["ci95"] is None else f" [{_num(c['ci95'][0])}, {_num(c['ci95'][1])}]"),
             f"{c['n']} / {c['seeds']}", c["split"],
             c["verdict"].replace("_", " ") + (f" ({c['note']})" if c.get("note") else "")] for c in claims]
    return markdown_table(["claim", "where", "statement", "thesis", "metric", "ours", "control", "trivial",
                           "diff [95 % CI]", "n / seeds", "split", "verdict"], rows)
