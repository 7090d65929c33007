"""Open-ended QA (Table 5.13): the judge's reply parsed, the rule judge by hand, an LLM judge through the real
static backend and its cache."""

from __future__ import annotations

import json

import pytest

from pipeline.errors import ArtifactError
from pipeline.mvu.open_ended import (
    Judgement,
    LLMJudge,
    judge_all,
    judge_prompt,
    make_judge,
    parse_judgement,
    rule_judge,
    words,
)
from pipeline.text import LLMError
from pipeline.text.params import LLMConfig


@pytest.mark.parametrize("reply, want", [
    ("{'pred': 'yes', 'score': 4}", Judgement(True, 4)),
    ("Sure. {'pred': 'NO', 'score': 0} is my answer.", Judgement(False, 0)),
    ('{"pred": "yes", "score": 5}', Judgement(True, 5)),
])
def test_a_judges_reply_is_read_as_a_dict(reply, want):
    assert parse_judgement(reply) == want


@pytest.mark.parametrize("reply", ["yes", "{'pred': 'maybe', 'score': 3}", "{'pred': 'yes', 'score': 6}",
                                   "{'pred': 'yes', 'score': True}", "{'pred': 'yes', 'score': '4'}", "{oops"])
def test_a_reply_that_is_no_judgement_is_refused_with_one_line(reply):
    with pytest.raises(ArtifactError) as err:
        parse_judgement(reply, "LLM judge (static: x)")
    assert "\n" not in str(err.value) and str(err.value).startswith("LLM judge (static: x): reply")


def test_rule_judge_by_hand():
    assert words("Response 2: The Moving-right.") == ["moving", "right"]
    assert rule_judge("q", "moving right", "Response 2:moving right") == Judgement(True, 5)
    # one word of two shared: F1 = 2·1 / (2 + 2) = 0.5, 5 × 0.5 = 2.5 rounds to 2 (half to even)
    assert rule_judge("q", "moving right", "moving left") == Judgement(False, 2)
    # the words but not as the answer's phrase: F1 1, not correct
    assert rule_judge("q", "moving right", "right moving") == Judgement(False, 5)
    # the phrase inside a longer answer: F1 = 2·2 / (2 + 4) = 0.667 -> 3
    assert rule_judge("q", "blue star", "it is a blue star now") == Judgement(True, 3)
    assert rule_judge("q", "yes", "") == Judgement(False, 0)


MOTION_CANDIDATES = ["move left", "move right", "grow", "stay", "rotate"]


def test_the_rule_judge_calls_an_answer_listing_the_candidates_wrong():
    every = "move left, move right, grow, stay or rotate"
    assert rule_judge("q", "grow", every) == Judgement(True, 1)  # no candidates given: the phrase alone decides
    assert rule_judge("q", "grow", every, MOTION_CANDIDATES) == Judgement(False, 1)  # every candidate: a hedge
    assert not rule_judge("q", "grow", "grow or stay", MOTION_CANDIDATES).correct  # two of them: still a hedge
    # a normal correct answer is still right, the answer's phrase anywhere in it
    assert rule_judge("q", "grow", "Response 2:grow", MOTION_CANDIDATES) == Judgement(True, 5)
    assert rule_judge("q", "move right", "it moves right", MOTION_CANDIDATES).correct is False  # not the phrase
    assert rule_judge("q", "move right", "the circle will move right", MOTION_CANDIDATES).correct
    # another candidate's words inside the answer's own phrase are not a second candidate
    assert rule_judge("q", "move left", "move left", ["left", "move left", "right"]).correct
    assert not rule_judge("q", "left", "move left", ["left", "move left", "right"]).correct
    # judge_all hands each item its candidates; without them, today's triples judge as before
    items = [("q", "grow", every), ("q", "stay", "stay")]
    assert [j.correct for j in judge_all(rule_judge, items, [MOTION_CANDIDATES] * 2)] == [False, True]
    assert [j.correct for j in judge_all(rule_judge, items)] == [True, True]

def test_llm_judge_asks_the_backend_and_caches_its_reply(tmp_path):
    prompt = judge_prompt("What is the red circle doing?", "moving right", "going right")
    assert "Correct answer: moving right Predicted answer: going right" in prompt
    answers = tmp_path / "answers.json"
    answers.write_text(json.dumps({"model": "hand-written", "answers": {prompt: "{'pred': 'yes', 'score': 4}"}}))
    cfg = LLMConfig(backend="static", answers=str(answers), cache=str(tmp_path / "judge.parquet"))
    judge, label = make_judge("llm", cfg)
    assert isinstance(judge, LLMJudge) and label == "LLM judge (static: hand-written)"
    assert judge("What is the red circle doing?", "moving right", "going right") == Judgement(True, 4)
    assert judge.llm.misses == 1 and (tmp_path / "judge.parquet").is_file()
    assert judge("What is the red circle doing?", "moving right", "going right") == Judgement(True, 4)
    assert (judge.llm.hits, judge.llm.misses) == (1, 1)  # the second ask read the cache
    with pytest.raises(LLMError, match="no answer for prompt"):
        judge("What is the red circle doing?", "moving right", "something else")
