"""The `langvideo` command: every stage command of pipeline/commands, plus the tier tools (docs/design.md §4).

Every stage command reads params.yaml (or --params), validates what it reads, and calls the stage function of
its package. Bad input ends with one `error:` line and exit code 2.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from pathlib import Path
from typing import Annotated

import typer

import pipeline.commands
import pipeline.use
from pipeline.commands import ReportsOpt, clean_errors
from pipeline.config import SECTION_NAMES

app = typer.Typer(help="langvideo: the LSS, LocVLM, MVU and LangToMo pipeline.", no_args_is_help=True,
                  pretty_exceptions_enable=False, add_completion=False)


def _stage_order(name: str) -> int:
    return SECTION_NAMES.index(name) if name in SECTION_NAMES else len(SECTION_NAMES)


for _name in sorted((m.name for m in pkgutil.iter_modules(pipeline.commands.__path__)), key=_stage_order):
    app.command(_name)(importlib.import_module(f"pipeline.commands.{_name}").command)

# the inference commands (pipeline/use): a user's own input through a trained model
for _name in sorted(m.name for m in pkgutil.iter_modules(pipeline.use.__path__) if m.name != "files"):
    app.command(_name)(importlib.import_module(f"pipeline.use.{_name}").command)


@app.command("tier-args")
@clean_errors
def tier_args(
    tier: Annotated[Path, typer.Argument(help="tier file, e.g. configs/quality.yaml")],
    stages: Annotated[str, typer.Option(help="only these stages' sections, e.g. 'concepts itp lss' (default: all)")]
    = "",
    set_: Annotated[str, typer.Option("--set", help="key=value words on top of the tier, e.g. "
                                      "'eval_metaworld.seeds=1' (a stated subset)")] = "",
    only: Annotated[str, typer.Option(help="stages of --stages that alone rerun, on the tier outputs of the others "
                                      "already in the workspace")] = "",
) -> None:
    """Print the `-S ++key=value` arguments that apply a tier file to `dvc exp run` (pipe them through xargs)."""
    from pipeline.tiers import tier_args as args

    typer.echo(args(tier, stages=stages.split() or None, sets=set_.split(), only=only.split()))


@app.command("keep-results")
@clean_errors
def keep_results(
    tier: Annotated[str, typer.Argument(help="tier name, e.g. quality")],
    reports: ReportsOpt = Path("reports"),
    stages: Annotated[str, typer.Option(help="the stages that ran at this tier (default: all)")] = "",
    set_: Annotated[str, typer.Option("--set", help="the key=value words the run added to the tier")] = "",
    only: Annotated[str, typer.Option(help="the stages of --stages that alone reran (only they are kept)")] = "",
) -> None:
    """Copy reports/*.json and *.md to results/<tier>/ with the command and commit that made them."""
    from pipeline.tiers import keep_results as keep

    keep(tier, reports, Path("results") / tier, stages=stages.split() or None, sets=set_.split(),
         only=only.split())


@app.command("claims")
@clean_errors
def claims(
    check: Annotated[bool, typer.Option("--check", help="only say whether the generated files are stale")] = False,
    audit: Annotated[bool, typer.Option("--audit", help="recompute every committed claim from its outcome table "
                                        "(<tier>/outcomes/<stage>.parquet); exit 1 naming each mismatch")] = False,
) -> None:
    """Render results/quality/claims.md and the README's claims section from the committed reports' claims."""
    from pipeline.claims_pages import audit as audit_claims
    from pipeline.claims_pages import sync

    if audit:
        checked, problems = audit_claims(Path("."))
        for line in problems:
            typer.echo(f"error: {line}", err=True)
        if problems:
            raise typer.Exit(1)
        typer.echo(f"{checked} claims recomputed from their outcome tables: all match")
        return
    files = sync(Path("."), check)
    if check and files:
        typer.echo("error: stale, regenerate with `langvideo claims`: " + ", ".join(map(str, files)), err=True)
        raise typer.Exit(1)
    typer.echo("up to date" if check else "wrote " + (", ".join(map(str, files)) or "nothing (up to date)"))


@app.command("ask")
@clean_errors
def ask(
    video: Annotated[Path, typer.Argument(help="any video file OpenCV decodes")],
    question: Annotated[str, typer.Option("--question", help="the question")] = "",
    option: Annotated[list[str] | None, typer.Option("--option", help="a candidate answer (two or more)")] = None,
    row: Annotated[str, typer.Option(help="the MVU variant: just_llm, sf_vlm, goi, osl, omt, ls_naive")] = "omt",
    model: Annotated[Path, typer.Option(help="the answering V-LLM (stage mvu)")] = Path("models/mvu/seed0"),
    captioner: Annotated[Path | None, typer.Option(help="the captioner (default models/locvlm/<mvu.vlm>)")] = None,
    params: Annotated[Path, typer.Option("--params", help="params file (its mvu section: the tools)")] = Path(
        "params.yaml"),
    device: Annotated[str, typer.Option(help="auto (CUDA when present), cpu, cuda or cuda:N")] = "auto",
) -> None:
    """MVU's answer to a multiple-choice question about a video: the chosen option, every option's score and the
    modality text it used (thesis chapter 5, likelihood selection)."""
    from pipeline.config import load_params
    from pipeline.mvu.ask import ask as run
    from pipeline.mvu.params import MVUParams

    cfg = load_params(params, MVUParams).mvu
    out = run(video, question, option or [], cfg, row=row, model=model, captioner=captioner, device=device)
    typer.echo(f"answer: {out['option']} (option {out['choice']})")
    typer.echo("scores (mean cross-entropy of each option, lower is likelier):")
    for k, (o, s) in enumerate(zip(option or [], out["scores"], strict=True)):
        typer.echo(f"  {k}  {s:.4f}  {o}")
    typer.echo(f"row {row}: GOI {out['goi']}; OSL {out['osl']}; OMT {out['omt']}")
    typer.echo(f"prompt: {out['prompt']}")


@app.command("mvu-benchmark")
@clean_errors
def mvu_benchmark(
    dataset: Annotated[str, typer.Argument(help="egoschema or nextqa")],
    root: Annotated[Path, typer.Argument(help="the dataset's folder in its public layout")],
    split: Annotated[str, typer.Option(help="NExT-QA split: val or test")] = "val",
    full: Annotated[bool, typer.Option("--full", help="EgoSchema: every question (no public answers: write "
                                                      "--submission for the evaluation server)")] = False,
    submission: Annotated[Path | None, typer.Option(help="EgoSchema: the q_uid,answer CSV to write")] = None,
    row: Annotated[str, typer.Option(help="the MVU variant: just_llm, sf_vlm, goi, osl, omt, ls_naive")] = "omt",
    model: Annotated[Path, typer.Option(help="the answering V-LLM (stage mvu, or a LLaVA folder)")] = Path(
        "models/mvu/seed0"),
    captioner: Annotated[Path | None, typer.Option(help="the captioner (default models/locvlm/<mvu.vlm>)")] = None,
    out: Annotated[Path, typer.Option(help="JSON of the accuracy by question type and every prediction")] = Path(
        "reports/mvu_benchmark.json"),
    params: Annotated[Path, typer.Option("--params", help="params file (its mvu section: the tools)")] = Path(
        "params.yaml"),
) -> None:
    """MVU on EgoSchema (Table 5.2) or NExT-QA (Table 5.3, causal / temporal / descriptive) from their on-disk
    layouts: per-type accuracy where answers are public, EgoSchema's submission file otherwise."""
    from pipeline.config import load_params
    from pipeline.errors import ConfigError
    from pipeline.io import write_json
    from pipeline.mvu.adapters import accuracy_by_qtype, read_egoschema, read_nextqa, write_egoschema_submission
    from pipeline.mvu.ask import VideoAnswerer, answer_benchmark, check_question
    from pipeline.mvu.params import MVUParams

    if dataset not in ("egoschema", "nextqa"):
        raise ConfigError(f"mvu-benchmark: unknown dataset {dataset!r}; use egoschema or nextqa")
    items = read_egoschema(root, subset=not full) if dataset == "egoschema" else read_nextqa(root, split)
    check_question("?", ["a", "b"], row)
    predictions = answer_benchmark(items, VideoAnswerer(load_params(params, MVUParams).mvu, model, captioner), row)
    answered = [it for it in items if it.answer_idx is not None]
    result = {"dataset": dataset, "split": "full" if full else ("subset" if dataset == "egoschema" else split),
              "row": row, "questions": len(items), "predictions": predictions,
              "accuracy": accuracy_by_qtype(answered, predictions) if answered else None}
    write_json(out, result)
    if submission is not None:
        write_egoschema_submission(submission, predictions)
    acc = result["accuracy"]
    typer.echo(f"{dataset}: {len(items)} questions, row {row}; " + (
        ", ".join(f"{k} {v['accuracy']:.3f} (n {v['n']})" for k, v in acc.items()) if acc else "no public answers")
        + f" -> {out}")


@app.command("concept-vocab")
@clean_errors
def concept_vocab(
    kinetics: Annotated[Path, typer.Option(help="Kinetics-400 annotation CSV (label column) or label list")],
    ucf101_splits: Annotated[Path, typer.Option(help="UCF-101 ucfTrainTestlist/ (classInd.txt)")],
    hmdb51_splits: Annotated[Path, typer.Option(help="HMDB-51 testTrainMulti_7030_splits/")],
    out: Annotated[Path, typer.Option(help="labels file to write (concepts.vocab)")] = Path(
        "data/paper/concept_vocab.json"),
    wordnet: Annotated[Path, typer.Option(help="WordNet 3.0 database folder")] = Path("/usr/share/wordnet"),
    words: Annotated[int, typer.Option(help="most common nouns, and as many verbs (Table 3.5: 1000)")] = 1000,
    sentences: Annotated[int, typer.Option(help="WordNet verb example sentences (Table 3.5: 10000)")] = 10000,
) -> None:
    """Write the paper-scale labels file of stage `concepts` from the datasets' label lists and WordNet."""
    from pipeline.concepts.vocab import build_vocab, write_vocab

    vocab = build_vocab(kinetics, ucf101_splits, hmdb51_splits, wordnet, words, sentences)
    write_vocab(vocab, out)
    typer.echo(f"{out}: " + ", ".join(f"{len(v)} {k}" for k, v in vocab.items()))


def main() -> None:
    app(prog_name="langvideo")


if __name__ == "__main__":
    sys.exit(main())
