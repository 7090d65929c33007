"""Likelihood Selection (§5.2, eqs 5.4-5.5) where MVU's callers have always found it; the one implementation, shared
with LocVLM's closed-question readings, is pipeline/likelihood.py."""

from pipeline.likelihood import (
    candidate_token_mask,
    join,
    likelihood_scores_vlm,
    likelihood_select,
    likelihood_select_vlm,
)

__all__ = ["candidate_token_mask", "join", "likelihood_scores_vlm", "likelihood_select", "likelihood_select_vlm"]
