"""`langvideo classify VIDEO --label … --label …`: LSS zero-shot classification of one video (thesis §3.3) by the
student video encoder stage lss saves, against the user's own class names, each given its probability."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from pipeline.commands import clean_errors

if TYPE_CHECKING:
    import numpy as np

COMMAND = "classify"


def read_labels(label: list[str], labels_file: Path | None) -> list[str]:
    """The class names of --label (repeated) or of --labels FILE (one a line), stripped, blank ones dropped; at least
    two, no two the same (ignoring case and spacing, which the text encoders ignore too)."""
    from pipeline.errors import ConfigError

    if label and labels_file is not None:
        raise ConfigError("classify: give the class names by --label (repeated) or by --labels FILE, not both")
    if labels_file is not None:
        try:
            lines = Path(labels_file).read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{labels_file}: cannot read the labels file ({type(exc).__name__}); give a UTF-8 "
                              "text file of class names, one a line") from None
        where = str(labels_file)
    else:
        lines, where = label, "--label"
    names = [s.strip() for s in lines if s.strip()]
    if len(names) < 2:
        raise ConfigError(f"{where}: {len(names)} class name(s); zero-shot classification needs two or more, e.g. "
                          "--label 'a person running' --label 'a person jumping'")
    seen: dict[str, str] = {}
    for name in names:
        key = " ".join(name.split()).casefold()
        if key in seen:
            raise ConfigError(f"{where}: class name {name!r} repeats {seen[key]!r}; give each class once")
        seen[key] = name
    return names


def read_clip(path: Path, count: int) -> np.ndarray:
    """(count, H, W, 3) uint8 RGB: the `count` uniformly spaced frames lss.evaluate.video_features takes from the
    whole video (the same indices), decoded in two passes so a long video is never held in memory; an image file
    (by its suffix) is its one frame repeated."""
    import cv2
    import numpy as np
    from tqdm import tqdm

    from pipeline.errors import ArtifactError
    from pipeline.use.files import IMAGE_SUFFIXES, read_image

    path = Path(path)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return np.stack([read_image(path)] * count)
    if not path.is_file():
        raise ArtifactError(f"{path}: video file not found; check the path")
    unreadable = f"{path}: cannot read as a video (corrupt or unsupported format); re-encode it, e.g. " \
                 "`ffmpeg -i IN -c:v libx264 OUT.mp4`"
    cap = cv2.VideoCapture(str(path))
    declared = max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), 0)
    with tqdm(total=2 * declared or None, desc=f"classify {path.name}", unit="frame", disable=None,
              leave=False) as bar:
        total = 0  # frames counted by decoding: a container's frame count can be wrong
        while cap.isOpened() and cap.grab():
            total += 1
            bar.update()
        cap.release()
        if total == 0:
            raise ArtifactError(unreadable)
        wanted = np.round(np.linspace(0, total - 1, count)).astype(int)  # video_features' own indices
        targets, picked = set(wanted.tolist()), {}
        cap = cv2.VideoCapture(str(path))
        for index in range(int(wanted[-1]) + 1):
            if not cap.grab():
                break
            bar.update()
            if index in targets:
                ok, bgr = cap.retrieve()
                if not ok:
                    break
                picked[index] = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        cap.release()
    if len(picked) != len(targets):
        raise ArtifactError(f"{path}: decoded {total} frames, then fewer on a second pass (corrupt); re-encode it")
    return np.stack([picked[int(i)] for i in wanted])


@clean_errors
def command(
    video: Annotated[Path, typer.Argument(help="a video file OpenCV decodes (an image file: one frame)")],
    label: Annotated[list[str] | None, typer.Option("--label", help="a class name, e.g. 'a person running'; "
                                                    "repeat it, two or more")] = None,
    labels: Annotated[Path | None, typer.Option("--labels", help="a UTF-8 text file of class names, one a line "
                                                "(blank lines skipped), instead of --label")] = None,
    model: Annotated[Path, typer.Option(help="the LSS video encoder folder (stage lss; or a paper-tier one)")] = Path(
        "models/lss"),
    params: Annotated[Path, typer.Option("--params", help="params file: concepts.prompt (the label prompt), "
                                         "lss.objective.logit_scale and lss.eval (frames, crops)")] = Path(
        "params.yaml"),
    device: Annotated[str, typer.Option(help="auto (CUDA when present), cpu, cuda or cuda:N")] = "auto",
    out: Annotated[Path | None, typer.Option(help="also write the labels and probabilities to this .json file "
                                             "(replaces only a file this command wrote)")] = None,
) -> None:
    """LSS zero-shot classification of a video (thesis §3.3): every class name in the label prompt, encoded by the
    tower's text encoder, scored against the student's video features (lss.eval's uniform frames × crops, averaged);
    prints each name's probability (softmax of the classifier's scores), highest first."""
    from pipeline.config import load_params
    from pipeline.errors import ConfigError
    from pipeline.lss.classify import read_encoder_config
    from pipeline.lss.params import LSSParams
    from pipeline.train.device import resolve_device
    from pipeline.use.files import check_output, output_file

    # every input checked before a model loads
    p = load_params(params, LSSParams)
    names = read_labels(label or [], labels)
    config = read_encoder_config(model)
    ev = p.lss.eval
    if ev.frames > config["frames"]:
        raise ConfigError(f"{params}: lss.eval.frames = {ev.frames} exceeds the {config['frames']} frames of "
                          f"{model}'s time embedding; lower lss.eval.frames")
    dev = resolve_device(device)
    if out is not None:
        if out.suffix.lower() != ".json":
            raise ConfigError(f"--out {out}: classify writes JSON; give a path ending in .json")
        check_output(out, COMMAND)
    clip = read_clip(video, ev.frames)

    from pipeline.io import write_json
    from pipeline.lss.classify import classifier_scale, label_classes, label_probabilities, load_video_encoder
    from pipeline.text import load_encoder

    encoder = load_video_encoder(model).to(dev)
    text = load_encoder(config["tower"]["text"])
    scale = classifier_scale(p.lss.objective, encoder.tower)
    probs = label_probabilities(encoder, clip, label_classes(text, p.concepts.prompt, names), scale, ev).tolist()
    ranked = sorted(zip(names, probs, strict=True), key=lambda x: -x[1])
    typer.echo(f"{video}: {len(names)} labels, {ev.frames} frames x {ev.crops} crops, logit scale {scale:.4g} "
               f"({model})")
    for name, prob in ranked:
        typer.echo(f"  {prob:.6f}  {name}")
    if out is not None:
        with output_file(out, COMMAND) as tmp:
            write_json(tmp, {"video": str(video), "model": str(model), "prompt": p.concepts.prompt,
                             "frames": ev.frames, "crops": ev.crops, "logit_scale": scale,
                             "labels": [{"label": n, "probability": q} for n, q in ranked]})
        typer.echo(f"-> {out}")
