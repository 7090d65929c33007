"""The world's QA items as the MVU rows ask them (thesis chapter 5): data/world/qa.parquet read and checked, and
split into the fine-tune's training questions and the held-out questions every row is scored on."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import ArtifactError
from pipeline.io import read_table


@dataclass(frozen=True)
class Question:
    video_id: str
    question: str
    candidates: tuple[str, ...]
    answer_idx: int
    qtype: str


def read_questions(path: Path) -> list[Question]:
    """qa.parquet's items, each checked: a question, at least two candidates and an answer index among them."""
    out = []
    for i, q in enumerate(read_table(path, "qa").to_pylist()):
        cands = q["candidates"] or []
        if not q["question"] or len(cands) < 2 or q["answer_idx"] is None or not 0 <= q["answer_idx"] < len(cands):
            raise ArtifactError(f"{path}: row {i} (video {q['video_id']}) has question {q['question']!r}, "
                                f"{len(cands)} candidates and answer_idx {q['answer_idx']}; each item needs a "
                                "question, two or more candidates and an answer index among them (regenerate with "
                                "`dvc repro world`)")
        out.append(Question(q["video_id"], q["question"], tuple(cands), int(q["answer_idx"]), q["qtype"]))
    return out


def split_questions(questions: Sequence[Question], splits: dict[str, str], eval_split: str,
                    ablation_qtypes: Sequence[str]) -> tuple[list[Question], list[Question], list[int]]:
    """(the training videos' questions, the `eval_split` videos' questions, the indices among the latter of the
    ablation questions), each in qa.parquet's order: the order of every row's per-question correctness."""
    train = [q for q in questions if splits.get(q.video_id) == "train"]
    items = [q for q in questions if splits.get(q.video_id) == eval_split]
    return train, items, [i for i, q in enumerate(items) if q.qtype in ablation_qtypes]
