"""MVU on any video file, with the same tools and model as stage mvu (OpenCV decoding, the captioner on uniform
frames, the detector and tracker, likelihood selection by the V-LLM): `langvideo ask VIDEO --question Q --option A
--option B …` for one question, `langvideo mvu-benchmark` for EgoSchema / NExT-QA through pipeline/mvu/adapters.py."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.boxes.detect import ColourShapeDetector, OwlViTDetector
from pipeline.data.videos import uniform_frames
from pipeline.errors import ArtifactError, ConfigError
from pipeline.likelihood import likelihood_scores_vlm
from pipeline.mvu.extract import Timer, caption_objects, tool_modalities
from pipeline.mvu.params import MVUConfig
from pipeline.mvu.questions import Question
from pipeline.mvu.rows import ROWS, Context, row_input
from pipeline.mvu.tracker import Tracker
from pipeline.mvu.vlm import captioner as captioner_of
from pipeline.mvu.vlm import frames_to_pixels, load_vlm
from pipeline.train.device import resolve_device

FRAMES, SIZE = 16, 64  # the uniform frames a video is read as, and their side
# the rows a bare video can feed: no ground truth, no other video, the given options, the answering model
ASK_ROWS = tuple(k for k, r in ROWS.items() if r.source == "tools" and r.image != "other" and r.form != "nway"
                 and not r.base)


def check_question(question: str, options: Sequence[str], row: str) -> None:
    """One error line for an empty question, fewer than two (non-empty) options or a row a bare video cannot feed."""
    if not question.strip():
        raise ConfigError("ask: the question is empty; pass --question 'What is the red circle doing?'")
    if len(options) < 2 or any(not o.strip() for o in options):
        raise ConfigError(f"ask: {len(options)} option(s) given, some may be empty; pass two or more non-empty "
                          "--option values")
    if row not in ASK_ROWS:
        raise ConfigError(f"ask: row {row!r} cannot run on a bare video; use one of {', '.join(ASK_ROWS)}")


def read_video(video: Path, frames: int = FRAMES, size: int = SIZE) -> np.ndarray:
    """`frames` uniform frames of a video file (T, size, size, 3) uint8; a missing or undecodable file is one error
    line, cheap enough to run before any model loads."""
    from pipeline.data.adapters import sample_frames

    # FFmpeg's own error lines ("moov atom not found") would precede ours; OpenCV reads this at its first capture
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "8")  # AV_LOG_FATAL
    if not Path(video).is_file():
        raise ArtifactError(f"{video}: no such video file; pass a video file OpenCV decodes")
    return sample_frames(Path(video), frames, size)


class VideoAnswerer:
    """The tools and the answering V-LLM, loaded once: context(video) runs the tools on one video, answer() scores
    a question's options under one row."""

    def __init__(self, cfg: MVUConfig, model: Path = Path("models/mvu/seed0"), captioner: Path | None = None,
                 frames: int = FRAMES, size: int = SIZE, device: str = "auto") -> None:
        self.cfg, self.frames, self.size = cfg, frames, size
        dev = resolve_device(device)
        # a LocVLM folder, or a LLaVA checkpoint folder as the paper preset gives
        self.vlm = load_vlm(model, cfg.max_positions, dev).eval()
        self.captioner = captioner_of(load_vlm(captioner or Path("models/locvlm") / cfg.vlm, cfg.max_positions,
                                               dev).eval())
        t = cfg.tools
        self.detector = OwlViTDetector(t.owlvit_dir, str(dev)) if t.detector == "owlvit" else ColourShapeDetector()
        self.tracker = Tracker(t.feature_weight, t.iou_weight, t.max_cost, t.max_age)

    def context(self, video: Path) -> Context:
        return self.clip_context(read_video(video, self.frames, self.size))

    def clip_context(self, clip: np.ndarray) -> Context:
        """The tools on one clip of uniform frames (T, S, S, 3) uint8."""
        names = caption_objects(self.captioner, clip[uniform_frames(len(clip), self.cfg.tools.caption_frames)])
        mods = tool_modalities(clip, names, self.detector, self.tracker, self.cfg.tools.detect_frames, Timer())
        return Context({"video": clip[len(clip) // 2]}, {"video": mods}, {"video": mods}, {"video": "video"})

    def answer(self, ctx: Context, question: str, options: Sequence[str], row: str = "omt") -> dict[str, Any]:
        """The chosen option, every option's mean cross-entropy (lower is likelier) and the text the row used."""
        check_question(question, options, row)
        frame, text, scored, _ = row_input(ROWS[row], Question("video", question, tuple(options), 0, "ask"), ctx)
        pixels = None if frame is None else frames_to_pixels(frame[None])
        scores = likelihood_scores_vlm(self.vlm, pixels, [text], [scored], reduction=self.cfg.likelihood)[0]
        choice = int(np.argmin(scores))
        mods = ctx.tools["video"]
        return {"choice": choice, "option": options[choice], "scores": scores, "row": row, "prompt": text,
                "goi": mods.goi, "osl": mods.osl, "omt": mods.omt}


def ask(video: Path, question: str, options: Sequence[str], cfg: MVUConfig, *, row: str = "omt",
        model: Path = Path("models/mvu/seed0"), captioner: Path | None = None, device: str = "auto"
        ) -> dict[str, Any]:
    """One question about one video (the question, the options and the video are checked before any model loads)."""
    check_question(question, options, row)
    clip = read_video(video)
    answerer = VideoAnswerer(cfg, model, captioner, device=device)
    return answerer.answer(answerer.clip_context(clip), question, options, row)


def answer_benchmark(items: Sequence[Any], answerer: VideoAnswerer, row: str = "omt") -> dict[str, int]:
    """qid -> chosen option of every QAItem (pipeline/mvu/adapters.py), each video's tools run once."""
    contexts: dict[Path, Context] = {}
    out = {}
    for it in items:
        if it.video not in contexts:
            contexts[it.video] = answerer.context(it.video)
        out[it.qid] = answerer.answer(contexts[it.video], it.question, it.candidates, row)["choice"]
    return out
