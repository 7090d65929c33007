"""Rebuild the kept quality claims of eval_metaworld and langtomo on the outcome layer (no rerun): eval_metaworld's
outcome table results/quality/outcomes/eval_metaworld.parquet from the episodes kept in results/quality/metaworld.json,
and its claims in eval_metaworld.{json,md}, by the functions stage eval_metaworld uses (pipeline/langtomo/
metaworld_report.py). langtomo's claim needs System 2's per-call closed-loop errors, which the kept report did not
store (its models were not kept either): it becomes not_stored_claim(old) until System 2's next quality run. Every
other number of both reports stays as it is.

    python tools/rebuild_quality_metaworld_outcomes.py          # results/quality/
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path
from typing import Any

from pipeline.claims_pages import replace_claims_table
from pipeline.io.atomic import write_json, write_text
from pipeline.langtomo.metaworld_report import metaworld_claims, metaworld_outcomes
from pipeline.report.claims import not_stored_claim
from pipeline.report.outcomes import outcomes_path, write_outcomes


def rebuild_eval_metaworld(folder: Path) -> list[dict[str, Any]]:
    """results/quality/outcomes/eval_metaworld.parquet and the claims of eval_metaworld.{json,md}, as the stage
    computes them from its metaworld.json."""
    m = json.loads((folder / "metaworld.json").read_text())
    outcomes = metaworld_outcomes(m)
    write_outcomes(outcomes_path(folder, "eval_metaworld"), outcomes)
    claims = metaworld_claims(m, outcomes)
    path = folder / "eval_metaworld.json"
    report = json.loads(path.read_text())
    write_json(path, {**report, "claims": claims})
    md = folder / "eval_metaworld.md"
    write_text(md, replace_claims_table(md.read_text(), claims))
    return claims


def mark_langtomo_not_stored(folder: Path) -> list[dict[str, Any]]:
    """langtomo.{json,md}: each kept claim replaced by not_stored_claim (its per-call outcomes were never stored)."""
    path = folder / "langtomo.json"
    report = json.loads(path.read_text())
    why = "the kept report has no per-call closed-loop errors and its System 2 was not kept; the next `make quality` " \
          "of langtomo stores them"
    claims = [not_stored_claim(c, why) for c in report["claims"]]
    write_json(path, {**report, "claims": claims})
    md = folder / "langtomo.md"
    write_text(md, replace_claims_table(md.read_text(), claims))
    return claims


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--folder", type=Path, default=Path("results/quality"))
    folder = ap.parse_args().folder
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            check=True).stdout.strip()
    claims = rebuild_eval_metaworld(folder) + mark_langtomo_not_stored(folder)
    prov_path = folder / "provenance.json"
    prov = json.loads(prov_path.read_text())
    stamp = f"python tools/rebuild_quality_metaworld_outcomes.py at {commit}"
    prov["stages"]["eval_metaworld"]["claims"] = f"{stamp}: from the kept episodes of metaworld.json (no rerun)"
    prov["stages"]["langtomo"]["claims"] = f"{stamp}: not_measured, outcomes not stored"
    write_text(prov_path, json.dumps(prov, indent=2) + "\n")  # its own key order, as keep-results writes it
    for c in claims:
        print(f"{c['id']}: diff {c['diff']}, ci95 {c['ci95']}, ci95_trivial {c['ci95_trivial']}, trivial "
              f"{c['trivial']['name']} {c['trivial']['value']}, {c['verdict']}" + (f" ({c['note']})" if c.get("note")
                                                                                  else ""))


if __name__ == "__main__":
    main()
