"""One statistics layer for every claim of every report (docs/design.md §7): a claim is computed from its rows of
the stage's per-item outcome table (pipeline/report/outcomes.py), never from aggregates.

A claim (one entry of `claims` in reports/<stage>.json):
    {id, thesis, thesis_figure, statement, metric, better, treatment, control, diff, ci95, ci95_trivial,
     interval_over, interval_seeds, stratified, n, clusters, seeds, trivial: {name, value, candidates}, split,
     verdict, [thesis_gap], [unusable], [note]}
Differences are signed so that positive favours the treatment (control − treatment for a lower-is-better metric).
Intervals: a two-level percentile bootstrap (10,000 resamples, a fixed generator seed): seeds with replacement
(jointly for arms of the same trained models), then clusters with replacement within each stratum; the statistic
is the mean paired difference, items averaged over seeds, then over items. Verdicts:
    reproduces          the intervals against the control and against the best trivial predictor both above zero
    reversed            the interval against the control below zero
    not_measured        an arm gave no usable answer, an arm did not run, or an interval has zero width
    does_not_reproduce  anything else
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import pandas as pd

from pipeline.report.outcomes import CONTROL, TREATMENT
from pipeline.report.tables import markdown_table

VERDICTS = ("reproduces", "reversed", "does_not_reproduce", "not_measured")
Better = Literal["higher", "lower"]
Seeds = Literal["joint", "independent"]
RESAMPLES = 10_000
GENERATOR_SEED = 0  # one fixed seed: a rerun gives byte-identical intervals
CHUNK = 500  # resamples drawn at a time (bounds memory on large item sets; part of the draw order)


def t_half_width(values: Sequence[float]) -> float | None:
    """Half-width of the 95 % Student-t interval of the mean of `values` (None for fewer than two values)."""
    from scipy import stats

    v = np.asarray(values, float)
    return float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else None


def interval95(values: Sequence[float]) -> tuple[float, list[float] | None]:
    """Mean and 95 % Student-t interval [lo, hi] of `values` (None for fewer than two values): a descriptive
    interval of one row's figure in a table, never a claim's."""
    mean, half = float(np.mean(np.asarray(values, float))), t_half_width(values)
    return mean, None if half is None else [mean - half, mean + half]


@dataclass(frozen=True)
class Arm:
    """One arm's outcomes as a seeds × items matrix, the items in a fixed order with their clusters and strata."""

    values: np.ndarray  # (seeds, items)
    seeds: tuple[int, ...]
    items: tuple[str, ...]
    clusters: tuple[str, ...]
    strata: tuple[str, ...]

    @classmethod
    def of(cls, rows: pd.DataFrame, where: str) -> Arm:
        rows = rows.sort_values(["seed", "item"], kind="stable")
        seeds = tuple(sorted(rows["seed"].unique().tolist()))
        items = tuple(sorted(rows["item"].unique().tolist()))
        table = rows.pivot(index="seed", columns="item", values="value").reindex(index=list(seeds),
                                                                                columns=list(items))
        if table.isna().to_numpy().any():
            raise ValueError(f"{where}: every seed must score the same items")
        first = rows.drop_duplicates("item").set_index("item").reindex(list(items))
        return cls(table.to_numpy(float), seeds, items, tuple(first["cluster"]), tuple(first["stratum"]))

    @property
    def mean(self) -> float:
        return float(self.values.mean(0).mean())


@dataclass(frozen=True)
class Interval:
    diff: float
    ci95: list[float]
    stratified: bool
    items: int
    clusters: int


def _seed_weights(rng: np.random.Generator, n_seeds: int, size: int) -> np.ndarray:
    """(size, n_seeds) weights of one seed draw with replacement per resample, each row summing to 1."""
    if n_seeds == 1:
        return np.ones((size, 1))
    draws = rng.integers(0, n_seeds, (size, n_seeds))
    return np.stack([np.bincount(d, minlength=n_seeds) for d in draws]) / n_seeds


def bootstrap_difference(treatment: Arm, control: Arm, *, better: Better = "higher", joint_seeds: bool = False,
                         resamples: int = RESAMPLES, generator_seed: int = GENERATOR_SEED) -> Interval:
    """The signed mean paired difference (treatment − control, or control − treatment where lower is better) and its
    percentile 95 % interval: per resample, seeds drawn with replacement (one draw for both arms when
    `joint_seeds`, else each arm's own), then clusters with replacement within each stratum (unstratified unless
    every one of two or more strata has at least two clusters); the statistic averages items over the drawn seeds,
    then the drawn clusters' items with their multiplicity."""
    if treatment.items != control.items or treatment.clusters != control.clusters:
        raise ValueError("treatment and control must score the same items in the same clusters")
    if joint_seeds and treatment.seeds != control.seeds:
        raise ValueError(f"joint seeds need the same seeds in both arms, not {treatment.seeds} and {control.seeds}")
    sign = 1.0 if better == "higher" else -1.0
    clusters, cluster_of = np.unique(np.asarray(treatment.clusters), return_inverse=True)
    stratum_of_cluster = {}
    for c, s in zip(cluster_of, treatment.strata, strict=True):
        stratum_of_cluster.setdefault(int(c), s)
    groups: dict[str, list[int]] = {}
    for c in range(len(clusters)):
        groups.setdefault(stratum_of_cluster[c], []).append(c)
    stratified = len(groups) > 1 and all(len(g) >= 2 for g in groups.values())
    strata = list(groups.values()) if stratified else [list(range(len(clusters)))]
    diff = sign * float((treatment.values.mean(0) - control.values.mean(0)).mean())
    rng = np.random.default_rng(generator_seed)
    stats = []
    for start in range(0, resamples, CHUNK):
        size = min(CHUNK, resamples - start)
        wt = _seed_weights(rng, len(treatment.seeds), size)
        wc = wt if joint_seeds else _seed_weights(rng, len(control.seeds), size)
        d = sign * (wt @ treatment.values - wc @ control.values)  # (size, items)
        counts = np.zeros((size, len(clusters)))
        for members in strata:
            draws = rng.integers(0, len(members), (size, len(members)))
            counts[:, members] += np.stack([np.bincount(r, minlength=len(members)) for r in draws])
        w = counts[:, cluster_of]
        stats.append((w * d).sum(1) / w.sum(1))
    lo, hi = np.percentile(np.concatenate(stats), [2.5, 97.5])
    return Interval(diff, [float(lo), float(hi)], stratified, len(treatment.items), len(clusters))


def judge(ci95: list[float] | None, ci95_trivial: list[float] | None, unusable: str = "") -> tuple[str, str]:
    """(verdict, reason) by the rule of the module docstring, on signed differences."""
    if unusable:
        return "not_measured", f"no usable answer: {unusable}"
    if ci95 is None or ci95_trivial is None:
        return "not_measured", "no interval"
    if ci95[0] == ci95[1] or ci95_trivial[0] == ci95_trivial[1]:
        return "not_measured", "zero-width interval: every resample gives the same difference"
    if ci95[1] < 0:
        return "reversed", ""
    if ci95[0] > 0 and ci95_trivial[0] > 0:
        return "reproduces", ""
    return "does_not_reproduce", ""


def _mean(arm: Arm | None) -> float | None:
    return None if arm is None else arm.mean


def claim_from_outcomes(outcomes: pd.DataFrame, id: str, thesis: str, statement: str, metric: str, *, split: str,
                        interval_over: str, better: Better = "higher", interval_seeds: Seeds = "independent",
                        thesis_figure: str = "", thesis_gap: float | None = None, unusable: str = "",
                        note: str = "", resamples: int = RESAMPLES) -> dict[str, Any]:
    """The claim `id` from its rows of `outcomes`: arms "treatment" and "control", every other arm a trivial
    predictor on the same items (the best of them, by `better`, is the claim's `trivial`). `interval_over` names
    the clusters (e.g. "videos"); `interval_seeds`: "joint" when both arms come from the same trained models;
    `thesis_gap`: the thesis's difference in the metric's units, for the power note; `unusable`: why an arm gave
    no usable answer (then not_measured)."""
    rows = outcomes[outcomes["claim"] == id]
    arms = {name: Arm.of(g, f"claim {id}, arm {name}") for name, g in rows.groupby("arm", sort=True)}
    t, c = arms.get(TREATMENT), arms.get(CONTROL)
    trivials = {k: v for k, v in arms.items() if k not in (TREATMENT, CONTROL)}
    candidates = {k: v.mean for k, v in trivials.items()}
    pick = max if better == "higher" else min
    best = pick(candidates, key=candidates.__getitem__) if candidates else None
    claim: dict[str, Any] = {
        "id": id, "thesis": thesis, "thesis_figure": thesis_figure or None, "statement": statement, "metric": metric,
        "better": better, "treatment": _mean(t), "control": _mean(c), "diff": None, "ci95": None,
        "ci95_trivial": None, "interval_over": interval_over, "interval_seeds": interval_seeds, "stratified": False,
        "n": 0 if t is None else len(t.items), "clusters": 0,
        "seeds": max((len(a.seeds) for a in (t, c) if a), default=0),
        "trivial": {"name": best, "value": candidates.get(best), "candidates": candidates}, "split": split}
    missing = [name for name, arm in ((TREATMENT, t), (CONTROL, c)) if arm is None] + ([] if trivials else ["trivial"])
    if missing:
        verdict, reason = "not_measured", f"not run: {', '.join(missing)}"
    else:
        vs_control = bootstrap_difference(t, c, better=better, joint_seeds=interval_seeds == "joint",
                                          resamples=resamples)
        vs_trivial = bootstrap_difference(t, trivials[best], better=better, resamples=resamples)
        claim.update(diff=vs_control.diff, ci95=vs_control.ci95, ci95_trivial=vs_trivial.ci95,
                     stratified=vs_control.stratified, clusters=vs_control.clusters)
        verdict, reason = judge(vs_control.ci95, vs_trivial.ci95, unusable)
    notes = [note, reason]
    if thesis_gap is not None:
        claim["thesis_gap"] = thesis_gap
        half = None if claim["ci95"] is None else (claim["ci95"][1] - claim["ci95"][0]) / 2
        if half is not None and half > abs(thesis_gap):
            notes.append(f"underpowered: ±{half:.3g} against the thesis's gap {abs(thesis_gap):.3g}")
    if unusable:
        claim["unusable"] = unusable
    claim["verdict"] = verdict
    if any(notes):
        claim["note"] = "; ".join(n for n in notes if n)
    return claim


NOT_STORED = "outcomes not stored"


def not_stored_claim(old: dict[str, Any], why: str = "") -> dict[str, Any]:
    """A kept claim whose per-item outcomes were never stored (its models were not kept): its aggregates stay for
    reading, no interval and no verdict can be computed, so it says not_measured until the method's next run."""
    keep = ("id", "thesis", "thesis_figure", "statement", "metric", "better", "treatment", "control", "split")
    out = {k: old.get(k) for k in keep}
    out.update(diff=None, ci95=None, ci95_trivial=None, interval_over="none",
               interval_seeds=None, stratified=False, n=old.get("n", 0), clusters=0, seeds=old.get("seeds", 0),
               trivial={**{k: (old.get("trivial") or {}).get(k) for k in ("name", "value")}, "candidates": {}},
               verdict="not_measured", note=NOT_STORED + (f"; {why}" if why else ""))
    return out


AUDITED = ("treatment", "control", "diff", "ci95", "ci95_trivial", "stratified", "n", "clusters", "seeds", "trivial",
           "verdict")


def recompute(claim: dict[str, Any], outcomes: pd.DataFrame) -> dict[str, Any]:
    """The claim as claim_from_outcomes computes it from `outcomes` with the stored claim's own settings."""
    return claim_from_outcomes(outcomes, claim["id"], claim["thesis"], claim["statement"], claim["metric"],
                               split=claim["split"], interval_over=claim["interval_over"], better=claim["better"],
                               interval_seeds=claim["interval_seeds"], thesis_figure=claim.get("thesis_figure") or "",
                               thesis_gap=claim.get("thesis_gap"), unusable=claim.get("unusable", ""))


def _num(x: float | None) -> str:
    return "—" if x is None else f"{x:.4g}"


def _ci(ci: list[float] | None) -> str:
    return "" if ci is None else f" [{_num(ci[0])}, {_num(ci[1])}]"


def _counts(c: dict[str, Any]) -> str:
    """items / clusters (their unit) / seeds, and how seeds were drawn where there were several."""
    clusters = f"{c['clusters']} {c['interval_over']}" if c["clusters"] else "—"
    seeds = f"{c['seeds']}" + (f" ({c['interval_seeds']})" if c["interval_seeds"] and c["seeds"] > 1 else "")
    return f"{c['n']} / {clusters} / {seeds}"


def claims_markdown(claims: list[dict[str, Any]]) -> str:
    """The claims as one table: the thesis's figure (its own column), ours, control, the best trivial predictor,
    both differences with their intervals, the counts, verdict."""
    rows = []
    for c in claims:
        t = c["trivial"]
        diff_trivial = None if c["treatment"] is None or t["value"] is None else \
            (c["treatment"] - t["value"]) * (1 if c["better"] == "higher" else -1)
        rows.append([c["id"], c["thesis"], c["statement"], c["thesis_figure"] or "—", c["metric"], _num(c["treatment"]),
                     _num(c["control"]), f"{t['name'] or '—'} {_num(t['value'])}",
                     _num(c["diff"]) + _ci(c["ci95"]), _num(diff_trivial) + _ci(c.get("ci95_trivial")),
                     _counts(c), c["split"],
                     c["verdict"].replace("_", " ") + (f" ({c['note']})" if c.get("note") else "")])
    return markdown_table(["claim", "where", "statement", "thesis", "metric", "ours", "control", "best trivial",
                           "vs control [95 % CI]", "vs trivial [95 % CI]", "items / clusters / seeds", "split",
                           "verdict"], rows)
