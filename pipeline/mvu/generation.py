"""The rows that generate their answers: the generation-and-match baseline against likelihood selection (Table 5.6)
and the open-ended rows judged against the answers (§5.6.10, Table 5.13)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from pipeline.mvu.open_ended import Judge, Judgement, judge_all
from pipeline.mvu.questions import Question
from pipeline.mvu.report import seed_mean_accuracy
from pipeline.mvu.rows import OPEN_ROWS, ROWS, Context, Row, row_input
from pipeline.mvu.scoring import majority_answers
from pipeline.mvu.templates import listed
from pipeline.mvu.vlm import frames_to_pixels


def generate_answers(vlm: Any, row: Row, questions: Sequence[Question], ctx: Context, max_new_tokens: int,
                     batch: int = 8) -> list[str]:
    """Greedy answers to `row`'s prompts (the row sees an image)."""
    texts = []
    for i in range(0, len(questions), batch):
        chunk = [row_input(row, q, ctx) for q in questions[i:i + batch]]
        texts += vlm.generate(frames_to_pixels(np.stack([c[0] for c in chunk])), [c[1] for c in chunk], max_new_tokens)
    return texts


def generate_and_match(vlm: Any, encoder: Any, questions: Sequence[Question], ctx: Context, max_new_tokens: int
                       ) -> tuple[list[bool], int]:
    """The generation baseline (Table 5.6): generate an answer to MVU's prompt, match it to the listed candidates by
    sentence-embedding cosine (MiniLM); also the generated tokens in all (each one a forward pass)."""
    correct, tokens = [], 0
    texts = generate_answers(vlm, ROWS["omt"], questions, ctx, max_new_tokens)
    for text, q in zip(texts, questions, strict=True):
        emb = encoder.encode([text, *listed(q.candidates)])
        correct.append(int(np.argmax(emb[1:] @ emb[0])) == q.answer_idx)
        tokens += len(vlm.tokenizer(text, add_special_tokens=False)["input_ids"]) + 1
    return correct, tokens


def open_ended(vlm: Any, rows: Sequence[str], questions: Sequence[Question], ctx: Context, judge: Judge,
               max_new_tokens: int) -> dict[str, list[tuple[str, Judgement]]]:
    """Table 5.13: each row's generated answers to the open prompt and the judge's verdicts against the answers."""
    out = {}
    for r in rows:
        texts = generate_answers(vlm, OPEN_ROWS[r], questions, ctx, max_new_tokens)
        verdicts = judge_all(judge, [(q.question, q.candidates[q.answer_idx], t)
                                     for q, t in zip(questions, texts, strict=True)],
                             [q.candidates for q in questions])  # a hedge naming other candidates is wrong
        out[r] = list(zip(texts, verdicts, strict=True))
    return out


def open_metrics(opened: Sequence[dict[str, list[tuple[str, Judgement]]]], judge: Judge, label: str,
                 train: Sequence[Question], items: Sequence[Question]) -> dict[str, Any] | None:
    """Table 5.13's rows: the share judged correct (over seeds and questions) and the mean 0–5 score, beside the
    majority training answer judged by the same judge; three answers of the first seed as examples."""
    if not opened or not opened[0]:
        return None
    trivial = judge_all(judge, [(q.question, q.candidates[q.answer_idx], a)
                                for q, a in zip(items, majority_answers(train, items), strict=True)],
                        [q.candidates for q in items])

    def summary(per_seed: Sequence[Sequence[Judgement]]) -> dict[str, Any]:
        flat = [j for seed in per_seed for j in seed]
        return {**seed_mean_accuracy([[float(j.correct) for j in seed] for seed in per_seed]),
                "score": float(np.mean([j.score for j in flat])),
                "per_seed": [float(np.mean([j.correct for j in seed])) for seed in per_seed]}

    rows = {r: summary([[j for _, j in seed[r]] for seed in opened]) for r in opened[0]}
    examples = [{"row": r, "question": q.question, "answer": q.candidates[q.answer_idx], "prediction": text,
                 "correct": j.correct, "score": j.score}
                for r in opened[0] for q, (text, j) in list(zip(items, opened[0][r], strict=True))[:3]]
    return {"judge": label, "n": len(items), "rows": rows, "trivial": {"majority_answer": summary([trivial])},
            "correct": {r: [[int(j.correct) for _, j in seed[r]] for seed in opened] for r in opened[0]},
            "examples": examples}
