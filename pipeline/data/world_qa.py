"""The language of the shapes world (docs/design.md §5): its vocabulary, captions and question-answer items.

Every QA item has exactly 5 candidates, and the answer's position is uniform, drawn from the video seed.
"""

from __future__ import annotations

from itertools import combinations
from typing import Any

import numpy as np

from pipeline.data.world_spec import CATEGORIES, COLORS, VideoSpec

MOTIONS = ("move left", "move right", "move up", "move down", "grow", "shrink", "rotate", "stay", "swap",
           "appear", "disappear")  # the motion programs = action labels
# each motion's typical actor (world.typical_actor): motion i's colour i mod 6 and shape (i + i // 6) mod 6, eleven
# distinct pairs; rotate's is a square, since a turning circle shows only by its texture
TYPICAL_ACTORS = {m: (list(COLORS)[i % len(COLORS)], CATEGORIES[(i + i // len(COLORS)) % len(CATEGORIES)])
                  for i, m in enumerate(MOTIONS)}
CAPTION_VERBS = {
    "move left": "moves to the left", "move right": "moves to the right", "move up": "moves up",
    "move down": "moves down", "grow": "grows", "shrink": "shrinks", "rotate": "rotates",
    "stay": "stays still", "appear": "appears", "disappear": "disappears",
}
SPATIAL_WORDS = ("left", "right", "above", "below", "in front")
NUM_CANDIDATES = 5
SEPARATION = 0.25  # a spatial question needs the two centres this share of the width apart in every frame


def _a(name: str) -> str:
    return f"an {name}" if name[0] in "aeiou" else f"a {name}"


def caption(spec: VideoSpec) -> str:
    """E.g. "a red circle moves to the left"; a swap names both objects."""
    actor = spec.objects[spec.actor]
    if spec.partner is not None:
        return f"{_a(actor.name)} and {_a(spec.objects[spec.partner].name)} swap places"
    return f"{_a(actor.name)} {CAPTION_VERBS[spec.motion]}"


def _item(rng: np.random.Generator, video_id: str, question: str, answer: str,
          pool: list[str] | tuple[str, ...], qtype: str) -> dict[str, Any]:
    """Four distractors from `pool`, with the answer inserted at a uniformly random position."""
    others = [c for c in pool if c != answer]
    distractors = [str(c) for c in rng.choice(others, NUM_CANDIDATES - 1, replace=False)]
    idx = int(rng.integers(NUM_CANDIDATES))
    candidates = distractors[:idx] + [answer] + distractors[idx:]
    return {"video_id": video_id, "question": question, "candidates": candidates, "answer_idx": idx,
            "qtype": qtype}


def _spatial(rng: np.random.Generator, spec: VideoSpec, visible: np.ndarray) -> dict[str, Any] | None:
    """Left/right of the first pair (in random order) whose centres stay clearly apart while both are seen."""
    width = spec.background.shape[1]
    pairs = list(combinations(spec.objects, 2))
    for i in rng.permutation(len(pairs)):
        a, b = pairs[i] if rng.random() < 0.5 else pairs[i][::-1]
        both = visible[:, a.object_id] & visible[:, b.object_id]
        if not both.any():
            continue
        dx = b.centre[both, 0] - a.centre[both, 0]
        if (np.abs(dx) >= SEPARATION * width).all() and len(set(np.sign(dx))) == 1:
            answer = "left" if dx[0] > 0 else "right"
            return _item(rng, spec.video_id, f"Is the {a.name} to the left or to the right of the {b.name}?",
                         answer, SPATIAL_WORDS, "spatial")
    return None


def make_qa(spec: VideoSpec, visible: np.ndarray) -> list[dict[str, Any]]:
    """Motion, static, spatial and presence questions of one video; `visible` is (T, num_objects) bool."""
    rng = np.random.default_rng([spec.seed, 1])  # a stream of its own, so QA changes never move the video
    seen = [o for o in spec.objects if visible[:, o.object_id].any()]
    actor = spec.objects[spec.actor]
    rows = [_item(rng, spec.video_id, f"What is the {actor.name} doing?", spec.motion, MOTIONS, "motion")]
    if seen:
        obj = seen[rng.integers(len(seen))]
        rows.append(_item(rng, spec.video_id, f"What shape is the {obj.color} object?", obj.category,
                          CATEGORIES, "static"))
        obj = seen[rng.integers(len(seen))]
        rows.append(_item(rng, spec.video_id, f"What color is the {obj.category}?", obj.color, list(COLORS),
                          "static"))
        present = {o.name for o in spec.objects}
        absent = [f"{c} {k}" for k in CATEGORIES for c in COLORS if f"{c} {k}" not in present]
        obj = seen[rng.integers(len(seen))]
        rows.append(_item(rng, spec.video_id, "Which of these objects is in the video?", obj.name, absent,
                          "presence"))
    spatial = _spatial(rng, spec, visible)
    return rows + ([spatial] if spatial else [])
