"""LocVLM on a user's own image or video (`langvideo locate`): LocPred's question about a named object, or RevLoc's
about a box (§4.5.2, §4.3.6), asked of the frame as stage locvlm's models see one — stretched to the world's frame
side, a video as its locvlm.video.frames uniform frames pooled (§4.5.4) — and the answer's coordinates read back by
the codec (§4.5.1) in the user's frame's own pixels (the codecs are relative to the frame, so no rescaling)."""

from __future__ import annotations

import random
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from pipeline.data.videos import WorldVideos, to_float, uniform_frames
from pipeline.errors import ConfigError
from pipeline.locvlm.codecs import LIST, decode_box, decode_point
from pipeline.locvlm.data import Item, pixels, video_pixels
from pipeline.locvlm.instructions import location_text
from pipeline.locvlm.templates import LOC_QUESTIONS, REVLOC_QUESTIONS, locpred

COLOUR = (255, 40, 40)  # RGB: the drawn box or point


@dataclass(frozen=True)
class Settings:
    """What the stage trained with, from params: the coordinate codec, its bins, box or point, the world's frame
    side (frames reach the model at it) and the frames a video is pooled over."""

    codec: str
    form: str
    bins: int
    side: int
    frames: int
    max_new_tokens: int


def load_settings(params: Path) -> Settings:
    """The locvlm and world sections of a params file, as stage locvlm reads them (bins null: the frame side)."""
    from pipeline.config import load_params
    from pipeline.locvlm.params import LocVLMWorldParams

    p = load_params(params, LocVLMWorldParams)
    cfg, side = p.locvlm, p.world.size
    return Settings(cfg.codec, cfg.form, cfg.bins_for(side), side, cfg.video.frames, cfg.max_new_tokens)


def model_view(frames: np.ndarray, side: int) -> np.ndarray:
    """(T, H, W, 3) uint8 -> (T, side, side, 3) uint8: the whole frame at the world's frame size (stretched, not
    cropped, so a box maps back to all of it), resized as the image tower resizes (bilinear, antialiased)."""
    if frames.shape[1:3] == (side, side):
        return frames
    x = F.interpolate(to_float(frames), size=(side, side), mode="bilinear", antialias=True)
    return (x.clamp(0, 1) * 255).round().to(torch.uint8).movedim(-3, -1).numpy()


def model_pixels(frames: np.ndarray, s: Settings) -> torch.Tensor:
    """The model's input: one frame (1, 3, side, side) as stage locvlm's `pixels`, or a video (1, n_f, 3, side, side)
    as its `video_pixels` (s.frames uniformly spaced frames, pooled inside the model)."""
    world = WorldVideos(["input"], [""], [""], model_view(frames, s.side)[None], [[[] for _ in frames]])
    if len(frames) == 1:
        return pixels(world, [Item(0, 0, "", "", "locpred")])
    return video_pixels(world, [Item(0, -1, "", "", "locpred")], s.frames)


def pooled_frames(count: int, s: Settings) -> list[int]:
    """The frame indices a video of `count` frames is pooled over (video_pixels' uniform spacing)."""
    return uniform_frames(count, s.frames)


def locate_question(category: str, s: Settings, wording: int = 0) -> str:
    """LocPred's question (§4.5.2) in the `wording`-th of its five templates."""
    return locpred(category, "", s.form, random.Random(0), LOC_QUESTIONS[wording])[0]


def describe_question(box: tuple[float, float, float, float], width: int, height: int, s: Settings,
                      wording: int = 0) -> tuple[str, str]:
    """RevLoc's question (§4.5.2, region description §4.3.6) about a box in pixels of a width × height frame, in
    the `wording`-th of its three templates, and the box as the codec's text (the point form: its centre)."""
    loc = location_text(box, width, height, s.codec, s.form, s.bins)
    return REVLOC_QUESTIONS[wording].format(loc=loc), loc


def parse_box(text: str, width: int, height: int) -> tuple[float, float, float, float]:
    """`x1,y1,x2,y2` in pixels (commas or spaces, brackets allowed) of a box inside a width × height frame."""
    parts = [p for p in re.split(r"[\s,]+", text.strip().strip("[]()").strip()) if p]
    try:
        x1, y1, x2, y2 = (float(p) for p in parts)
    except ValueError:
        raise ConfigError(f"--describe {text!r}: not a box; give x1,y1,x2,y2 in pixels, e.g. --describe "
                          f"'10,20,40,50'") from None
    if not (0 <= x1 < x2 <= width and 0 <= y1 < y2 <= height):
        raise ConfigError(f"--describe {text!r}: the box must lie inside the {width} × {height} frame with x1 < x2 "
                          f"and y1 < y2 (0 <= x <= {width}, 0 <= y <= {height})")
    return x1, y1, x2, y2


@dataclass(frozen=True)
class Location:
    """A LocPred answer read by the codec: its coordinate text and pixels (x1, y1, x2, y2) or (cx, cy), or why not."""

    answer: str
    text: str | None
    coords: tuple[float, ...] | None
    error: str | None


def read_location(answer: str, width: int, height: int, s: Settings) -> Location:
    """Decode an answer ("It is located at [..]") into pixels of a width × height frame; unparsable: the reason."""
    try:
        coords = decode_box(answer, width, height, s.codec, s.bins) if s.form == "box" else \
            decode_point(answer, width, height, s.codec, s.bins)
    except ValueError as exc:
        return Location(answer, None, None, str(exc))
    return Location(answer, f"[{LIST.findall(answer)[0]}]", tuple(coords), None)


def draw(frame: np.ndarray, coords: tuple[float, ...]) -> np.ndarray:
    """A copy of an RGB frame with a box (x1, y1, x2, y2: pixel edges) or a point (cx, cy) drawn on it."""
    out = np.ascontiguousarray(frame).copy()
    h, w = out.shape[:2]
    thick = max(1, round(min(h, w) / 160))
    if len(coords) == 4:
        x1, y1 = min(round(coords[0]), w - 1), min(round(coords[1]), h - 1)
        x2, y2 = max(round(coords[2]) - 1, x1), max(round(coords[3]) - 1, y1)  # the last pixel inside the edge
        cv2.rectangle(out, (x1, y1), (x2, y2), COLOUR, thick)
    else:
        size = max(5, round(min(h, w) / 16))
        cv2.drawMarker(out, (round(coords[0]), round(coords[1])), COLOUR, cv2.MARKER_CROSS, size, thick)
    return out
