"""Likelihood Selection (§5.2.2, eqs 5.4-5.5), pipeline/likelihood.py, on a tiny random Llama and the tiny LocVLM:
equal to a brute-force per-candidate loss (the text after the prompt, no EOS), mean or sum, independent of candidate
order, batch composition and padding side, offset-based candidate tokens (boundary-straddling tokens included), a
separator never doubled, every layout of the V-LLM (image before or after the question, LLaVA's conversation) and
one-line errors instead of truncation."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from pipeline.errors import ArtifactError, ConfigError
from pipeline.likelihood import (
    candidate_token_mask,
    join,
    likelihood_scores_vlm,
    likelihood_select,
    likelihood_select_vlm,
)
from pipeline.locvlm.modeling_locvlm import prompt_parts
from pipeline.locvlm.tokenizer import train_tokenizer

CORPUS = ["Where is the dog? Select the correct response from: Response 1: mat, Response 2: table, Response 3: "
          "bench. The correct response is Response 2: table",
          "What is C doing? Response 1: washing plates, Response 2: cleaning laundry. The answer is Response 1: "
          "washing plates"] * 10
PROMPT = "Where is the dog? Select the correct response from: a) mat, b) table, c) bench. The correct response is"
CANDIDATES = ["a) mat", "b) the table in the kitchen next to the window", "c) bench", "d) under a very old chair"]


@pytest.fixture(scope="module")
def llm():
    from transformers import LlamaConfig, LlamaForCausalLM

    tok = train_tokenizer(CORPUS, 300)
    torch.manual_seed(0)
    cfg = LlamaConfig(vocab_size=len(tok), hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                      num_attention_heads=2, num_key_value_heads=2, max_position_embeddings=128,
                      initializer_range=0.3, bos_token_id=tok.bos_token_id, eos_token_id=tok.eos_token_id,
                      pad_token_id=tok.pad_token_id)
    return LlamaForCausalLM(cfg).eval(), tok


@pytest.fixture(scope="module")
def vlm():
    from locvlm_tiny import tiny_model

    torch.manual_seed(0)
    return tiny_model().eval()


def positions(offsets, start: int, end: int) -> list[int]:
    return [j for j, (s, e) in enumerate(offsets) if s != e and s < end and e > start]


def brute_llm(model, tok, prompt: str, candidate: str, mean: bool = True) -> float:
    """One unpadded sequence, no attention mask or position ids, no EOS, the CE of each token of the text after the
    prompt by hand."""
    sep = "" if prompt.endswith(" ") or candidate.startswith(" ") else " "
    text = prompt + sep + candidate
    enc = tok(text, return_offsets_mapping=True)
    ids = torch.tensor(enc["input_ids"])
    with torch.no_grad():
        logits = model(input_ids=ids[None]).logits[0].float()
    js = positions(enc["offset_mapping"], len(prompt), len(text))
    return sum(F.cross_entropy(logits[j - 1], ids[j]).item() for j in js) / (len(js) if mean else 1)


def brute_vlm(vlm, pixels, question: str, candidate: str) -> float:
    """The V-LLM's layout by hand: [BOS, text before the image, visual tokens, the rest], the image cut at the first
    token starting at or after the head's end."""
    tok, embed = vlm.tokenizer, vlm.lm.get_input_embeddings()
    head, tail = prompt_parts(vlm.config, question)
    text = head + tail + " " + candidate
    enc = tok(text, add_special_tokens=False, return_offsets_mapping=True)
    ids = torch.tensor(enc["input_ids"])
    cut = next(k for k, (s, _) in enumerate(enc["offset_mapping"]) if s >= len(head))
    with torch.no_grad():
        visual = vlm.visual_tokens(pixels) if pixels is not None else torch.zeros(1, 0, embed.weight.shape[1])
        text_embeds = embed(ids[None])
        embeds = torch.cat([embed(torch.tensor([[tok.bos_token_id]])), text_embeds[:, :cut], visual,
                            text_embeds[:, cut:]], 1)
        logits = vlm.lm(inputs_embeds=embeds).logits[0].float()
    at = [1 + j if j < cut else 1 + visual.shape[1] + j for j in range(len(ids))]  # each token's place
    js = positions(enc["offset_mapping"], len(head + tail), len(text))
    return sum(F.cross_entropy(logits[at[j] - 1], ids[j]).item() for j in js) / len(js)


def test_candidate_token_mask_by_hand():
    offsets = [(0, 0), (0, 5), (5, 9), (9, 10), (10, 14), (14, 14)]
    assert candidate_token_mask(offsets, 10, 14) == [False, False, False, False, True, False]  # no overlap before
    assert candidate_token_mask(offsets, 7, 14) == [False, False, True, True, True, False]  # (5, 9) overlaps
    assert candidate_token_mask(offsets, 0, 3) == [False, True, False, False, False, False]  # (0, 0) is zero-width
    assert candidate_token_mask([(3, 3)], 0, 10) == [False]


def test_llm_scores_equal_brute_force(llm):
    model, tok = llm
    chosen, scores = likelihood_select(model, tok, PROMPT, CANDIDATES)
    lengths = {len(tok(PROMPT + " " + c)["input_ids"]) for c in CANDIDATES}
    assert len(lengths) == len(CANDIDATES)  # padding does happen
    brute = [brute_llm(model, tok, PROMPT, c) for c in CANDIDATES]
    assert all(isinstance(s, float) for s in scores)
    assert scores == pytest.approx(brute, abs=1e-5)
    assert chosen == min(range(len(brute)), key=brute.__getitem__)
    assert len(set(round(s, 3) for s in scores)) == len(scores)  # the random model tells them apart


def test_scores_independent_of_order_batch_and_padding_side(llm):
    model, tok = llm
    _, scores = likelihood_select(model, tok, PROMPT, CANDIDATES)
    order = [2, 0, 3, 1]
    _, permuted = likelihood_select(model, tok, PROMPT, [CANDIDATES[i] for i in order])
    assert permuted == pytest.approx([scores[i] for i in order], abs=1e-5)
    _, alone = likelihood_select(model, tok, PROMPT, [CANDIDATES[2]])
    _, other = likelihood_select(model, tok, PROMPT, [CANDIDATES[1], "e) nowhere at all, it left", CANDIDATES[2]])
    assert alone[0] == pytest.approx(scores[2], abs=1e-5) and other[2] == pytest.approx(scores[2], abs=1e-5)
    side = tok.padding_side
    try:
        for tok.padding_side in ("left", "right"):
            assert likelihood_select(model, tok, PROMPT, CANDIDATES)[1] == pytest.approx(scores, abs=1e-5)
    finally:
        tok.padding_side = side


def test_token_straddling_prompt_and_candidate_is_the_candidates(llm):
    model, tok = llm
    prompt, candidates = "The correct response is ", ["Response 1: mat", "Response 2: a table"]
    text = prompt + candidates[0]
    enc = tok(text, return_offsets_mapping=True)
    mask = candidate_token_mask(enc["offset_mapping"], len(prompt), len(text))
    straddle = [j for j, (s, e) in enumerate(enc["offset_mapping"]) if s < len(prompt) < e]
    assert len(straddle) == 1 and tok.convert_ids_to_tokens(enc["input_ids"][straddle[0]]) == "ĠResponse"
    assert mask[straddle[0]]
    assert straddle[0] in positions(enc["offset_mapping"], len(prompt), len(text))  # the brute force counts it
    _, scores = likelihood_select(model, tok, prompt, candidates)
    assert scores == pytest.approx([brute_llm(model, tok, prompt, c) for c in candidates], abs=1e-5)


def test_errors_are_one_line_and_never_truncate(llm, vlm):
    model, tok = llm
    with pytest.raises(ConfigError, match="no candidate"):
        likelihood_select(model, tok, PROMPT, [])
    with pytest.raises(ConfigError, match="candidate 1 is empty"):
        likelihood_select(model, tok, PROMPT, ["a) mat", ""])
    with pytest.raises(ArtifactError, match=r"candidate 1 .*128-position context; shorten the prompt") as err:
        likelihood_select(model, tok, PROMPT, ["a) mat", "table " * 200])
    assert "\n" not in str(err.value)
    with pytest.raises(ArtifactError, match="longer context"):
        likelihood_select_vlm(vlm, torch.rand(1, 3, 32, 32), "where?", ["table " * 200])
    with pytest.raises(ConfigError, match="question 0"):
        likelihood_scores_vlm(vlm, None, ["where?"], [[]])
    with pytest.raises(ConfigError, match="reduction 'max'; use one of mean, sum"):
        likelihood_select(model, tok, PROMPT, CANDIDATES, reduction="max")
    with pytest.raises(ConfigError, match="candidate 0 is empty"):
        likelihood_select(model, tok, PROMPT, ["  "])


def test_join_never_doubles_a_space():
    assert join("Answer:", "open the door") == "Answer: open the door"
    assert join("Answer:", " open the door") == "Answer: open the door"  # lm-evaluation-harness's continuation
    assert join("Answer: ", "open the door") == "Answer: open the door"
    assert join("Answer:\n", "open") == "Answer:\nopen" and join("", "open") == "open"


def test_a_leading_space_candidate_scores_as_the_exact_concatenation(llm):
    model, tok = llm
    prompt = "The correct response is"
    spaced = likelihood_select(model, tok, prompt, [" Response 1: mat", " Response 2: table"])[1]
    plain = likelihood_select(model, tok, prompt, ["Response 1: mat", "Response 2: table"])[1]
    exact = [brute_llm(model, tok, prompt, c) for c in (" Response 1: mat", " Response 2: table")]
    assert spaced == pytest.approx(exact, abs=1e-5) and plain == pytest.approx(exact, abs=1e-5)


def test_sum_is_the_mean_times_the_candidates_tokens_and_no_eos_is_scored(llm):
    model, tok = llm
    mean = likelihood_select(model, tok, PROMPT, CANDIDATES)[1]
    total = likelihood_select(model, tok, PROMPT, CANDIDATES, reduction="sum")[1]
    assert total == pytest.approx([brute_llm(model, tok, PROMPT, c, mean=False) for c in CANDIDATES], abs=1e-4)
    for c, m, t in zip(CANDIDATES, mean, total, strict=True):
        text = PROMPT + " " + c
        n = len(positions(tok(text, return_offsets_mapping=True)["offset_mapping"], len(PROMPT), len(text)))
        assert t == pytest.approx(m * n, rel=1e-5)  # n_i tokens of the candidate's text: EOS is not among them


def test_vlm_scores_equal_brute_force_with_image_video_and_just_llm(vlm):
    from locvlm_tiny import ANSWERS, QUESTIONS

    candidates = [*ANSWERS, "It is not in the image"]
    g = torch.Generator().manual_seed(1)
    for pixels in (torch.rand(1, 3, 32, 32, generator=g), torch.rand(1, 2, 3, 32, 32, generator=g), None):
        chosen, scores = likelihood_select_vlm(vlm, pixels, QUESTIONS[0], candidates)
        brute = [brute_vlm(vlm, pixels, QUESTIONS[0], c) for c in candidates]
        assert scores == pytest.approx(brute, abs=1e-5)
        assert chosen == min(range(len(brute)), key=brute.__getitem__)


def test_vlm_with_its_image_after_the_question_scores_its_own_layout(vlm):
    from locvlm_tiny import ANSWERS, QUESTIONS

    pixels = torch.rand(1, 3, 32, 32, generator=torch.Generator().manual_seed(3))
    before = likelihood_select_vlm(vlm, pixels, QUESTIONS[0], ANSWERS)[1]
    vlm.config["image_position"] = "after"
    try:
        assert vlm.encode(QUESTIONS[0])[2] > 0  # the image goes after `USER: <question>`
        after = likelihood_select_vlm(vlm, pixels, QUESTIONS[0], ANSWERS)[1]
        assert after == pytest.approx([brute_vlm(vlm, pixels, QUESTIONS[0], c) for c in ANSWERS], abs=1e-5)
    finally:
        vlm.config["image_position"] = "before"
    assert after != before  # the same model, another layout: other scores


def test_vlm_batched_questions_equal_one_by_one(vlm):
    from locvlm_tiny import ANSWERS, QUESTIONS

    candidates = [[*ANSWERS, "It is not there"], [ANSWERS[1], "No", ANSWERS[0]]]
    pixels = torch.rand(2, 3, 32, 32, generator=torch.Generator().manual_seed(2))
    for pix in (pixels, None):
        both = likelihood_scores_vlm(vlm, pix, QUESTIONS, candidates)
        for q in range(2):
            one = likelihood_select_vlm(vlm, None if pix is None else pix[q:q + 1], QUESTIONS[q], candidates[q])[1]
            assert both[q] == pytest.approx(one, abs=1e-5)
    right, side = likelihood_scores_vlm(vlm, pixels, QUESTIONS, candidates), vlm.tokenizer.padding_side
    try:
        vlm.tokenizer.padding_side = "left"
        left = likelihood_scores_vlm(vlm, pixels, QUESTIONS, candidates)
        assert all(a == pytest.approx(b, abs=1e-5) for a, b in zip(left, right, strict=True))
    finally:
        vlm.tokenizer.padding_side = side


def test_positions_count_real_tokens_only_on_either_padding_side(llm):
    """RoPE (the tiny Llama) is blind to a uniform shift, so check the position ids an absolute-position LM gets."""
    model, tok = llm
    seen = []

    class Spy(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.inner, self.config = model, model.config

        def forward(self, **kwargs):
            seen.append(kwargs)
            return self.inner(**kwargs)

    side = tok.padding_side
    try:
        for tok.padding_side in ("left", "right"):
            likelihood_select(Spy(), tok, PROMPT, CANDIDATES)
    finally:
        tok.padding_side = side
    for kwargs in seen:
        mask, pos = kwargs["attention_mask"], kwargs["position_ids"]
        for row_mask, row_pos in zip(mask, pos, strict=True):
            assert row_pos[row_mask.bool()].tolist() == list(range(int(row_mask.sum())))
    assert seen[0]["attention_mask"][:, 0].tolist() != seen[1]["attention_mask"][:, 0].tolist()  # left vs right


def test_a_llava_checkpoint_scores_in_its_own_conversation_layout(tmp_path):
    from locvlm_tiny import ANSWERS, QUESTIONS, write_tiny_llava

    from pipeline.locvlm.modeling_locvlm import LocVLM
    from pipeline.mvu.vlm import widen

    write_tiny_llava(tmp_path / "llava", train_tokenizer(CORPUS, 300))
    vlm = widen(LocVLM.from_llava(tmp_path / "llava"), 1024)
    assert vlm.trained_positions == 512 and vlm.lm.config.get_text_config().max_position_embeddings == 1024
    assert vlm.encode(QUESTIONS[0])[2] > 0  # the system prompt and `USER:` come before the image
    pixels = torch.rand(1, 3, 32, 32, generator=torch.Generator().manual_seed(4))
    _, scores = likelihood_select_vlm(vlm, pixels, QUESTIONS[0], ANSWERS)
    assert scores == pytest.approx([brute_vlm(vlm, pixels, QUESTIONS[0], c) for c in ANSWERS], abs=1e-5)
