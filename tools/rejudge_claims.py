"""Add `claims` to a kept quality report made before the claims schema, from that report's own kept numbers
(no rerun): today eval_metaworld, whose metaworld.json keeps every episode. The other stages' kept reports lack
what their claims need (per-seed POPE accuracies, the majority class and mean training box of their items,
System 2's per-pair moving-pixel errors), so their claims come with their next quality run.

    python tools/rejudge_claims.py                 # results/quality/eval_metaworld.{json,md}, provenance.json
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

from pipeline.langtomo.metaworld_report import metaworld_claims
from pipeline.report.claims import claims_markdown


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--folder", type=Path, default=Path("results/quality"))
    args = ap.parse_args()
    folder = args.folder
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            check=True).stdout.strip()
    m = json.loads((folder / "metaworld.json").read_text())
    note = f"re-judged at {commit} from the kept episodes of metaworld.json (no rerun)"
    claims = [{**c, "note": "; ".join(x for x in (c.get("note"), note) if x)} for c in metaworld_claims(m)]
    path = folder / "eval_metaworld.json"
    report = json.loads(path.read_text())
    report["claims"] = claims
    path.write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    md = folder / "eval_metaworld.md"
    text = md.read_text().split("\n## Claims\n")[0].rstrip("\n")
    md.write_text(f"{text}\n\n## Claims\n\n{claims_markdown(claims)}")
    prov_path = folder / "provenance.json"
    prov = json.loads(prov_path.read_text())
    prov["stages"]["eval_metaworld"]["claims"] = f"python tools/rejudge_claims.py at {commit}"
    prov_path.write_text(json.dumps(prov, indent=2, sort_keys=True) + "\n")
    print(f"{path}: {len(claims)} claims, " + ", ".join(f"{c['id']} {c['verdict']}" for c in claims))


if __name__ == "__main__":
    main()
