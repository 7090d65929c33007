"""MVU's text (§5.3.3, §5.6.1, §5.6.6): the modality lists of Table 5.9, their templates of Table 5.8 and the
likelihood-selection prompt of Table 5.11, each an exact string (tests pin them).

Readings pinned where the thesis's typesetting is ambiguous:
- Table 5.8 is Python: its strings are concatenated as written, so the list follows the colon with no space;
  the OSL / OMT templates' line breaks are one space.
- Table 5.9: OSL items "{name} located at (x, y, area)" with ", " between the numbers, OMT items
  "{name} trajectory: (x,y,area)->(x,y,area)" with "," (the thesis's one spaced single-point example is read
  as the others); x, y rounded to 2 decimals, area to 3, printed as Python prints the rounded float.
- Table 5.11's garbled `task_prompt = "Question: {qs}" + ".join(prompt_list)` is read as
  f"Question: {qs} " + " ".join(prompt_list), and its three parts are joined by one space; the prompt ends at
  "… video is" and the scored candidate follows after one space: the listed string itself, "Response {i}:{c}"
  (as §5.6.9's "The correct response is b) table.").
"""

from __future__ import annotations

from collections.abc import Sequence

GOI_TEMPLATE = "Consider following objects in video to answer the question:"  # Table 5.8
OSL_TEMPLATE = "Consider following objects with spatial location as (x, y, area) coordinates in video to answer " \
               "the question:"
OMT_TEMPLATE = "Consider following objects moving along (x, y, area) trajectories in video to answer the question:"
NUMBER_WORDS = {2: "two", 3: "three", 4: "four", 5: "five", 6: "six", 7: "seven", 8: "eight", 9: "nine", 10: "ten",
                11: "eleven", 12: "twelve"}
SYSTEM_PROMPT = ("Considering given frames of a long video, select the most suitable response to the following "
                 "question from the {n} options provided.")  # Table 5.11 ("five" for its five options)
RESPONSE_TEMPLATE = "The correct response best answering the question about the given video is"
# ours: the N-way form's generic question (§5.2.1, Table 5.15); the fixture V-LLM's captioner prompt is its own
# (LocVLM.caption_prompt, its stage-1 caption prompt), a pretrained checkpoint's PAPER_CAPTIONER_PROMPT below
NWAY_QUESTION = "What happens in the video?"
# ours: LLoVi-style frame descriptions (Table 5.7) in Table 5.8's form, one "Frame {k}: {caption}" item a frame
FRAMES_TEMPLATE = "Consider following descriptions of video frames to answer the question:"
PAPER_CAPTIONER_PROMPT = "List all the objects in this image, separated by commas."

Location = tuple[float, float, float]  # (x, y, area) normalised by the frame's width, height and area


def location_text(loc: Location, sep: str) -> str:
    """(x, y, area) as Table 5.9 prints it: x, y to 2 decimals, area to 3."""
    x, y, a = loc
    return "(" + sep.join(str(v) for v in (round(x, 2), round(y, 2), round(a, 3))) + ")"


def osl_item(name: str, loc: Location) -> str:
    return f"{name} located at {location_text(loc, ', ')}"


def omt_item(name: str, trajectory: Sequence[Location]) -> str:
    return f"{name} trajectory: " + "->".join(location_text(p, ",") for p in trajectory)


def frame_item(k: int, caption: str) -> str:
    return f"Frame {k}: {caption.strip().rstrip('.')}"


def with_modality(kind: str | None, items: Sequence[str], question: str) -> str:
    """Table 5.8: one modality's list before the task question (each modality replaces the previous list, as the
    public code runs it, §5.3.3); kind None: the question alone (Just-LLM, SF-VLM); frames: LLoVi's descriptions."""
    if kind is None:
        return question
    head = {"goi": GOI_TEMPLATE, "osl": OSL_TEMPLATE, "omt": OMT_TEMPLATE, "frames": FRAMES_TEMPLATE}[kind]
    return head + ", ".join(items) + ". " + question


def listed(candidates: Sequence[str]) -> list[str]:
    """Table 5.11's prompt_list: "Response {idx}:{val}"."""
    return [f"Response {i}:{c}" for i, c in enumerate(candidates)]


def ls_prompt(qs: str, candidates: Sequence[str]) -> str:
    """Table 5.11: system prompt, the question with every candidate listed, the response template."""
    system = SYSTEM_PROMPT.format(n=NUMBER_WORDS.get(len(candidates), str(len(candidates))))
    return f"{system} Question: {qs} {' '.join(listed(candidates))} {RESPONSE_TEMPLATE}"


def naive_prompt(qs: str, n: int) -> str:
    """LS-Naive (Table 5.12's "no answer candidates in prompt", after [215]): the same prompt without the list; the
    candidates are scored as their plain values."""
    system = SYSTEM_PROMPT.format(n=NUMBER_WORDS.get(n, str(n)))
    return f"{system} Question: {qs} {RESPONSE_TEMPLATE}"


def parse_object_list(text: str) -> list[str]:
    """Object names from a captioner's answer, in order, duplicates dropped: "a red circle and a blue star." or
    "red circle, blue star" -> ["red circle", "blue star"]."""
    text = text.strip().rstrip(".").replace(" and ", ", ")
    out: list[str] = []
    for part in text.split(","):
        words = part.strip().split()
        if words and words[0] in ("a", "an", "the"):
            words = words[1:]
        name = " ".join(words)
        if name and name not in out and name != "empty scene":
            out.append(name)
    return out
