"""The trivial predictors of multiple-choice QA, scored per item on a claim's own items (docs/design.md §7): chance,
the majority answer, a constant option position, the shortest and the longest candidate, and the question-text
prior. Each item's value is the predictor's expected accuracy: 1/k when the answer is among k tied candidates."""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Sequence

import numpy as np
import pandas as pd

QA_TRIVIALS = ("chance", "majority_answer", "constant_position", "shortest_candidate", "longest_candidate",
               "question_prior")


def _tie_accuracy(scores: Sequence[float], answer_idx: int, best: str = "max") -> float:
    """Expected accuracy of picking uniformly among the candidates of best score."""
    s = np.asarray(scores, float)
    top = np.flatnonzero(s == (s.max() if best == "max" else s.min()))
    return 1.0 / len(top) if answer_idx in top else 0.0


def _answers(frame: pd.DataFrame) -> list[str]:
    return [list(c)[int(a)] for c, a in zip(frame["candidates"], frame["answer_idx"], strict=True)]


def keyed_prior(items: pd.DataFrame, train: pd.DataFrame, key: str, fallback: str | None = None) -> np.ndarray:
    """For each item, the candidate most often correct among training items with the same `key` value (e.g. the
    identical question string; POPE's object name); when the value never occurs in training, among training items
    of the same `fallback` value (the question type); ties (and no training item at all) count as expected accuracy."""
    by_key: dict[str, Counter[str]] = defaultdict(Counter)
    by_fallback: dict[str, Counter[str]] = defaultdict(Counter)
    for (_, row), answer in zip(train.iterrows(), _answers(train), strict=True):
        by_key[str(row[key])][answer] += 1
        if fallback is not None:
            by_fallback[str(row[fallback])][answer] += 1
    out = []
    for _, row in items.iterrows():
        k = str(row[key])
        counts = by_key[k] if k in by_key else by_fallback.get(str(row[fallback]), Counter()) if fallback else Counter()
        out.append(_tie_accuracy([counts[c] for c in row["candidates"]], int(row["answer_idx"])))
    return np.asarray(out, float)


def qa_trivials(items: pd.DataFrame, train: pd.DataFrame) -> dict[str, np.ndarray]:
    """Every QA trivial predictor's per-item expected accuracy on `items`, learnt (where it learns) from `train`.
    Both frames: `question` (str), `candidates` (list of str), `answer_idx` (int), `qtype` (str). The constant
    position is the one best on these items (the strongest constant, so the control is never a straw man)."""
    k = np.array([len(c) for c in items["candidates"]], float)
    answer = items["answer_idx"].to_numpy(int)
    majority = Counter(_answers(train))
    width = int(k.max()) if len(k) else 0
    by_position = [np.where(answer == p, 1.0, 0.0) * (p < k) for p in range(width)]
    best_position = max(range(width), key=lambda p: (by_position[p].mean(), -p)) if width else 0
    lengths = [[len(c) for c in cands] for cands in items["candidates"]]
    return {
        "chance": 1.0 / k,
        "majority_answer": np.array([_tie_accuracy([majority[c] for c in cands], a)
                                     for cands, a in zip(items["candidates"], answer, strict=True)], float),
        "constant_position": by_position[best_position] if width else np.zeros(0),
        "shortest_candidate": np.array([_tie_accuracy(n, a, "min") for n, a in zip(lengths, answer, strict=True)]),
        "longest_candidate": np.array([_tie_accuracy(n, a, "max") for n, a in zip(lengths, answer, strict=True)]),
        "question_prior": keyed_prior(items, train, "question", "qtype"),
    }
