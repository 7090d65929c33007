"""`langvideo locate`: where LocVLM puts a named object in an image or a video (LocPred, §4.5.2), or with --describe
what it says is in a box (RevLoc, §4.3.6); the model, question templates, codec and generation of stage locvlm."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from pipeline.commands import clean_errors

NAME = "locate"


def _check_model(folder: Path) -> None:
    """A LocVLM folder as stage locvlm writes one (fixture or LLaVA tier), checked before any weights load."""
    from pipeline.errors import ArtifactError
    from pipeline.locvlm.modeling_locvlm import CONFIG

    fix = "give --model a folder stage locvlm wrote (models/locvlm/<baseline | locvlm | vid_b | vid_b_plus>)"
    if not folder.is_dir():
        raise ArtifactError(f"{folder}: no such model folder; run `make repro` (stage locvlm) or {fix}")
    try:
        config = json.loads((folder / CONFIG).read_text())
    except FileNotFoundError:
        raise ArtifactError(f"{folder}: not a LocVLM model folder (no {CONFIG}); {fix}") from None
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"{folder / CONFIG}: unreadable ({type(exc).__name__}); {fix}") from None
    if not isinstance(config, dict) or config.get("kind") not in ("fixture", "llava"):
        raise ArtifactError(f"{folder / CONFIG}: not a LocVLM config (no kind fixture | llava); {fix}")


def _px(values: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in values) + ")"


@clean_errors
def command(
    image_or_video: Annotated[Path, typer.Argument(help="an image (PNG, JPEG …: one frame) or a video "
                                         "OpenCV decodes (its uniform frames pooled, as stage locvlm's video "
                                         "models read one)")],
    object_: Annotated[str, typer.Option("--object", help="the object to find, in words, e.g. 'red circle' "
                                         "(LocPred)")] = "",
    describe: Annotated[str, typer.Option("--describe", metavar="BOX", help="instead of --object: describe what "
                                          "is in this box, x1,y1,x2,y2 in pixels of the frame, e.g. '10,20,40,50' "
                                          "(RevLoc)")] = "",
    model: Annotated[Path, typer.Option(help="a LocVLM folder as stage locvlm writes it (models/locvlm/<baseline | "
                                        "locvlm | vid_b | vid_b_plus>; vid_b_plus is the one trained on videos) "
                                        "or a LLaVA-tier one")] = Path("models/locvlm/locvlm"),
    params: Annotated[Path, typer.Option("--params", help="params file the model was trained with: its locvlm "
                                         "section gives the codec, bins, box / point form, video frames and "
                                         "answer length; its world section the frame side")] = Path("params.yaml"),
    out: Annotated[Path | None, typer.Option(help="PNG to write: the frame (a video's middle one) with the box or "
                                             "point drawn (none when the answer does not parse); replaces only a "
                                             "file this command wrote")] = None,
    wording: Annotated[int, typer.Option(help="which of the stage's question templates to ask: 0-4 for LocPred, "
                                         "0-2 for RevLoc (pipeline/locvlm/templates.py)")] = 0,
    device: Annotated[str, typer.Option(help="auto (CUDA when present), cpu, cuda or cuda:N")] = "auto",
) -> None:
    """LocVLM's box for an object in an image or video (its answer as the codec's text and in pixels, drawn with
    --out), or with --describe BOX its description of a region (thesis §4.5.2, §4.3.6)."""
    from pipeline.errors import ConfigError
    from pipeline.locvlm.templates import LOC_QUESTIONS, NEGPRED_TARGET, REVLOC_QUESTIONS
    from pipeline.use.files import check_output, read_frames

    # every check before any model loads: the input, the question, the model folder, the params, the output
    frames = read_frames(image_or_video)
    height, width = frames.shape[1:3]
    if describe and object_:
        raise ConfigError("locate: give --object (where is it?) or --describe BOX (what is there?), not both")
    templates = REVLOC_QUESTIONS if describe else LOC_QUESTIONS
    if not describe and not object_.strip():
        raise ConfigError("locate: the object name is empty; pass --object 'red circle' (or --describe x1,y1,x2,y2)")
    if not 0 <= wording < len(templates):
        raise ConfigError(f"locate: --wording {wording}; {'RevLoc' if describe else 'LocPred'} has "
                          f"{len(templates)} question templates, 0-{len(templates) - 1}")
    from pipeline.locvlm.locate import (
        describe_question,
        draw,
        load_settings,
        locate_question,
        model_pixels,
        parse_box,
        pooled_frames,
        read_location,
    )

    box = parse_box(describe, width, height) if describe else None
    _check_model(model)
    settings = load_settings(params)
    if out is not None:
        check_output(out, NAME)
    from pipeline.train.device import resolve_device

    dev = resolve_device(device)

    from pipeline.locvlm.modeling_locvlm import LocVLM

    vlm = LocVLM.from_pretrained(model).to(dev).eval()
    shown = len(frames) // 2  # a video's box is drawn on its middle frame
    if len(frames) > 1:
        typer.echo(f"video: {len(frames)} frames of {width} × {height}; frames "
                   f"{', '.join(map(str, pooled_frames(len(frames), settings)))} pooled (locvlm.video.frames "
                   f"{settings.frames}); drawn on frame {shown}")
    if box is not None:
        question, loc = describe_question(box, width, height, settings, wording)
        typer.echo(f"box: {_px(box)} px on the {width} × {height} frame = {loc} ({settings.codec}, "
                   f"{settings.bins} bins, {settings.form})")
    else:
        question = locate_question(object_.strip(), settings, wording)
    answer = vlm.generate(model_pixels(frames, settings), [question], settings.max_new_tokens)[0]
    typer.echo(f"question: {question}")
    typer.echo(f"answer: {answer}")
    coords = box
    if box is None:
        found = read_location(answer, width, height, settings)
        coords = found.coords
        if coords is None:
            why = "the model says the object is absent" if answer.startswith(NEGPRED_TARGET) else found.error
            typer.echo(f"no {settings.form}: the answer does not parse ({why})")
        else:
            names = "x1, y1, x2, y2" if settings.form == "box" else "cx, cy"
            typer.echo(f"{settings.form}: {found.text} ({settings.codec}, {settings.bins} bins) = {names} "
                       f"{_px(coords)} px on the {width} × {height} frame")
    if out is not None:  # an unparsable answer: the frame alone, so no earlier run's box is left standing
        from pipeline.flow.viz import write_png
        from pipeline.use.files import output_file

        with output_file(out, NAME) as tmp:
            write_png(tmp, frames[shown] if coords is None else draw(frames[shown], coords))
        typer.echo(f"wrote {out}" + (" (no box drawn)" if coords is None else ""))
