"""The rows scored by likelihood selection (§5.2, eqs 5.4–5.5), the text LLM's Just-LLM row (§5.6.2), the rows'
context lengths (Table 5.17), and their accuracies beside the trivial predictors' (the majority training answer,
the best constant position)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.errors import ArtifactError, one_line
from pipeline.likelihood import Reduction, likelihood_scores_vlm, likelihood_select
from pipeline.mvu.questions import Question
from pipeline.mvu.report import seed_mean_accuracy
from pipeline.mvu.rows import Context, Row, row_input
from pipeline.mvu.templates import listed, ls_prompt
from pipeline.mvu.vlm import check_text_llm, frames_to_pixels
from pipeline.report.claims import interval95
from pipeline.train.device import native_bf16


def score_row(vlm: Any, row: Row, questions: Sequence[Question], ctx: Context, batch: int = 8, *,
              reduction: Reduction = "mean") -> list[bool]:
    """Likelihood selection (eqs 5.4–5.5) of every question under `row`: correct or not, in order."""
    correct = []
    for i in range(0, len(questions), batch):
        chunk = [row_input(row, q, ctx) for q in questions[i:i + batch]]
        pixels = None if row.image is None else frames_to_pixels(np.stack([c[0] for c in chunk]))
        scores = likelihood_scores_vlm(vlm, pixels, [c[1] for c in chunk], [c[2] for c in chunk],
                                       reduction=reduction)
        correct += [int(np.argmin(s)) == c[3] for s, c in zip(scores, chunk, strict=True)]
    return correct


def prompt_tokens(vlm: Any, row: Row, questions: Sequence[Question], ctx: Context, visual: int) -> float:
    """Mean context length of a row's prompts, visual tokens included (Table 5.17)."""
    n = [len(vlm.tokenizer(row_input(row, q, ctx)[1], add_special_tokens=False)["input_ids"]) for q in questions]
    return float(np.mean(n)) + (0 if row.image is None else visual + (row.frames if row.image == "video" else 0))


def past_trained(vlm: Any, row: Row, questions: Sequence[Question], ctx: Context, visual: int) -> dict[str, Any]:
    """How many of a row's questions make a sequence longer than the answering LM was trained for (its position
    limit before `widen`; RoPE extrapolates past it untrained) and by how much: a question's length is its longest
    candidate sequence, BOS and visual tokens included."""
    trained = getattr(vlm, "trained_positions", None)
    n_vis = 0 if row.image is None else visual + (row.frames if row.image == "video" else 0)
    lengths = []
    for q in questions:
        _, prompt, candidates, _ = row_input(row, q, ctx)
        lengths.append(1 + n_vis + max(len(vlm.encode(prompt, c)[0]) for c in candidates))
    over = [n - trained for n in lengths if trained and n > trained]
    return {"trained": trained, "longest": max(lengths, default=0), "questions": len(lengths), "over": len(over),
            "max_over": max(over, default=0), "mean_over": float(np.mean(over)) if over else 0.0}


def load_text_llm(folder: str | Path, device: str | torch.device = "cpu") -> tuple[Any, Any]:
    """(causal LM, fast tokenizer) of a local `transformers` folder, on `device`: in bfloat16 where the device runs
    it natively, else float32 (scores are computed in float32 either way)."""
    from transformers import AutoModelForCausalLM, AutoTokenizer

    folder, device = check_text_llm(folder), torch.device(device)
    dtype = torch.bfloat16 if device.type != "meta" and native_bf16(device) else torch.float32
    try:
        tokenizer = AutoTokenizer.from_pretrained(folder, local_files_only=True)
        model = AutoModelForCausalLM.from_pretrained(folder, local_files_only=True, torch_dtype=dtype).eval()
    except Exception as exc:  # transformers raises OSError, SafetensorError … for a corrupt folder
        raise ArtifactError(f"{folder}: not a readable text LLM ({one_line(exc)}); restore the checkpoint or unset "
                            "mvu.text_llm") from None
    return model.to(device), tokenizer


def text_llm_row(folder: str | Path, questions: Sequence[Question], device: str | torch.device = "cpu",
                 reduction: Reduction = "mean") -> list[bool]:
    """Just-LLM with a text LLM (§5.6.2): Table 5.11's prompt, likelihood selection by any `transformers` causal LM
    and its fast tokenizer from a local folder, on `device`."""
    model, tokenizer = load_text_llm(folder, device)
    return [likelihood_select(model, tokenizer, ls_prompt(q.question, q.candidates), listed(q.candidates),
                              reduction=reduction)[0] == q.answer_idx for q in questions]


def accuracy(correct: Sequence[bool]) -> dict[str, Any]:
    """The share correct, its descriptive 95 % interval over questions (`interval95`) and n; None for none."""
    if not correct:
        return {"accuracy": None, "ci95": None, "n": 0}
    mean, ci = interval95([float(c) for c in correct])
    return {"accuracy": mean, "ci95": ci, "n": len(correct)}


def answer_counts(train: Sequence[Question]) -> dict[str, Counter]:
    """How often each answer is right on the training questions, per question type."""
    common: dict[str, Counter] = {}
    for q in train:
        common.setdefault(q.qtype, Counter())[q.candidates[q.answer_idx]] += 1
    return common


def majority_answers(train: Sequence[Question], items: Sequence[Question]) -> list[str]:
    """The trivial open-ended answer: the answer most often right on the training questions of the item's type."""
    common = answer_counts(train)
    return [common[q.qtype].most_common(1)[0][0] if q.qtype in common else "" for q in items]


def trivial_accuracy(train: Sequence[Question], items: Sequence[Question]) -> dict[str, Any]:
    """The best trivial predictors on `items`: the candidate most often right on the training questions of its
    type (majority answer), and the best constant position."""
    common = answer_counts(train)
    majority = []
    for q in items:
        counts = common.get(q.qtype, Counter())
        majority.append(int(np.argmax([counts.get(c, 0) for c in q.candidates])) == q.answer_idx)
    positions = [float(np.mean([q.answer_idx == k for q in items])) for k in range(5)] if items else [0.0]
    return {"majority_answer": float(np.mean(majority)) if items else None, "best_position": max(positions),
            "chance": float(np.mean([1 / len(q.candidates) for q in items])) if items else None}


def row_metrics(per_seed: Sequence[dict[str, list[bool]]], row: str, qs: Sequence[Question]) -> dict[str, Any]:
    """Accuracy over seeds and questions, and per question type; intervals over questions, seeds averaged."""
    out = seed_mean_accuracy([[float(c) for c in s[row]] for s in per_seed])
    out["per_seed"] = [float(np.mean(s[row])) for s in per_seed]
    out["per_qtype"] = {qt: seed_mean_accuracy([[float(c) for c, q in zip(s[row], qs, strict=True) if q.qtype == qt]
                                                for s in per_seed]) for qt in sorted({q.qtype for q in qs})}
    return out
