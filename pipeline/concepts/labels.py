"""The fixture's action labels and the prompts of thesis §3.2.6 and §3.5.1, as exact strings."""

from __future__ import annotations

import re

from pipeline.data.world_qa import CAPTION_VERBS, MOTIONS, TYPICAL_ACTORS

# §3.5.1, quoted exactly: the two prompts whose answers make an action's description vector
DESCRIPTION_PROMPTS = (
    "Give 4 different descriptions for the phrase: {category}?",
    "List visual objects or characteristics usually seen with the action: {category}?",
)
# §3.2.6 (LSS-B) gives no exact wording: "categorize all common human actions / activities into 20 groups",
# then "at least 100 visually diverse action categories" per group; these are our phrasings of the two asks
GROUPS_PROMPT = "Categorize all common {domain} into {groups} groups. Answer with one group name per line."
GROUP_LABELS_PROMPT = ("Generate at least {per_group} visually diverse action categories for the group: {group}. "
                       "Answer with one action category per line.")


def world_action_label(motion: str) -> str:
    """A shapes-world motion program as an action label, e.g. "move left" -> "a shape that moves to the left"."""
    if motion == "swap":
        return "two shapes that swap places"
    return f"a shape that {CAPTION_VERBS[motion]}"


def world_action_labels() -> list[str]:
    """The downstream classes of the shapes world, in MOTIONS order."""
    return [world_action_label(m) for m in MOTIONS]


def world_typical_label(motion: str) -> str:
    """A motion named with its typical actor (world.typical_actor), e.g. "move left" -> "a red circle that moves to
    the left": a label that appearance partly shows, as "ride horse" does in HMDB-51."""
    colour, shape = TYPICAL_ACTORS[motion]
    actor = f"{'an' if colour[0] in 'aeiou' else 'a'} {colour} {shape}"
    if motion == "swap":
        return f"{actor} that swaps places with another shape"
    return f"{actor} that {CAPTION_VERBS[motion]}"


def world_typical_labels() -> list[str]:
    """The typical-actor label set, in MOTIONS order (the same classes as world_action_labels)."""
    return [world_typical_label(m) for m in MOTIONS]


def description_prompts(label: str) -> list[str]:
    return [p.format(category=label) for p in DESCRIPTION_PROMPTS]


_MOTION_TAIL = re.compile("|".join(sorted((re.escape(" " + v) for v in CAPTION_VERBS.values()), key=len,
                                          reverse=True)) + r"$")


def static_scene_caption(caption: str) -> str:
    """The world caption of the actor with every motion word removed: "a red circle moves up" -> "a red circle";
    a swap caption keeps its first object."""
    if caption.endswith(" swap places"):
        return caption.removesuffix(" swap places").split(" and ")[0]
    stripped = _MOTION_TAIL.sub("", caption)
    if stripped == caption:
        raise ValueError(f"caption {caption!r} ends in no motion phrase of the shapes world")
    return stripped


def answer_lines(answer: str) -> list[str]:
    """An LLM answer as a list of items: one per line, list markers ("1.", "-", "*") and blank lines dropped."""
    items = [re.sub(r"^\s*(?:[-*•]|\d+[.)])\s*", "", line).strip() for line in answer.splitlines()]
    return [item for item in items if item]
