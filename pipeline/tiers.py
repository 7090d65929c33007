"""Tier tools: the `dvc exp run -S` overrides of a tier file, and keeping a tier's reports in git
(results/<tier>/) with the command and commit that produced them (docs/design.md §2)."""

from __future__ import annotations

import json
import shlex
import shutil
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import yaml

from pipeline.config import flatten, merge, parse_params, read_yaml
from pipeline.errors import LangvideoError
from pipeline.io.atomic import write_json


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], capture_output=True, text=True, check=False).stdout.strip()


def _stage_names(dvc_yaml: Path = Path("dvc.yaml")) -> list[str]:
    if not dvc_yaml.is_file():
        raise LangvideoError(f"{dvc_yaml}: not found; run this from the repository root")
    return list(yaml.safe_load(dvc_yaml.read_text())["stages"])


def parse_sets(words: list[str], stages: list[str] | None = None) -> dict[str, Any]:
    """`SET="key=value …"` of `make quality`: {dotted key: YAML value}; with `stages`, each key must sit in one
    of their sections (a run keeps only those stages, so an edit elsewhere would go unrecorded)."""
    out: dict[str, Any] = {}
    for word in words:
        key, sep, value = word.partition("=")
        if not sep or not key or " " in key:
            raise LangvideoError(f"SET: '{word}' is not key=value; give e.g. SET=\"eval_metaworld.seeds=1\"")
        if stages is not None and key.split(".")[0] not in stages:
            raise LangvideoError(f"SET: '{key}' is outside STAGES {stages}; add its stage to STAGES")
        out[key] = yaml.safe_load(value)
    return out


def nested(items: dict[str, Any]) -> dict[str, Any]:
    """{'a.b': 1} -> {'a': {'b': 1}}: flatten's inverse."""
    out: dict[str, Any] = {}
    for key, value in items.items():
        *parents, last = key.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
        node[last] = value
    return out


def check_only(only: list[str] | None, stages: list[str] | None) -> None:
    """`ONLY="…"` of `make quality`: stages of STAGES that alone rerun (`dvc exp run -s`), on the tier outputs of
    the other STAGES the workspace already holds from an earlier `make quality STAGES=…` (e.g. the evaluation
    again on trained models)."""
    if only and (stages is None or not set(only) <= set(stages)):
        raise LangvideoError(f"ONLY: {only} must be stages of STAGES {stages or []}; name them in STAGES too")


def tier_args(tier: Path, params: Path = Path("params.yaml"), stages: list[str] | None = None,
              sets: list[str] | None = None, only: list[str] | None = None) -> str:
    """The `-S ++key=value` words that apply a tier file to `dvc exp run`, shell-quoted (for xargs); with
    `stages`, only the sections of those stages (a stage's section bears its name), so a quality run of one
    stage group uses the fixture outputs of the stages above it (docs/design.md §2); `sets` (key=value) go on
    top: a stated subset of the tier, e.g. fewer evaluation rows, which keep-results records in its command;
    `only` (check_only) is checked here, before the run."""
    from pipeline.params import Params, load_all_params

    check_only(only, stages)
    if stages is not None:
        unknown = sorted(set(stages) - set(_stage_names()))
        if unknown:
            raise LangvideoError(f"STAGES: unknown stage(s) {unknown}; dvc.yaml has {_stage_names()}")
    extra = parse_sets(sets or [], stages)
    load_all_params(params, tier)  # validate the merged params before DVC sees them
    if extra:
        parse_params(merge(merge(read_yaml(params), read_yaml(tier)), nested(extra)), Params, f"{tier} + SET")
    items = flatten(read_yaml(tier))
    if stages is not None:
        items = {k: v for k, v in items.items() if k.split(".")[0] in stages}
    items.update(extra)
    # values are written as JSON, which DVC parses as YAML; `++` (Hydra: add or override) also sets the keys
    # that params.yaml leaves at their defaults
    return " ".join(f"-S {shlex.quote(f'++{k}={json.dumps(v)}')}" for k, v in items.items())


def _owned(stages: list[str] | None, dvc_yaml: Path = Path("dvc.yaml")) -> set[str] | None:
    """The report names of `stages`: each stage's own, and those its dvc.yaml outs and metrics put under reports/
    (eval_metaworld writes metaworld.*); None: every report."""
    if stages is None:
        return None
    names = set(stages)
    body = yaml.safe_load(dvc_yaml.read_text()).get("stages", {}) if dvc_yaml.is_file() else {}
    for stage in stages:
        for entry in body.get(stage, {}).get("outs", []) + body.get(stage, {}).get("metrics", []):
            parts = Path(next(iter(entry)) if isinstance(entry, dict) else entry).parts
            if parts[:1] == ("reports",) and len(parts) >= 2:
                names.add(Path(parts[2] if parts[1] in ("plots", "train", "timings") and len(parts) > 2
                               else parts[1]).stem)
    return names


SUBFOLDERS = ("plots", "timings", "train", "outcomes")  # under reports/: figures, wall times and speeds, training
# curves, per-item outcomes


def _ours(path: Path, owned: set[str] | None) -> bool:
    """Whether a report file or folder belongs to the stages that ran (all when owned is None)."""
    return owned is None or path.stem in owned


def keep_results(tier: str, reports_dir: Path, dest: Path, stages: list[str] | None = None,
                 sets: list[str] | None = None, only: list[str] | None = None) -> list[Path]:
    """Copy the reports (of `stages` only, when given) to dest with provenance.json. A stage's kept files are
    replaced whole: its reports, and its plots/, timings/ and train/ entries, so no file of an earlier run of it
    stays behind; the other stages' kept results are left as they are. provenance.json holds one entry per stage,
    written only when a run keeps that stage: its commit, command and the tier every other stage ran at in it.
    `only` (check_only): the run reran those stages alone, so only they are kept."""
    check_only(only, stages)
    # `dvc exp run -S` itself rewrites params.yaml, dvc.lock and the reports: only other edits make it dirty;
    # checked before copying, so the kept results themselves never count
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)params.yaml",
                      ":(exclude)dvc.lock", ":(exclude)reports", f":(exclude){dest}"))
    ran = only or stages  # the stages whose reports this run made
    owned = _owned(ran)
    files = sorted(p for p in reports_dir.glob("*") if p.suffix in {".json", ".md"} and _ours(p, owned))
    if not files:
        raise LangvideoError(f"{reports_dir}: no reports to keep; run the pipeline first (make {tier})")
    dest.mkdir(parents=True, exist_ok=True)
    names = _stage_names() if Path("dvc.yaml").is_file() else stages or []
    replaced = _owned(ran if ran is not None else names)  # stage reports only: claims.md and the like stay
    for old in [*dest.glob("*.json"), *dest.glob("*.md"), *(i for sub in SUBFOLDERS for i in (dest / sub).glob("*"))]:
        if old.name != "provenance.json" and _ours(old, replaced):
            shutil.rmtree(old) if old.is_dir() else old.unlink()  # the stage's earlier kept files, whole
    kept = [Path(shutil.copy2(p, dest / p.name)) for p in files]
    for sub in SUBFOLDERS:  # figures, wall times and speeds, training curves
        for item in sorted((reports_dir / sub).glob("*")) if (reports_dir / sub).is_dir() else []:
            if not _ours(item, owned):
                continue
            if item.is_dir():
                shutil.copytree(item, dest / sub / item.name)
            else:
                (dest / sub).mkdir(parents=True, exist_ok=True)
                shutil.copy2(item, dest / sub / item.name)
    commit = _git("rev-parse", "HEAD")
    previous = json.loads((dest / "provenance.json").read_text()) if (dest / "provenance.json").is_file() else {}
    ran = names if ran is None else ran
    before = previous.get("stages") or {  # an older provenance.json: one run made every kept report
        s: {"commit": previous["commit"], "command": previous.get("command", "")}
        for s in names if previous and (dest / f"{s}.json").is_file()}
    command = (f"make {tier}" + (f' STAGES="{" ".join(stages)}"' if stages else "")
               + (f" SET={shlex.quote(' '.join(sets))}" if sets else "")
               + (f' ONLY="{" ".join(only)}"' if only else ""))
    run = {"commit": commit, "dirty": dirty, "command": command, "argv": sys.argv,
           "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
           # the tier each stage's outputs were made at in this run: a STAGES run reuses the fixture outputs of
           # the stages above it
           "stage_tiers": {s: tier if s in (stages or names) else "fixture" for s in names}}
    write_json(dest / "provenance.json", {
        "tier": tier,
        "overrides": f"configs/{tier}.yaml",
        "stages": {**before, **{s: run for s in ran}},  # the run each kept report of results/<tier>/ comes from
        "last_run": run,
    })
    print(f"kept {len(kept)} reports in {dest}")
    return kept
