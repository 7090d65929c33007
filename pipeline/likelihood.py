"""Likelihood Selection (thesis §5.2.2, §5.6.7, eqs 5.4-5.5), the one scorer of every closed question: MVU's rows
and LocVLM's VQA, POPE and spatial likelihoods. Each candidate answer y_i is appended to the prompt x_t, the M
sequences s_i = concat(x_t, y_i) go through the causal LM in ONE padded forward pass, and each scores its next-token
cross-entropy over its own tokens only,

    e_i = 1/n_i Σ_j CE(p_i^j, y_i^j)                     (eq 5.4; reduction "sum" drops the 1/n_i)
    F_LS(Y, x_t) = argmin_i e_i                           (eq 5.5)

y_i is the text after the prompt (the separator `join` adds included), and its tokens are found by character
offsets in the tokenised WHOLE sequence, so a token straddling the prompt/candidate boundary is the candidate's;
candidates are never tokenised alone and never truncated. Explicit position ids make a score independent of the
padding side and of which other candidates share the batch.

`likelihood_select` takes any `transformers` causal LM with its fast tokenizer; `likelihood_select_vlm` and
`likelihood_scores_vlm` take the LocVLM model, whose own `encode` lays a question out (where its visual tokens go,
its conversation template); pixels None is Just-LLM."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import torch
import torch.nn.functional as F

from pipeline.errors import ArtifactError, ConfigError

Reduction = Literal["mean", "sum"]  # eq 5.4's mean (the thesis), or the sum (lm-evaluation-harness's `acc`)
REDUCTIONS = ("mean", "sum")


def candidate_token_mask(offsets: Sequence[tuple[int, int]], start: int, end: int) -> list[bool]:
    """True for each token whose character span [s, e) overlaps the candidate's [start, end); zero-width tokens
    (special tokens, offsets (0, 0)) never count."""
    # eq 5.4's y_i^j are the candidate's tokens as the whole sequence tokenises them, boundary-straddlers included
    return [e > s and s < end and e > start for s, e in offsets]


def join(prompt: str, continuation: str) -> str:
    """s_i = concat(x_t, y_i) as text: one space between them, unless either side already has whitespace at the
    boundary (a continuation written with its leading space, as lm-evaluation-harness writes them, is never
    double-spaced)."""
    boundary = prompt[-1:] + continuation[:1]
    return prompt + ("" if len(boundary) < 2 or any(c.isspace() for c in boundary) else " ") + continuation


def _check_candidates(candidates: Sequence[str], where: str = "") -> None:
    if len(candidates) == 0:
        raise ConfigError(f"likelihood selection{where}: no candidate answers; give at least one")
    for i, c in enumerate(candidates):
        if not c.strip():
            raise ConfigError(f"likelihood selection{where}: candidate {i} is empty; give every answer some text")


def _check_reduction(reduction: str) -> None:
    if reduction not in REDUCTIONS:
        raise ConfigError(f"likelihood selection: reduction {reduction!r}; use one of {', '.join(REDUCTIONS)}")


def _limit(lm: Any) -> int | None:
    """The LM's context length (the text config's for a multimodal checkpoint such as LLaVA), when it has one."""
    config = getattr(lm, "config", None)
    if config is not None and hasattr(config, "get_text_config"):
        config = config.get_text_config()
    return getattr(config, "max_position_embeddings", None)


def _check_row(length: int, mask: list[bool], limit: int | None, where: str) -> None:
    if limit is not None and length > limit:
        # candidates are never truncated: a cut answer would be scored on tokens it does not have
        raise ArtifactError(f"likelihood selection: {where} makes a {length}-token sequence, over the model's "
                            f"{limit}-position context; shorten the prompt or use a model with a longer context")
    if not any(mask[1:]):
        raise ConfigError(f"likelihood selection: {where} has no token after the first position to score; "
                          "give a non-empty prompt or a tokenizer that adds BOS")


def _pad(rows: list[torch.Tensor], value: float, left: bool) -> torch.Tensor:
    """Stack (L_i, ...) rows to (B, max L_i, ...), padding on the left or the right."""
    width = max(len(r) for r in rows)
    out = rows[0].new_full((len(rows), width, *rows[0].shape[1:]), value)
    for i, r in enumerate(rows):
        if left:
            out[i, width - len(r):] = r
        else:
            out[i, :len(r)] = r
    return out


def _score(lm: Any, key: str, inputs: list[torch.Tensor], pad: float, targets: list[torch.Tensor],
           masks: list[torch.Tensor], left: bool, reduction: Reduction) -> list[float]:
    """One forward pass over the padded batch; each row's cross-entropy over its candidate tokens (eq 5.4)."""
    device = inputs[0].device
    attention = _pad([torch.ones(len(t), dtype=torch.long, device=device) for t in targets], 0, left)
    positions = (attention.cumsum(1) - 1).clamp(min=0)  # a token's position counts real tokens only: pad-invariant
    logits = lm(**{key: _pad(inputs, pad, left)}, attention_mask=attention, position_ids=positions).logits
    # logits at t predict token t+1; CE in float32 on the candidate's tokens only
    keep = _pad([m.to(device) for m in masks], False, left)[:, 1:]
    target = _pad([t.to(device) for t in targets], 0, left)[:, 1:]
    ce = F.cross_entropy(logits[:, :-1][keep].float(), target[keep], reduction="none")
    sums = torch.zeros(len(targets), device=device).index_add_(0, keep.nonzero()[:, 0], ce)
    return (sums if reduction == "sum" else sums / keep.sum(1)).tolist()


def _argmin(scores: list[float]) -> int:
    return min(range(len(scores)), key=scores.__getitem__)  # eq 5.5; ties go to the first


@torch.no_grad()
def likelihood_select(model: Any, tokenizer: Any, prompt: str, candidates: Sequence[str], *,
                      reduction: Reduction = "mean") -> tuple[int, list[float]]:
    """For any `transformers` causal LM and its fast tokenizer: the chosen index and each candidate's
    cross-entropy (eq 5.4's mean, or the sum), in the order given."""
    _check_candidates(candidates)
    _check_reduction(reduction)
    device, limit = next(model.parameters()).device, _limit(model)
    ids, masks = [], []
    for i, c in enumerate(candidates):
        text = join(prompt, c)
        # no EOS is appended: eq 5.4's y_i^j are the candidate's own tokens, as lm-evaluation-harness scores them
        enc = tokenizer(text, return_offsets_mapping=True)
        mask = candidate_token_mask(enc["offset_mapping"], len(prompt), len(text))
        _check_row(len(enc["input_ids"]), mask, limit, f"candidate {i} ({c[:40]!r})")
        ids.append(torch.tensor(list(enc["input_ids"]), device=device))
        masks.append(torch.tensor(mask))
    pad = next((t for t in (tokenizer.pad_token_id, tokenizer.eos_token_id) if t is not None), 0)
    left = getattr(tokenizer, "padding_side", "right") == "left"
    scores = _score(model, "input_ids", ids, pad, ids, masks, left, reduction)
    return _argmin(scores), scores


@torch.no_grad()
def likelihood_scores_vlm(vlm: Any, pixels: torch.Tensor | None, prompts: Sequence[str],
                          candidates: Sequence[Sequence[str]], *, reduction: Reduction = "mean") -> list[list[float]]:
    """Q questions, each with its own candidate list, all Σ M_q sequences in one forward pass; pixels (Q, 3, H, W)
    or (Q, T, 3, H, W) or None (Just-LLM). Each question's candidates' cross-entropies, in the order given."""
    if len(prompts) != len(candidates) or (pixels is not None and len(pixels) != len(prompts)):
        raise ConfigError(f"likelihood selection: {len(prompts)} prompts, {len(candidates)} candidate lists and "
                          f"{'no' if pixels is None else len(pixels)} pixel rows; give one of each per question")
    for q, cands in enumerate(candidates):
        _check_candidates(cands, f" (question {q})")
    _check_reduction(reduction)
    embed, limit = vlm.lm.get_input_embeddings(), _limit(vlm.lm)
    device = next(vlm.parameters()).device
    bos = embed(torch.tensor([vlm.tokenizer.bos_token_id], device=device))
    # the V-LLM's own layout (vlm.encode): [BOS, text before the image, visual tokens, the rest]; none for Just-LLM
    visual = (bos.new_zeros(len(prompts), 0, bos.shape[-1]) if pixels is None
              else vlm.visual_tokens(pixels).to(bos.dtype))
    n_vis = visual.shape[1]
    inputs, targets, masks = [], [], []
    for q, (prompt, cands) in enumerate(zip(prompts, candidates, strict=True)):
        for i, c in enumerate(cands):
            row, mask, cut = vlm.encode(prompt, c)
            full = [False] + mask[:cut] + [False] * n_vis + mask[cut:]
            _check_row(len(full), full, limit, f"question {q} candidate {i} ({c[:40]!r})")
            ids = torch.tensor(row, dtype=torch.long, device=device)
            text = embed(ids)
            inputs.append(torch.cat([bos, text[:cut], visual[q], text[cut:]]))
            targets.append(torch.cat([ids.new_zeros(1), ids[:cut], ids.new_zeros(n_vis), ids[cut:]]))
            masks.append(torch.tensor(full))
    left = getattr(vlm.tokenizer, "padding_side", "right") == "left"
    flat = _score(vlm.lm, "inputs_embeds", inputs, 0.0, targets, masks, left, reduction)
    out, at = [], 0
    for cands in candidates:
        out.append(flat[at:at + len(cands)])
        at += len(cands)
    return out


def likelihood_select_vlm(vlm: Any, pixels: torch.Tensor | None, prompt: str, candidates: Sequence[str], *,
                          reduction: Reduction = "mean") -> tuple[int, list[float]]:
    """For the LocVLM model (pixels (1, 3, H, W), (1, T, 3, H, W) or None for Just-LLM): the chosen index and each
    candidate's cross-entropy — `likelihood_scores_vlm` with one question."""
    scores = likelihood_scores_vlm(vlm, pixels, [prompt], [candidates], reduction=reduction)[0]
    return _argmin(scores), scores
