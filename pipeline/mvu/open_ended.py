"""Open-ended video QA (§5.6.10, Table 5.13): MVU's inputs with no candidates, the answer generated (§5.2.1 follows
Video-ChatGPT [160] for it), then judged against the ground truth in the style of [160]'s evaluation: a judge told
the question, the correct answer and the prediction says whether they match ("yes" / "no") and gives a 0–5 score;
accuracy is the share of "yes". The judge is an LLM through `pipeline.text` (`judge: llm`); no LLM exists at the
fixture and quality tiers, so there a rule judge stands in, labelled as such in the report."""

from __future__ import annotations

import ast
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from pipeline.errors import ArtifactError
from pipeline.mvu.templates import RESPONSE_TEMPLATE
from pipeline.text import CachedLLM, ResponseCache, make_backend
from pipeline.text.params import LLMConfig

# ours: Table 5.11's system prompt without the options; the answer follows its response template, as LS-Naive's
OPEN_SYSTEM_PROMPT = "Considering given frames of a long video, answer the following question in a few words."
# ours, in the style of Video-ChatGPT's judge prompt: the reply is a Python dict string with 'pred' and 'score'
JUDGE_PROMPT = ("You evaluate answers to questions about videos. Compare the predicted answer with the correct "
                "answer and decide whether the prediction is correct: a meaningful match counts, a synonym or a "
                "paraphrase included. Question: {question} Correct answer: {answer} Predicted answer: {prediction} "
                "Reply only with a Python dictionary string, such as {{'pred': 'yes', 'score': 4}}: 'pred' is 'yes' "
                "or 'no', 'score' an integer from 0 to 5, 5 the best match.")
RULE_JUDGE_LABEL = "rule judge (ours; the fixture / quality stand-in for [160]'s LLM judge)"
_ARTICLES = {"a", "an", "the"}


def open_prompt(qs: str) -> str:
    """The open-ended prompt: the system prompt, the question (with its modality list), the response template."""
    return f"{OPEN_SYSTEM_PROMPT} Question: {qs} {RESPONSE_TEMPLATE}"


def judge_prompt(question: str, answer: str, prediction: str) -> str:
    return JUDGE_PROMPT.format(question=question, answer=answer, prediction=prediction)


@dataclass(frozen=True)
class Judgement:
    correct: bool
    score: int   # 0–5


def parse_judgement(text: str, where: str = "judge") -> Judgement:
    """The first {...} of a judge's reply read as a Python dict: 'pred' yes / no and an integer 'score' in 0..5."""
    match = re.search(r"\{.*?\}", text, re.S)
    try:
        reply = ast.literal_eval(match.group(0)) if match else None
    except (ValueError, SyntaxError):
        reply = None
    pred = str(reply.get("pred", "")).strip().lower() if isinstance(reply, dict) else ""
    score = reply.get("score") if isinstance(reply, dict) else None
    if pred not in ("yes", "no") or isinstance(score, bool) or not isinstance(score, int) or not 0 <= score <= 5:
        short = " ".join(text.split())[:80]
        raise ArtifactError(f"{where}: reply {short!r} is not a dict with 'pred' yes / no and an integer 'score' "
                            "0–5; use a judge model that follows the prompt (pipeline/mvu/open_ended.py JUDGE_PROMPT)")
    return Judgement(pred == "yes", score)


def words(text: str) -> list[str]:
    """Lower-case words without punctuation or articles; a leading "Response k:" (the LS answer form) dropped."""
    text = re.sub(r"^\s*response\s*\d+\s*:", "", text.lower())
    return [w for w in re.findall(r"[a-z0-9]+", text) if w not in _ARTICLES]


def _spans(phrase: Sequence[str], text: Sequence[str]) -> list[tuple[int, int]]:
    """Where the word list `phrase` occurs in `text` as one run of adjacent words: [start, end) spans."""
    n = len(phrase)
    return [(i, i + n) for i in range(len(text) - n + 1) if n and list(text[i:i + n]) == list(phrase)]


def names_another(answer: str, prediction: str, candidates: Sequence[str]) -> bool:
    """Whether the prediction names a candidate other than the answer outside the answer's own words: a hedge
    (every candidate listed, or several) that the rule judge must not count as an answer."""
    a, p = words(answer), words(prediction)
    hits = _spans(a, p)
    for other in {tuple(words(c)) for c in candidates} - {tuple(a)}:
        if any(not any(s <= i and j <= e for s, e in hits) for i, j in _spans(other, p)):
            return True
    return False


def rule_judge(question: str, answer: str, prediction: str, candidates: Sequence[str] = ()) -> Judgement:
    """ours: "yes" when the answer's words appear in the prediction as one phrase (in order, adjacent) and no
    other of the question's candidates is named (a list of candidates is no answer); the score is 5 × the
    word-level F1 of prediction against answer, rounded."""
    a, p = words(answer), words(prediction)
    found = bool(_spans(a, p)) and not names_another(answer, prediction, candidates)
    common = sum(min(a.count(w), p.count(w)) for w in set(a))
    f1 = 0.0 if not common else 2 * common / (len(a) + len(p))
    return Judgement(found, round(5 * f1))


class Judge(Protocol):
    """A judge: (question, correct answer, prediction, the question's candidates) -> its judgement."""

    def __call__(self, question: str, answer: str, prediction: str, candidates: Sequence[str] = ()) -> Judgement:
        ...


class LLMJudge:
    """An LLM through `pipeline.text` (static answers file, HTTP server, local folder), every reply cached."""

    def __init__(self, cfg: LLMConfig, section: str = "mvu.open_ended.llm") -> None:
        self.llm = CachedLLM(make_backend(cfg, section), ResponseCache(Path(cfg.cache)), cfg.sampling(),
                             section=section)
        self.label = f"LLM judge ({self.llm.backend_name}: {self.llm.model})"

    def __call__(self, question: str, answer: str, prediction: str, candidates: Sequence[str] = ()) -> Judgement:
        """[160]'s judge sees the question, the answer and the prediction only (the candidates unused)."""
        return parse_judgement(self.llm.ask(judge_prompt(question, answer, prediction)), self.label)


def make_judge(kind: str, cfg: LLMConfig) -> tuple[Judge, str]:
    """The judge `kind` names (rule | llm) and its label for the report."""
    if kind == "rule":
        return rule_judge, RULE_JUDGE_LABEL
    judge = LLMJudge(cfg)
    return judge, judge.label


def judge_all(judge: Judge, items: Sequence[tuple[str, str, str]],
              candidates: Sequence[Sequence[str]] | None = None) -> list[Judgement]:
    """Judgements of (question, answer, prediction) triples, in order; candidates[i]: item i's candidates."""
    cands = [()] * len(items) if candidates is None else candidates
    return [judge(q, a, p, c) for (q, a, p), c in zip(items, cands, strict=True)]
