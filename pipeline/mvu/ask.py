"""`langvideo ask VIDEO --question Q --option A --option B …`: MVU's answer for any video file, with the same tools
and model as stage mvu (OpenCV decoding, the captioner on uniform frames, the detector and tracker, likelihood
selection by the fine-tuned V-LLM)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.boxes.detect import ColourShapeDetector, OwlViTDetector
from pipeline.boxes.stage import uniform_frames
from pipeline.errors import ConfigError
from pipeline.locvlm.data import CAPTION_QUESTION
from pipeline.mvu.extract import Timer, caption_objects, tool_modalities
from pipeline.mvu.likelihood import likelihood_scores_vlm
from pipeline.mvu.params import MVUConfig
from pipeline.mvu.stage import ROWS, Context, Question, row_input
from pipeline.mvu.templates import PAPER_CAPTIONER_PROMPT
from pipeline.mvu.tracker import Tracker
from pipeline.mvu.vlm import Captioner, frames_to_pixels, load_vlm

# the rows a bare video can feed: no ground truth, no other video, the given options, the fine-tuned model
ASK_ROWS = tuple(k for k, r in ROWS.items() if r.source == "tools" and r.image != "other" and r.form != "nway"
                 and not r.base)


def ask(video: Path, question: str, options: Sequence[str], cfg: MVUConfig, *, row: str = "omt",
        model: Path = Path("models/mvu/seed0"), captioner: Path | None = None, frames: int = 16,
        size: int = 64) -> dict[str, Any]:
    """The chosen option, every option's mean cross-entropy (lower is likelier) and the text the row used."""
    from pipeline.data.adapters import sample_frames

    if not question.strip():
        raise ConfigError("ask: the question is empty; pass --question 'What is the red circle doing?'")
    if len(options) < 2 or any(not o.strip() for o in options):
        raise ConfigError(f"ask: {len(options)} option(s) given, some may be empty; pass two or more non-empty "
                          "--option values")
    if row not in ASK_ROWS:
        raise ConfigError(f"ask: row {row!r} cannot run on a bare video; use one of {', '.join(ASK_ROWS)}")
    clip = sample_frames(Path(video), frames, size)  # one error line for a missing or unreadable file
    vlm = load_vlm(model, cfg.max_positions)
    cap_vlm = load_vlm(captioner, cfg.max_positions) if captioner else load_vlm(Path("models/locvlm") / cfg.vlm,
                                                                                   cfg.max_positions)
    prompt = PAPER_CAPTIONER_PROMPT if cap_vlm.config.get("kind") == "llava" else CAPTION_QUESTION
    names = caption_objects(Captioner(cap_vlm, prompt), clip[uniform_frames(len(clip), cfg.tools.caption_frames)])
    detector = OwlViTDetector(cfg.tools.owlvit_dir) if cfg.tools.detector == "owlvit" else ColourShapeDetector()
    tracker = Tracker(cfg.tools.feature_weight, cfg.tools.iou_weight, cfg.tools.max_cost, cfg.tools.max_age)
    mods = tool_modalities(clip, names, detector, tracker, cfg.tools.detect_frames, Timer())
    ctx = Context({"video": clip[len(clip) // 2]}, {"video": mods}, {"video": mods}, {"video": "video"})
    frame, text, scored, _ = row_input(ROWS[row], Question("video", question, tuple(options), 0, "ask"), ctx)
    pixels = None if frame is None else frames_to_pixels(frame[None])
    scores = likelihood_scores_vlm(vlm.eval(), pixels, [text], [scored])[0]
    choice = int(np.argmin(scores))
    return {"choice": choice, "option": options[choice], "scores": scores, "row": row, "prompt": text,
            "goi": mods.goi, "osl": mods.osl, "omt": mods.omt}
