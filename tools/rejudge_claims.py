"""Re-judge the claims of kept quality reports whose per-item outcomes were never stored (their models were not
kept, so no outcome table can be rebuilt without retraining): each claim keeps its aggregates for reading and says
`not_measured: outcomes not stored` until the method's next quality run writes results/quality/outcomes/<stage>.parquet.
The reports whose outcomes can be rebuilt have their own tools: tools/rebuild_quality_mvu_outcomes.py and
tools/rebuild_quality_metaworld_outcomes.py.

    python tools/rejudge_claims.py                     # results/quality/{lss,locvlm}.{json,md}
    python tools/rejudge_claims.py --stages lss        # one report
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pipeline.claims_pages import replace_claims_table
from pipeline.io.atomic import write_json
from pipeline.report.claims import not_stored_claim


def one_locpred_claim(claims: list[dict]) -> list[dict]:
    """LocVLM's two LocPred claims (against the mean and against the best constant box) as the one claim
    `locvlm_locpred` the stage now makes: judged against the best trivial predictor, the best constant box."""
    by_id = {c["id"]: c for c in claims}
    mean, best = by_id.get("locvlm_locpred_vs_mean_box"), by_id.get("locvlm_locpred_vs_best_box")
    if mean is None:
        return claims
    merged = {**mean, "id": "locvlm_locpred", "statement": "LocPred's IoU on held-out objects above the constant "
              "answers: the mean box of the training objects (control) and the best constant box (trivial)"}
    if best is not None:
        merged["trivial"] = {"name": "best_box", "value": best["trivial"]["value"], "candidates": {}}
    return [merged if c["id"] == mean["id"] else c for c in claims if c["id"] != "locvlm_locpred_vs_best_box"]


def mark_not_stored(folder: Path, stage: str) -> list[dict]:
    path = folder / f"{stage}.json"
    report = json.loads(path.read_text())
    if stage == "locvlm":
        report["claims"] = one_locpred_claim(report["claims"])
    why = f"this run's models were not kept; the next `make quality` of {stage} stores them"
    report["claims"] = [c if c.get("verdict") == "not_measured" and (c.get("note") or "").startswith(
        "outcomes not stored") else not_stored_claim(c, why) for c in report["claims"]]
    write_json(path, report)
    md = folder / f"{stage}.md"
    md.write_text(replace_claims_table(md.read_text(), report["claims"]))
    return report["claims"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--folder", type=Path, default=Path("results/quality"))
    ap.add_argument("--stages", nargs="+", default=["lss", "locvlm"])
    args = ap.parse_args()
    for stage in args.stages:
        claims = mark_not_stored(args.folder, stage)
        print(f"{args.folder / stage}.json: {len(claims)} claims not measured (outcomes not stored)")


if __name__ == "__main__":
    main()
