"""The MVU rows (eq 5.1, Tables 5.1 / 5.5 – 5.18): each row is the same model given different inputs (which
frames, which modality list from where, which prompt form), and `row_input` builds one question's inputs under a row
from the context its videos are read from."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from pipeline.data.videos import uniform_frames
from pipeline.data.world_qa import MOTIONS
from pipeline.mvu.extract import Modalities
from pipeline.mvu.open_ended import open_prompt
from pipeline.mvu.params import MVUConfig
from pipeline.mvu.questions import Question
from pipeline.mvu.templates import NWAY_QUESTION, frame_item, listed, ls_prompt, naive_prompt, with_modality


@dataclass(frozen=True)
class Row:
    """One row's inputs to the same model: which frames, which modality list from where, which prompt form."""

    image: str | None = "centre"   # None: Just-LLM; centre: the video's centre frame; other: another video's;
    #                                video: `frames` uniform frames pooled (§4.5.4, the multi-frame VLM)
    modality: str | None = None    # goi | osl | omt (eq 5.1: each replaces the previous list, §5.3.3) | frames
    source: str = "tools"          # tools | oracle (the world's exact boxes) | other (another video's tools) |
    #                                f<n> (the tools on n frames, Table 5.16)
    form: str = "ls"               # ls: Table 5.11, candidates listed; naive: LS-Naive (Table 5.12); nway: every
    #                                motion label a candidate under a generic question (§5.2.1, Table 5.15);
    #                                open: no candidates, the answer generated (§5.6.10, Table 5.13)
    frames: int = 0                # frames of the LLoVi descriptions or of the pooled video
    trained: bool = True           # a configuration the fine-tune draws from
    base: bool = False             # scored with the untuned V-LLM (the thesis's protocol)


ROWS: dict[str, Row] = {
    "just_llm": Row(image=None), "sf_vlm": Row(), "goi": Row(modality="goi"), "osl": Row(modality="osl"),
    "omt": Row(modality="omt"), "ls_naive": Row(modality="omt", form="naive"),
    "nway_sf_vlm": Row(form="nway"), "nway_omt": Row(modality="omt", form="nway"),
    "omt_other_video": Row(modality="omt", source="other", trained=False),
    "frame_other_video": Row(image="other", modality="omt", trained=False),
    "oracle_osl": Row(modality="osl", source="oracle", trained=False),
    "oracle_omt": Row(modality="omt", source="oracle", trained=False),
    "zero_shot": Row(modality="omt", trained=False, base=True),
}
MAIN_ROWS = ("just_llm", "sf_vlm", "goi", "osl", "omt")  # Tables 5.1 / 5.5, on every question type
OPEN_ROWS = {r: Row(modality=ROWS[r].modality, form="open", trained=False) for r in ("sf_vlm", "omt")}  # Table 5.13


def all_rows(cfg: MVUConfig) -> dict[str, Row]:
    """ROWS and the rows whose frame counts are params: OMT at other frame counts (Table 5.16), LLoVi-style
    descriptions (Table 5.7, trained: the same final model answers from them) and the untuned multi-frame V-LLM
    (Table 5.18)."""
    rows = dict(ROWS)
    rows |= {f"omt_{n}f": Row(modality="omt", source=f"f{n}", trained=False) for n in cfg.frame_counts}
    rows |= {f"llovi_{n}": Row(modality="frames", frames=n) for n in cfg.llovi_frames}
    rows |= {f"multi_frame_{n}": Row(image="video", frames=n, trained=False, base=True) for n in cfg.multi_frame}
    return rows


@dataclass
class Context:
    """What a row's inputs are read from: frames, modality lists and the 'other video' of each video."""

    frames: dict[str, np.ndarray]           # video_id -> its centre frame (H, W, 3)
    tools: dict[str, Modalities]
    oracle: dict[str, Modalities]
    other: dict[str, str]                   # video_id -> another video (the controls' source)
    videos: dict[str, np.ndarray] = field(default_factory=dict)         # video_id -> (T, H, W, 3)
    captions: dict[str, dict[int, str]] = field(default_factory=dict)   # video_id -> frame -> captioner's text
    by_frames: dict[int, dict[str, Modalities]] = field(default_factory=dict)  # the tools on n frames


def row_input(row: Row, q: Question, ctx: Context) -> tuple[np.ndarray | None, str, list[str], int]:
    """(frame(s) or None, prompt, the candidates as scored, the answer's index among them) of one question."""
    vid = ctx.other[q.video_id] if row.source == "other" else q.video_id
    if row.modality == "frames":
        picked = uniform_frames(len(ctx.videos[vid]), row.frames)
        items = [frame_item(k, ctx.captions[vid][f]) for k, f in enumerate(picked)]
    else:
        mods = ctx.oracle[vid] if row.source == "oracle" else \
            ctx.by_frames[int(row.source[1:])][vid] if row.source.startswith("f") else ctx.tools[vid]
        items = {"goi": mods.goi, "osl": mods.osl, "omt": mods.omt}.get(row.modality or "", [])
    question, candidates, answer = q.question, list(q.candidates), q.answer_idx
    if row.form == "nway":  # every motion label, the generic question (§5.2.1)
        question, candidates, answer = NWAY_QUESTION, list(MOTIONS), MOTIONS.index(q.candidates[q.answer_idx])
    qs = with_modality(row.modality, items, question)
    seen = ctx.other[q.video_id] if row.image == "other" else q.video_id
    frame = None if row.image is None else ctx.frames[seen] if row.image != "video" else \
        ctx.videos[seen][uniform_frames(len(ctx.videos[seen]), row.frames)]
    if row.form == "naive":
        return frame, naive_prompt(qs, len(candidates)), candidates, answer
    if row.form == "open":
        return frame, open_prompt(qs), candidates, answer
    return frame, ls_prompt(qs, candidates), listed(candidates), answer


def row_questions(row: Row, questions: Sequence[Question]) -> list[Question]:
    """The N-way form asks only the motion questions (its candidates are the motion labels)."""
    return [q for q in questions if q.qtype == "motion"] if row.form == "nway" else list(questions)
