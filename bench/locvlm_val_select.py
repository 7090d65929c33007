"""LocVLM's settings chosen on the world's val videos (issue: layer, bins, stage-2 steps, warm-up, learning rate):
the `locvlm` stage once per variant with `locvlm.eval_split=val`, each in its own folder, and a table of the val
scores that pick a setting. The test split is never read here; the kept run scores it once.

    # on the outputs of `make quality STAGES="world itp boxes"` (data/world, data/boxes, models/itp):
    python bench/locvlm_val_select.py --tier configs/quality.yaml --set "locvlm.seeds=1 locvlm.video.train.steps=0" \\
        --variant "" --variant "locvlm.vision_layer=null" --variant "locvlm.bins=224" \\
        --variant "locvlm.stage2.lr=0.0003" --out /tmp/locvlm_val

Each variant is a space-separated list of key=value over the tier and --set ("" is the tier as it stands). Rows:
the LocVLM arm's LocPred IoU on val objects (the first seed, then every seed's) beside the mean training box (the
trivial predictor), its LocPred IoU
on training images and the box probe's val IoU (what its visual tokens carry), the spatial
direct accuracy (§4.5.5's keyword rule on sampled answers) and POPE random accuracy of both arms, image VQA, and
the stage's minutes. `summary.json` in --out holds the same numbers.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from pipeline.config import merge, parse_params, read_yaml
from pipeline.errors import ConfigError
from pipeline.params import Params
from pipeline.report import markdown_table
from pipeline.tiers import nested, parse_sets

SPLIT = "val"


def variant_params(params: Path, tier: Path | None, sets: str, variant: str) -> dict[str, Any]:
    """params.yaml, the tier over it, then --set and the variant, with the eval split forced to val."""
    data = read_yaml(params)
    if tier is not None:
        data = merge(data, read_yaml(tier))
    for words in (sets, variant):
        data = merge(data, nested(parse_sets(words.split())))
    data = merge(data, {"locvlm": {"eval_split": SPLIT}})
    parse_params(data, Params, f"variant {variant!r}")  # a bad key fails here, before any training
    return data


def get(scores: dict[str, Any], *path: str) -> Any:
    for p in path:
        scores = scores.get(p) if isinstance(scores, dict) else None
    return scores


def row(variant: str, report: dict[str, Any], minutes: float) -> list[Any]:
    if report.get("eval_split") != SPLIT:
        raise SystemExit(f"{variant!r}: the report scored {report.get('eval_split')!r}, not {SPLIT}")
    loc = get(report, "arms", "locvlm", "locpred")
    arms = ("baseline", "locvlm")
    seeds = get(report, "over_seeds", "locvlm_locpred_iou") or {}
    return [variant or "(tier)", loc["items"], loc["mean_iou"], " / ".join(f"{v:.3f}" for v in seeds.get("values", [])),
            loc["mean_box_iou"],
            loc["mean_iou"] / loc["mean_box_iou"] if loc["mean_iou"] is not None and loc["mean_box_iou"] else None,
            loc["parse_rate"], get(report, "arms", "locvlm", "readable", "locpred_train", "mean_iou"),
            get(report, "arms", "locvlm", "readable", "probe", "val_iou"),
            *(get(report, "arms", a, "spatial", "direct", "accuracy") for a in arms),
            *(get(report, "arms", a, "pope", "random", "generation", "accuracy") for a in arms),
            *(get(report, "arms", a, "vqa", "accuracy") for a in arms), minutes]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--tier", type=Path, default=None, help="a tier file over params.yaml (configs/quality.yaml)")
    ap.add_argument("--set", dest="sets", default="", help="key=value … applied to every variant")
    ap.add_argument("--variant", action="append", default=None, help="key=value … of one variant (repeatable)")
    ap.add_argument("--world", type=Path, default=Path("data/world"))
    ap.add_argument("--boxes", type=Path, default=Path("data/boxes"))
    ap.add_argument("--tower", type=Path, default=Path("models/itp"))
    ap.add_argument("--out", type=Path, required=True, help="a folder per variant, and summary.json")
    args = ap.parse_args()
    variants = args.variant if args.variant is not None else [""]
    try:  # all checked before any runs
        every = [variant_params(args.params, args.tier, args.sets, v) for v in variants]
    except ConfigError as exc:
        raise SystemExit(f"error: {exc}") from None
    rows, summary = [], []
    for i, (variant, data) in enumerate(zip(variants, every, strict=True)):
        folder = args.out / f"v{i}"
        folder.mkdir(parents=True, exist_ok=True)
        params = folder / "params.yaml"
        params.write_text(yaml.safe_dump(data, sort_keys=False))
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "pipeline", "locvlm", "--params", str(params), "--world", str(args.world),
                        "--boxes", str(args.boxes), "--tower", str(args.tower), "--model", str(folder / "models"),
                        "--ckpt", str(folder / "ckpt"), "--reports", str(folder / "reports")], check=True)
        minutes = (time.perf_counter() - start) / 60
        report = json.loads((folder / "reports" / "locvlm.json").read_text())
        rows.append(row(variant, report, minutes))
        summary.append({"variant": variant, "folder": str(folder), "row": rows[-1]})
        (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"LocVLM on the world's {SPLIT} videos, one run per variant (--set {args.sets!r})\n")
    print(markdown_table(["variant", "LocPred items", "LocPred IoU", "LocPred IoU by seed", "mean training box IoU",
                          "IoU / mean box", "parsed", "LocPred train IoU", "probe val IoU", "spatial direct: baseline",
                          "spatial direct: LocVLM", "POPE random acc: baseline", "POPE random acc: LocVLM",
                          "VQA: baseline", "VQA: LocVLM", "minutes"], rows))


if __name__ == "__main__":
    main()
